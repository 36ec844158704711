// Which zone is bad, and why (issue #20.3). Zones are ranked by how far their accuracy is from the site's
// requirement (worst first) and each zone that misses it (or is near) gets its reasons. Pure, tested in
// tests/web/zones_test.mjs.
//
// The requirement is a CEP95 in metres: the zone's own `requirement.cep95` where the site states one
// (docs/api-extensions.md), else the page's default (DEFAULT_REQUIREMENT, or ?requirement=M on the URL).
import { cm, pct } from './format.js';

export const DEFAULT_REQUIREMENT = 0.30;  // m CEP95: a common warehouse figure (pallet to slot)

export function pointInPolygon(poly, x, y) {
  let inside = false;
  for (let i = 0, j = poly.length - 1; i < poly.length; j = i++) {
    const [xi, yi] = poly[i], [xj, yj] = poly[j];
    if ((yi > y) !== (yj > y) && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) inside = !inside;
  }
  return inside;
}

// zones: GET /api/v1/zones. siteZones: the site's zones (for requirement). refs: the site's reference
// tags [{id, pos}]. live: per zone id, what this page saw in the feed: {fixes, anchorsSum, rejected:
// Map(anchor -> count)}. Returns [{id, name, figure, basis, requirement, ratio, status, reasons[], refs}]
// sorted by ratio, worst first.
export function rankZones(zones, { siteZones = [], refs = [], live = new Map(), defaultRequirement = DEFAULT_REQUIREMENT } = {}) {
  const out = [];
  for (const z of zones) {
    const sz = siteZones.find((s) => s.id === z.id) || {};
    const stated = Number(sz.requirement?.cep95 ?? z.requirement?.cep95);
    const requirement = stated > 0 ? stated : defaultRequirement;
    const st = z.stats || {}, p = st.predicted || {}, lv = st.live || {};
    const m = st.measured && st.measured.n > 0 ? st.measured : null;
    const zrefs = refs.filter((r) => r.pos && pointInPolygon(z.polygon || sz.polygon || [], r.pos[0], r.pos[1])).map((r) => r.id);
    const basis = m && Number.isFinite(m.cep95) ? 'measured' : 'predicted';
    const figure = basis === 'measured' ? m.cep95 : p.cep95;
    const ratio = Number.isFinite(figure) && figure > 0 ? figure / requirement : (Number.isFinite(figure) ? 0 : Infinity);
    const status = ratio > 1 ? 'bad' : ratio > 0.8 ? 'marginal' : 'ok';
    const reasons = [];
    const seen = live.get(z.id);
    if (status !== 'ok') {
      // The prediction counts racks blocking anchors, range and the link limit: when it alone uses up
      // most of the allowance, the anchors' layout is the cause, whatever the radio does.
      if (Number.isFinite(p.cep95) && p.cep95 > 0.8 * requirement) {
        reasons.push({ code: 'geometry', text: p.cep95 > requirement
          ? `anchor geometry: even the prediction (${cm(p.cep95)} cm) misses ${cm(requirement)} cm (racks block anchors, few in range)`
          : `anchor geometry: the prediction alone is ${cm(p.cep95)} of the ${cm(requirement)} cm allowed` });
      }
      if (seen && seen.fixes >= 5) {
        const links = seen.anchorsSum / seen.fixes;
        if (links < 4.5) reasons.push({ code: 'links', text: `few links: ${links.toFixed(1)} anchors a fix` });
        let worst = null;
        for (const [a, n] of seen.rejected) if (!worst || n > worst[1]) worst = [a, n];
        if (worst && worst[1] / seen.fixes >= 0.1) reasons.push({ code: 'rejected', text: `anchor ${worst[0]} rejected in ${pct(worst[1] / seen.fixes)} of fixes` });
      }
      if (Number.isFinite(lv.outlier_share) && lv.outlier_share >= 0.05) reasons.push({ code: 'nlos', text: `NLOS / outliers: ${pct(lv.outlier_share)} of ranges` });
      if (basis === 'measured' && Number.isFinite(p.cep95) && m.cep95 > 1.5 * p.cep95) reasons.push({ code: 'worse', text: `measured ${(m.cep95 / p.cep95).toFixed(1)}× the prediction` });
      if (!reasons.length) reasons.push({ code: 'unknown', text: 'no cause seen by this page (no rejections, enough links)' });
    }
    let note = null;
    if (basis === 'predicted') note = 'no reference tag measured here: predicted only';
    else if (zrefs.length === 1) note = `measured rests on one reference tag (${zrefs[0]})`;
    out.push({ id: z.id, name: z.name || z.id, figure, basis, requirement, ratio, status, reasons, refs: zrefs, note, outlierShare: lv.outlier_share });
  }
  out.sort((a, b) => b.ratio - a.ratio || (a.id < b.id ? -1 : 1));
  return out;
}

// One x-scale for every zone's chart: the next round figure above the largest value drawn.
export function sharedScale(values) {
  const v = Math.max(0, ...values.filter(Number.isFinite));
  return [0.1, 0.2, 0.3, 0.5, 1, 2, 5].find((s) => s >= v * 1.1) || 5;
}
