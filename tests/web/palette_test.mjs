// Unit tests of web/palette.js: contrast, the deuteranopia simulation, and the kind colours' distance.
import test from 'node:test';
import assert from 'node:assert/strict';
import { KIND_COLOR, contrast, deltaE, deuteranopia, hexRgb, viridis, luminance } from '../../web/palette.js';

test('contrast of black on white is 21:1 and of a colour with itself 1:1', () => {
  assert.ok(Math.abs(contrast([0, 0, 0], [255, 255, 255]) - 21) < 1e-9);
  assert.ok(Math.abs(contrast([90, 120, 200], [90, 120, 200]) - 1) < 1e-9);
});

test('deuteranopia merges red and green (the classic confusion) but keeps grey grey', () => {
  const red = [200, 60, 40], green = [90, 140, 40];
  assert.ok(deltaE(red, green) > 40);
  assert.ok(deltaE(deuteranopia(red), deuteranopia(green)) < deltaE(red, green) / 2);
  const g = deuteranopia([128, 128, 128]);
  for (const c of g) assert.ok(Math.abs(c - 128) < 2);
});

test('the kind colours stay at least 20 CIE76 units apart under deuteranopia', () => {
  const kinds = Object.keys(KIND_COLOR);
  let min = Infinity;
  for (let i = 0; i < kinds.length; i++) for (let j = i + 1; j < kinds.length; j++) {
    const d = deltaE(deuteranopia(hexRgb(KIND_COLOR[kinds[i]])), deuteranopia(hexRgb(KIND_COLOR[kinds[j]])));
    min = Math.min(min, d);
  }
  assert.ok(min >= 20, `closest pair ${min.toFixed(1)}`);
});

test('the heatmap ramp gets lighter all the way, also under deuteranopia', () => {
  let prev = -1, prevD = -1;
  for (let i = 0; i <= 20; i++) {
    const c = viridis(i / 20), l = luminance(c), ld = luminance(deuteranopia(c));
    assert.ok(l > prev && ld > prevD, `step ${i}`);
    prev = l; prevD = ld;
  }
});
