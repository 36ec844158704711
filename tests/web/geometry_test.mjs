// Unit tests of web/geometry.js (the page's covariance ellipse, CDFs and Cramer-Rao heatmap), under node's
// own test runner: node --test tests/web/geometry_test.mjs. Expected values are derived in the comments.
import test from 'node:test';
import assert from 'node:assert/strict';
import { K95, covAxes, ellipseXY, rayleighCdf, measuredCdf, crbRmse, heatColor } from '../../web/geometry.js';

const near = (a, b, tol = 1e-9, what = '') => assert.ok(Math.abs(a - b) <= tol, `${what} ${a} vs ${b}`);

test('K95 is the square root of the 2-dof chi-square 95 % quantile', () => {
  // P(chi2_2 <= q) = 1 - exp(-q / 2) = 0.95  =>  q = -2 ln 0.05 = 5.99146...
  near(K95 * K95, -2 * Math.log(0.05), 1e-8);
});

test('covariance axes: diagonal, swapped and rotated covariances', () => {
  let a = covAxes([4, 0, 1]);  // sigma_x = 2, sigma_y = 1: major along x
  near(a.major, 2); near(a.minor, 1); near(a.angle, 0);
  a = covAxes([1, 0, 4]);      // major along y
  near(a.major, 2); near(a.minor, 1); near(Math.abs(a.angle), Math.PI / 2);
  // [[2.5, 1.5], [1.5, 2.5]] has eigenvalues 4 (along (1, 1)) and 1 (along (1, -1)).
  a = covAxes([2.5, 1.5, 2.5]);
  near(a.major, 2); near(a.minor, 1); near(a.angle, Math.PI / 4);
});

test('the 95 % ellipse of an isotropic covariance is a circle of radius 2.45 sigma', () => {
  const pts = ellipseXY(10, 20, [0.01, 0, 0.01], 16);  // sigma = 0.1 m per axis
  assert.equal(pts.length, 16);
  for (const [x, y] of pts) near(Math.hypot(x - 10, y - 20), 0.1 * K95, 1e-12);
});

test('Rayleigh CDF of a circular Gaussian error', () => {
  near(rayleighCdf(0.03, 0.03), 1 - Math.exp(-1));            // at e = rmse: 1 - 1/e
  near(rayleighCdf(0.03 * Math.sqrt(Math.log(2)), 0.03), 0.5);  // the median is rmse sqrt(ln 2)
  assert.equal(rayleighCdf(0.1, 0), null);
});

test('measured CDF through the reported quantiles, sorted and monotone', () => {
  const c = measuredCdf({ n: 10, cep50: 0.02, cep95: 0.05, within: { '0.08': 0.97, '0.15': 1 } });
  assert.deepEqual(c, [[0, 0], [0.02, 0.5], [0.05, 0.95], [0.08, 0.97], [0.15, 1]]);
  // A CEP95 past 8 cm with 97 % within 8 cm cannot dip: the curve is held at 0.97.
  const d = measuredCdf({ cep50: 0.02, cep95: 0.09, within: { '0.08': 0.97 } });
  assert.deepEqual(d, [[0, 0], [0.02, 0.5], [0.08, 0.97], [0.09, 0.97]]);
  // The server's own curve is used as given, in either shape.
  assert.deepEqual(measuredCdf({ cdf: [[0.01, 0.2], [0.05, 0.9]] }), [[0.01, 0.2], [0.05, 0.9]]);
  assert.deepEqual(measuredCdf({ cdf: { e: [0.01, 0.05], p: [0.2, 0.9] } }), [[0.01, 0.2], [0.05, 0.9]]);
  assert.equal(measuredCdf({}), null);
});

// Four anchors on the axes at 10 m round the origin, at the tag's height: the gradients are the unit
// vectors +-x, +-y, so sum g g^T = diag(2, 2), FIM^-1 = sigma^2 diag(1/2, 1/2), RMSE = sigma.
const cross = (z) => ({
  tag_height: 1.0, radio: { mode: 'twr', range_sigma: 0.03, tdoa_sigma: 0.05 },
  anchors: [[10, 0], [-10, 0], [0, 10], [0, -10]].map(([x, y], i) => ({ id: `A${i}`, pos: [x, y, z] })),
});

test('CRB RMSE in the middle of a symmetric cross of anchors equals the range sigma', () => {
  near(crbRmse(cross(1.0), 0, 0), 0.03, 1e-12);
});

test('CRB RMSE grows with the anchors height above the tag', () => {
  // 3 m above: g = (10 / sqrt(109)) e, sum g g^T = diag(200/109, 200/109), RMSE = sigma sqrt(109/100).
  near(crbRmse(cross(4.0), 0, 0), 0.03 * Math.sqrt(1.09), 1e-12);
});

test('CRB RMSE for TDOA: the common emission time costs nothing at the centre of the cross', () => {
  // G^T 1 = 0 there, so the FIM is the TOA one with the arrival sigma tdoa_sigma / sqrt(2).
  const site = { ...cross(1.0), radio: { mode: 'tdoa', tdoa_sigma: 0.05 } };
  near(crbRmse(site, 0, 0), 0.05 / Math.SQRT2, 1e-12);
  // Off centre it is worse than TOA with the same sigma.
  const toa = { ...cross(1.0), radio: { mode: 'twr', range_sigma: 0.05 / Math.SQRT2 } };
  assert.ok(crbRmse(site, 3, 2) > crbRmse(toa, 3, 2));
});

test('CRB RMSE is infinite without a fix: collinear anchors, too few in range', () => {
  const line = { ...cross(1.0), anchors: [[-10, 0], [0, 0.0001], [10, 0]].map(([x, y], i) => ({ id: `L${i}`, pos: [x, y, 1] })) };
  assert.equal(crbRmse(line, 20, 0), Infinity);  // on the anchors' line every gradient is +-x
  assert.equal(crbRmse(cross(1.0), 0, 0, 5), Infinity);  // every anchor is 10 m away, range 5 m
});

test('heatmap colours: green at 0, red from 15 cm, dark red without a fix', () => {
  assert.deepEqual(heatColor(0), [26, 152, 80]);
  assert.deepEqual(heatColor(0.2), [215, 48, 39]);
  assert.deepEqual(heatColor(Infinity), [90, 20, 30]);
});
