// Pure geometry and statistics of the map page, without Leaflet or the DOM, so that node can test them
// (tests/web/geometry_test.mjs). Units: metres, covariances in m^2.

// 2D chi-square 95 % quantile: the ellipse drawn round a fix is its 95 % confidence region (2.45 sigma).
export const K95 = Math.sqrt(5.991464547);

// Eigen-decomposition of the 2x2 covariance [xx, xy, yy]: semi-axes (1 sigma) and the major axis's angle
// from +x, counter-clockwise (the map's y is up).
export function covAxes(cov) {
  const [a, b, c] = cov;
  const tr = (a + c) / 2, det = Math.sqrt(Math.max(0, ((a - c) / 2) ** 2 + b * b));
  const l1 = Math.max(0, tr + det), l2 = Math.max(0, tr - det);
  return { major: Math.sqrt(l1), minor: Math.sqrt(l2), angle: 0.5 * Math.atan2(2 * b, a - c) };
}

// n points [x, y] on the 95 % ellipse of `cov` round (x, y).
export function ellipseXY(x, y, cov, n = 28) {
  const { major, minor, angle } = covAxes(cov);
  const ca = Math.cos(angle), sa = Math.sin(angle), pts = new Array(n);
  for (let i = 0; i < n; i++) {
    const th = (2 * Math.PI * i) / n, u = K95 * major * Math.cos(th), v = K95 * minor * Math.sin(th);
    pts[i] = [x + u * ca - v * sa, y + u * sa + v * ca];
  }
  return pts;
}

// Circular Gaussian error with total RMSE r: P(e <= x) = 1 - exp(-x^2 / r^2) (Rayleigh).
export function rayleighCdf(x, r) { return r > 0 ? 1 - Math.exp(-(x * x) / (r * r)) : null; }

// The measured CDF: the server's own curve where it gives one (stats.measured.cdf as [[e, p], ...] or
// {e: [...], p: [...]}), else a piecewise-linear curve through the quantiles it reports.
export function measuredCdf(m) {
  if (!m) return null;
  const c = m.cdf;
  if (Array.isArray(c) && c.length > 1) return c.map(([e, p]) => [e, p]);
  if (c && Array.isArray(c.e) && Array.isArray(c.p)) return c.e.map((e, i) => [e, c.p[i]]);
  const pts = [[0, 0]];
  if (Number.isFinite(m.cep50)) pts.push([m.cep50, 0.5]);
  if (Number.isFinite(m.cep95)) pts.push([m.cep95, 0.95]);
  for (const [k, v] of Object.entries(m.within || {})) if (Number.isFinite(Number(k)) && Number.isFinite(v)) pts.push([Number(k), v]);
  if (pts.length < 3) return null;
  pts.sort((a, b) => a[0] - b[0] || a[1] - b[1]);
  for (let i = 1; i < pts.length; i++) pts[i][1] = Math.max(pts[i][1], pts[i - 1][1]);  // keep it monotone
  return pts;
}

// The Cramer-Rao bound of the 2D position RMSE at (x, y) from the site's anchors and radio.
// With g_i = d r_i / d(x, y) = (p - a_i)_xy / r_i (r_i the 3D distance at the tag height):
// TOA (twr): FIM = sum_i g_i g_i^T / sigma^2 over the anchors in range, sigma = radio.range_sigma.
// TDOA: the unknown emission time eliminated, FIM = (G^T G - (G^T 1)(1^T G) / N) / sigma_a^2, with
// sigma_a = radio.tdoa_sigma / sqrt(2) the arrival's sigma (tdoa_sigma is one range difference's).
// RMSE = sqrt(trace(FIM^-1)); Infinity where the anchors in range cannot fix the position.
export const HEAT_RANGE = 50;  // m, horizontal distance an anchor is counted within (radio.max_range if given)
export function crbRmse(site, x, y, maxRange = HEAT_RANGE) {
  const h = site.tag_height ?? 1.0, radio = site.radio || {};
  const tdoa = radio.mode === 'tdoa';
  const sigma = tdoa ? (radio.tdoa_sigma || 0.05) / Math.SQRT2 : (radio.range_sigma || 0.05);
  let sxx = 0, sxy = 0, syy = 0, gx = 0, gy = 0, n = 0;
  for (const a of site.anchors) {
    const dx = x - a.pos[0], dy = y - a.pos[1], dz = h - (a.pos[2] ?? h);
    if (dx * dx + dy * dy > maxRange * maxRange) continue;
    const r = Math.sqrt(dx * dx + dy * dy + dz * dz) || 1e-6;
    const ux = dx / r, uy = dy / r;
    sxx += ux * ux; sxy += ux * uy; syy += uy * uy; gx += ux; gy += uy; n++;
  }
  if (n < 3 || (tdoa && n < 4)) return Infinity;
  if (tdoa) { sxx -= (gx * gx) / n; sxy -= (gx * gy) / n; syy -= (gy * gy) / n; }
  const det = sxx * syy - sxy * sxy;
  if (det <= 1e-9) return Infinity;
  return sigma * Math.sqrt((sxx + syy) / det);
}

// Heatmap colour [r, g, b] of an RMSE: 0 .. 15 cm green -> yellow -> red; no fix dark red.
export function heatColor(v) {  // 0 .. 15 cm, green -> yellow -> red
  const stops = [[0, [26, 152, 80]], [0.03, [145, 207, 96]], [0.075, [254, 224, 139]], [0.1125, [252, 141, 89]], [0.15, [215, 48, 39]]];
  if (!Number.isFinite(v)) return [90, 20, 30];
  if (v >= 0.15) return stops[4][1];
  for (let i = 1; i < stops.length; i++) {
    if (v <= stops[i][0]) {
      const [a, ca] = stops[i - 1], [b, cb] = stops[i], f = (v - a) / (b - a);
      return ca.map((c, k) => Math.round(c + f * (cb[k] - c)));
    }
  }
  return stops[4][1];
}
