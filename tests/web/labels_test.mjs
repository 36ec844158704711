// Unit tests of web/labels.js: of overlapping labels the higher-priority one is kept.
import test from 'node:test';
import assert from 'node:assert/strict';
import { declutter, overlaps } from '../../web/labels.js';

test('two overlapping labels keep the higher priority; a separate one stays', () => {
  const boxes = [{ x: 0, y: 0, w: 20, h: 10, prio: 1 }, { x: 10, y: 5, w: 20, h: 10, prio: 3 }, { x: 100, y: 0, w: 20, h: 10, prio: 0 }];
  assert.deepEqual(declutter(boxes), [false, true, true]);
});

test('no two shown labels overlap, whatever the input', () => {
  let seed = 7;
  const rnd = () => ((seed = (seed * 16807) % 2147483647) / 2147483647);
  const boxes = Array.from({ length: 300 }, () => ({ x: rnd() * 500, y: rnd() * 300, w: 10 + rnd() * 30, h: 10, prio: Math.floor(rnd() * 3) }));
  const shown = declutter(boxes, 0);
  const kept = boxes.filter((_, i) => shown[i]);
  assert.ok(kept.length > 10 && kept.length < 300);
  for (let i = 0; i < kept.length; i++) for (let j = i + 1; j < kept.length; j++) assert.ok(!overlaps(kept[i], kept[j]));
});

test('an empty (hidden) box is never shown', () => {
  assert.deepEqual(declutter([{ x: 0, y: 0, w: 0, h: 0, prio: 9 }]), [false]);
});
