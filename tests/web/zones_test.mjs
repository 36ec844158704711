// Unit tests of web/zones.js: zones ranked by their distance from the requirement, with reasons.
import test from 'node:test';
import assert from 'node:assert/strict';
import { rankZones, sharedScale, pointInPolygon } from '../../web/zones.js';

const sq = (x0, y0, x1, y1) => [[x0, y0], [x1, y0], [x1, y1], [x0, y1]];
const zones = [
  { id: 'Z1', name: 'Dock', polygon: sq(0, 0, 10, 10), stats: { predicted: { rmse: 0.03, cep95: 0.06 }, measured: { n: 500, cep95: 0.05 }, live: { outlier_share: 0.01 } } },
  { id: 'Z2', name: 'Racks', polygon: sq(10, 0, 20, 10), stats: { predicted: { rmse: 0.09, cep95: 0.18 }, measured: { n: 0 }, live: { outlier_share: 0.12 } } },
  { id: 'Z3', name: 'Aisle', polygon: sq(20, 0, 30, 10), stats: { predicted: { rmse: 0.04, cep95: 0.08 }, measured: { n: 300, cep95: 0.14 }, live: { outlier_share: 0.0 } } },
];
const refs = [{ id: 'ref-1', pos: [5, 5] }, { id: 'ref-2', pos: [6, 5] }, { id: 'ref-3', pos: [25, 5] }];

test('zones are ranked worst first by figure over requirement', () => {
  // Z2 predicted 0.18 / 0.10 = 1.8; Z3 measured 0.14 / 0.10 = 1.4; Z1 0.05 / 0.10 = 0.5.
  const r = rankZones(zones, { refs, defaultRequirement: 0.10 });
  assert.deepEqual(r.map((z) => z.id), ['Z2', 'Z3', 'Z1']);
  assert.deepEqual(r.map((z) => z.status), ['bad', 'bad', 'ok']);
  assert.ok(Math.abs(r[0].ratio - 1.8) < 1e-9);
});

test('every bad zone has a reason: geometry and NLOS for Z2, the measured gap and a rejected anchor for Z3', () => {
  const live = new Map([['Z3', { fixes: 100, anchorsSum: 600, rejected: new Map([['BS7', 40], ['BS2', 3]]) }]]);
  const r = rankZones(zones, { refs, live, defaultRequirement: 0.10 });
  const z2 = r.find((z) => z.id === 'Z2'), z3 = r.find((z) => z.id === 'Z3');
  assert.deepEqual(z2.reasons.map((x) => x.code), ['geometry', 'nlos']);
  assert.deepEqual(z3.reasons.map((x) => x.code), ['rejected', 'worse']);
  assert.match(z3.reasons[0].text, /BS7 rejected in 40 %/);
  assert.equal(r.find((z) => z.id === 'Z1').reasons.length, 0);
});

test('few links is a reason once the page saw five fixes of the zone, not before', () => {
  // Z2: 40 anchors over 10 fixes = 4.0 a fix, under the 4.5 the reason needs; 4 fixes are too few to judge.
  let r = rankZones(zones, { refs, live: new Map([['Z2', { fixes: 10, anchorsSum: 40, rejected: new Map() }]]), defaultRequirement: 0.10 });
  const z2 = r.find((z) => z.id === 'Z2');
  assert.deepEqual(z2.reasons.map((x) => x.code), ['geometry', 'links', 'nlos']);
  assert.equal(z2.reasons[1].text, 'few links: 4.0 anchors a fix');
  r = rankZones(zones, { refs, live: new Map([['Z2', { fixes: 4, anchorsSum: 16, rejected: new Map() }]]), defaultRequirement: 0.10 });
  assert.deepEqual(r.find((z) => z.id === 'Z2').reasons.map((x) => x.code), ['geometry', 'nlos']);
});

test('a requirement the site states for a zone replaces the default', () => {
  // Z2: 0.18 / 0.20 = 0.9 (marginal); 0.18 / 0.30 = 0.6 (ok, and ranked below Z3's 1.4).
  let r = rankZones(zones, { siteZones: [{ id: 'Z2', requirement: { cep95: 0.20 } }], refs, defaultRequirement: 0.10 });
  assert.equal(r.find((z) => z.id === 'Z2').status, 'marginal');
  r = rankZones(zones, { siteZones: [{ id: 'Z2', requirement: { cep95: 0.30 } }], refs, defaultRequirement: 0.10 });
  assert.equal(r.find((z) => z.id === 'Z2').status, 'ok');
  assert.deepEqual(r.map((z) => z.id), ['Z3', 'Z2', 'Z1']);
});

test('the page says when measured rests on one reference tag, and when nothing was measured', () => {
  const r = rankZones(zones, { refs, defaultRequirement: 0.10 });
  assert.match(r.find((z) => z.id === 'Z3').note, /one reference tag \(ref-3\)/);
  assert.equal(r.find((z) => z.id === 'Z1').note, null);  // two reference tags
  assert.match(r.find((z) => z.id === 'Z2').note, /predicted only/);
});

test('one shared x-scale fits the largest figure', () => {
  assert.equal(sharedScale([0.05, 0.14, 0.18]), 0.2);
  assert.equal(sharedScale([0.05, NaN]), 0.1);
  assert.ok(pointInPolygon(sq(0, 0, 1, 1), 0.5, 0.5) && !pointInPolygon(sq(0, 0, 1, 1), 1.5, 0.5));
});
