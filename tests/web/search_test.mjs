// Unit tests of web/search.js: forgiving search of tags, items, shelves and zones.
import test from 'node:test';
import assert from 'node:assert/strict';
import { normalize, search } from '../../web/search.js';

const items = [
  { type: 'tag', id: 'agv-03' }, { type: 'tag', id: 'agv-13' }, { type: 'tag', id: 'agv-30' },
  { type: 'item', id: 'pallet-0042' }, { type: 'shelf', id: 'R12' }, { type: 'zone', id: 'Z4', name: 'Aisles 7-9' },
];

test('normalize drops case, separators and leading zeros, but keeps a lone zero', () => {
  assert.equal(normalize('AGV 3'), 'agv3');
  assert.equal(normalize('agv-03'), 'agv3');
  assert.equal(normalize('Pallet_0042'), 'pallet42');
  assert.equal(normalize('R0'), 'r0');
  assert.equal(normalize('agv-30'), 'agv30');  // a trailing zero is not a leading one
});

test('"AGV 3" finds agv-03 first, not agv-30 or agv-13', () => {
  assert.equal(search(items, 'AGV 3')[0].id, 'agv-03');
  assert.equal(search(items, 'agv3')[0].id, 'agv-03');
});

test('shelves and zones are found by id or name, case-blind', () => {
  assert.equal(search(items, 'r12')[0].id, 'R12');
  assert.equal(search(items, 'z 4')[0].id, 'Z4');
  assert.equal(search(items, 'aisles')[0].id, 'Z4');
  assert.equal(search(items, '42')[0].id, 'pallet-0042');
});

test('suggestions list prefix matches, and nothing is found for an empty query or a stranger', () => {
  assert.deepEqual(search(items, 'agv').map((i) => i.id), ['agv-03', 'agv-13', 'agv-30']);
  assert.deepEqual(search(items, '  '), []);
  assert.deepEqual(search(items, 'forklift'), []);
});
