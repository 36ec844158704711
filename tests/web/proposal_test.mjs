// Unit tests of web/proposal.js: a planner's proposal against the running site.
import test from 'node:test';
import assert from 'node:assert/strict';
import { anchorChanges, compareGrids, parseSiteText, zoneComparison } from '../../web/proposal.js';

const current = { anchors: [{ id: 'A1', pos: [0, 0, 3] }, { id: 'A2', pos: [10, 0, 3] }, { id: 'A3', pos: [10, 10, 3] }] };

test('anchors added, moved (beyond 1 mm) and removed are told apart', () => {
  const proposed = { anchors: [{ id: 'A1', pos: [0, 0.0005, 3] }, { id: 'A2', pos: [10.3, 0.4, 3] }, { id: 'P01', pos: [5, 5, 3] }] };
  const c = anchorChanges(current, proposed);
  assert.deepEqual(c.added.map((a) => a.id), ['P01']);
  assert.deepEqual(c.moved.map((a) => a.id), ['A2']);  // A1 moved 0.5 mm: the same place
  assert.ok(Math.abs(c.moved[0].by - 0.5) < 1e-12);   // |(0.3, 0.4, 0)| = 0.5 m
  assert.deepEqual(c.removed, ['A3']);
});

test('the same site is no change', () => {
  const c = anchorChanges(current, current);
  assert.equal(c.added.length + c.moved.length + c.removed.length, 0);
});

test('grids compare by their mean CEP95 and covered share', () => {
  // 0.30 -> 0.24 m is -20 %; covered 90 of 100 cells -> 99 of 100.
  const c = compareGrids({ mean_cep95: 0.30, cells: 100, covered: 90 }, { mean_cep95: 0.24, cells: 100, covered: 99 });
  assert.ok(Math.abs(c.change + 0.2) < 1e-12);
  assert.equal(c.coveredBefore, 0.9);
  assert.equal(c.coveredAfter, 0.99);
});

test('a file that is not a site is named, not thrown', () => {
  assert.match(parseSiteText('{"anchors": [').error, /^not JSON/);
  assert.match(parseSiteText('[1, 2]').error, /expected a JSON object/);
  assert.match(parseSiteText('{"name": "x"}').error, /no anchors/);
  assert.equal(parseSiteText(JSON.stringify(current)).site.anchors.length, 3);
});

test('zones compare before and after, worst after first; a new zone or an uncovered one has no figure', () => {
  const rows = zoneComparison([
    { id: 'Z1', name: 'Dock', before: { cep95: 0.10, covered: 50, cells: 50 }, after: { cep95: 0.09, covered: 50, cells: 50 } },
    { id: 'Z4', name: 'Aisles', before: { cep95: 0.44, covered: 90, cells: 100 }, after: { cep95: 0.25, covered: 100, cells: 100 } },
    { id: 'Z9', name: 'New', before: null, after: { cep95: 0.2, covered: 10, cells: 10 } },
    { id: 'Z5', name: 'Dark', before: { cep95: 0, covered: 0, cells: 10 }, after: { cep95: 0, covered: 0, cells: 10 } },
  ]);
  assert.deepEqual(rows.map((r) => r.id), ['Z5', 'Z4', 'Z9', 'Z1']);  // no figure after: first
  const z4 = rows[1];
  assert.equal(z4.before, 0.44);
  assert.equal(z4.after, 0.25);
  assert.ok(Math.abs(z4.change - (0.25 / 0.44 - 1)) < 1e-12);
  assert.equal(rows[2].before, null);
  assert.equal(rows[2].change, null);
  assert.equal(rows[0].after, null);
  assert.deepEqual(zoneComparison(undefined), []);
});
