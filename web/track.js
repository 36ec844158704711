// A track's pieces for drawing (issue #20.7): broken where the tag was not heard for longer than a gap,
// so that no straight line is drawn through racks across the gap; coloured by time. Pure, tested in
// tests/web/track_test.mjs.

// The gap (s) above which a track is broken: 5 x the median interval between fixes, at least 3 s.
export function gapThreshold(pts, minGap = 3) {
  if (pts.length < 3) return minGap;
  const dts = [];
  for (let i = 1; i < pts.length; i++) dts.push(pts[i].t - pts[i - 1].t);
  dts.sort((a, b) => a - b);
  return Math.max(minGap, 5 * dts[dts.length >> 1]);
}

// pts ordered by t -> arrays of consecutive points with no interval above `gap`.
export function splitAtGaps(pts, gap = gapThreshold(pts)) {
  const out = [];
  let cur = [];
  for (let i = 0; i < pts.length; i++) {
    if (cur.length && pts[i].t - pts[i - 1].t > gap) { out.push(cur); cur = []; }
    cur.push(pts[i]);
  }
  if (cur.length) out.push(cur);
  return out;
}

// A segment cut into `bins` time bins over [t0, t1] (each piece shares its end point with the next, so
// the line stays unbroken): [{bin, pts}], bin 0 .. bins-1 from the oldest.
export function timeBins(seg, t0, t1, bins = 8) {
  const span = Math.max(1e-9, t1 - t0), out = [];
  let cur = null;
  for (const p of seg) {
    const b = Math.min(bins - 1, Math.max(0, Math.floor(((p.t - t0) / span) * bins)));
    if (!cur || cur.bin !== b) {
      const prev = cur && cur.pts[cur.pts.length - 1];
      cur = { bin: b, pts: prev ? [prev] : [] };
      out.push(cur);
    }
    cur.pts.push(p);
  }
  return out;
}

// Path length (m) of the points, counting only steps above `deadband` m from the last counted point, so
// that the noise of a tag at rest does not add up to metres.
export function pathLength(pts, deadband = 0) {
  if (!pts.length) return 0;
  let d = 0, last = pts[0];
  for (let i = 1; i < pts.length; i++) {
    const s = Math.hypot(pts[i].x - last.x, pts[i].y - last.y);
    if (s > deadband) { d += s; last = pts[i]; }
  }
  return d;
}
