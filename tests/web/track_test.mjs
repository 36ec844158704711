// Unit tests of web/track.js: tracks broken at gaps, time bins, and distance without noise.
import test from 'node:test';
import assert from 'node:assert/strict';
import { gapThreshold, splitAtGaps, timeBins, pathLength } from '../../web/track.js';

const pts = (ts) => ts.map((t, i) => ({ t, x: i, y: 0 }));

test('a track at 10 Hz with a 30 s hole is broken into two pieces at the hole', () => {
  const ts = [];
  for (let i = 0; i < 50; i++) ts.push(100 + i * 0.1);
  for (let i = 0; i < 50; i++) ts.push(135 + i * 0.1);
  const p = pts(ts);
  assert.equal(gapThreshold(p), 3);  // 5 x 0.1 s is below the 3 s floor
  const segs = splitAtGaps(p);
  assert.deepEqual(segs.map((s) => s.length), [50, 50]);
  assert.equal(segs[1][0].t, 135);
});

test('a slow tag (one fix every 2 s) is not broken at its own rate', () => {
  const p = pts([0, 2, 4, 6, 8, 10]);
  assert.equal(gapThreshold(p), 10);
  assert.equal(splitAtGaps(p).length, 1);
});

test('time bins cover the segment in order and share their joints', () => {
  const p = pts([0, 1, 2, 3, 4, 5, 6, 7]);
  const bins = timeBins(p, 0, 8, 4);  // [0,2) [2,4) [4,6) [6,8]
  assert.deepEqual(bins.map((b) => b.bin), [0, 1, 2, 3]);
  assert.deepEqual(bins[1].pts.map((q) => q.t), [1, 2, 3]);  // starts at the previous bin's last point
});

test('distance ignores steps inside the dead band, so a resting tag travels nothing', () => {
  const jitter = [0, 0.02, -0.01, 0.015, 0].map((x, i) => ({ t: i, x, y: 0 }));
  assert.equal(pathLength(jitter, 0.05), 0);
  assert.ok(pathLength(jitter, 0) > 0.05);
  const line = [0, 1, 2, 3].map((x) => ({ t: x, x, y: 0 }));
  assert.equal(pathLength(line, 0.05), 3);
});
