// An anchor's online calibration as the anchor panel shows it (pure, tested under node:
// tests/web/calibration_test.mjs): the learnt range bias with its uncertainty, whether the engine
// applies it, and its history as a small SVG chart. The figures are GET /api/v1/anchors' per anchor
// `calibration` ({bias, sigma, samples, gated, applied, last_t, history: [{t, bias, sigma, samples}]})
// and the health's `judged` ("calibrated" | "raw"), docs/anchors.md.
import { cm, esc } from './format.js';

// The panel's rows, [label, html] each; none without a calibration (the server learnt nothing yet).
export function calibrationRows(c, health) {
  if (!c) return [];
  const rows = [];
  if (!c.samples) {
    rows.push(['Calibration', '<span class="muted">no reference range yet</span>']);
    return rows;
  }
  rows.push(['Learnt bias', `${cm(c.bias)} ± ${cm(c.sigma)} cm`]);
  rows.push(['Applied', c.applied ? 'yes: every tag\'s ranges lose it'
    : '<span class="muted">no (calibration.apply off, or too few samples)</span>']);
  rows.push(['Samples', `${c.samples}${c.gated ? ` (${c.gated} gated)` : ''}`]);
  if (health && health.judged) {
    rows.push(['Judged on', health.judged === 'calibrated' ? 'calibrated ranges' : 'raw ranges']);
    if (health.judged === 'calibrated' && Number.isFinite(health.bias_raw)) rows.push(['Bias raw', `${cm(health.bias_raw)} cm`]);
  }
  return rows;
}

// The history's scales: time on x (s, oldest to newest), bias +- 2 sigma on y (m), padded so that a
// flat history still has a height.
export function historyScale(history) {
  const pts = (history || []).filter((p) => Number.isFinite(p.t) && Number.isFinite(p.bias));
  if (!pts.length) return null;
  let lo = Infinity, hi = -Infinity;
  for (const p of pts) {
    const s = Number.isFinite(p.sigma) ? 2 * p.sigma : 0;
    lo = Math.min(lo, p.bias - s);
    hi = Math.max(hi, p.bias + s);
  }
  const pad = Math.max(0.005, 0.1 * (hi - lo));
  return { t0: pts[0].t, t1: pts[pts.length - 1].t, lo: lo - pad, hi: hi + pad, pts };
}

// The history as an SVG: the bias as a line with a dot per point (data-t, data-bias) in a +-2 sigma
// band, the y range labelled in cm. "" without a history.
export function historySvg(history, width = 240, height = 70) {
  const s = historyScale(history);
  if (!s) return '';
  const left = 34, right = 4, top = 4, bottom = 14;
  const w = width - left - right, h = height - top - bottom;
  const x = (t) => left + (s.t1 > s.t0 ? ((t - s.t0) / (s.t1 - s.t0)) * w : w / 2);
  const y = (b) => top + (1 - (b - s.lo) / (s.hi - s.lo)) * h;
  const f = (v) => v.toFixed(1);
  const line = s.pts.map((p) => `${f(x(p.t))},${f(y(p.bias))}`).join(' ');
  const band = [...s.pts.map((p) => `${f(x(p.t))},${f(y(p.bias + 2 * (p.sigma || 0)))}`),
    ...s.pts.slice().reverse().map((p) => `${f(x(p.t))},${f(y(p.bias - 2 * (p.sigma || 0)))}`)].join(' ');
  const dots = s.pts.map((p) => `<circle cx="${f(x(p.t))}" cy="${f(y(p.bias))}" r="1.8" data-t="${p.t}" data-bias="${p.bias}"/>`).join('');
  const span = s.t1 - s.t0;
  const spanText = span >= 3600 ? `${(span / 3600).toFixed(1)} h` : span >= 120 ? `${(span / 60).toFixed(0)} min` : `${span.toFixed(0)} s`;
  return `<svg class="cal-history" width="${width}" height="${height}" viewBox="0 0 ${width} ${height}" role="img" ` +
    `aria-label="${esc(`learnt bias over the last ${spanText}, ${s.pts.length} points`)}" data-points="${s.pts.length}">` +
    `<polygon class="cal-band" points="${band}"/><polyline class="cal-line" points="${line}"/>${dots}` +
    `<text x="${left - 3}" y="${top + 8}" text-anchor="end">${cm(s.hi)}</text>` +
    `<text x="${left - 3}" y="${top + h}" text-anchor="end">${cm(s.lo)}</text>` +
    `<text x="${left}" y="${height - 2}">cm, over the last ${esc(spanText)}</text></svg>`;
}
