// Unit tests of web/calibration.js: an anchor's online calibration in the anchor panel.
import test from 'node:test';
import assert from 'node:assert/strict';
import { calibrationRows, historyScale, historySvg } from '../../web/calibration.js';

const c = {
  bias: 0.1523, sigma: 0.0021, samples: 450, gated: 3, applied: true, last_t: 1765600100,
  history: [{ t: 1765600000, bias: 0.12, sigma: 0.01, samples: 50 }, { t: 1765600060, bias: 0.15, sigma: 0.004, samples: 300 },
    { t: 1765600120, bias: 0.1523, sigma: 0.0021, samples: 450 }],
};

test('the rows say the learnt bias with its sigma, whether applied, the samples and what health judged', () => {
  const rows = Object.fromEntries(calibrationRows(c, { judged: 'calibrated', bias_raw: 0.149 }));
  assert.equal(rows['Learnt bias'], '15.2 ± 0.2 cm');
  assert.match(rows.Applied, /^yes/);
  assert.equal(rows.Samples, '450 (3 gated)');
  assert.equal(rows['Judged on'], 'calibrated ranges');
  assert.equal(rows['Bias raw'], '14.9 cm');
  const off = Object.fromEntries(calibrationRows({ ...c, applied: false, gated: 0 }, { judged: 'raw' }));
  assert.match(off.Applied, /calibration\.apply off/);
  assert.equal(off.Samples, '450');
  assert.equal(off['Judged on'], 'raw ranges');
  assert.equal(off['Bias raw'], undefined);
});

test('no calibration, or none learnt yet, says so', () => {
  assert.deepEqual(calibrationRows(undefined), []);
  const rows = calibrationRows({ bias: 0, sigma: 0, samples: 0, gated: 0, applied: false, history: [] });
  assert.equal(rows.length, 1);
  assert.match(rows[0][1], /no reference range yet/);
});

test('the history chart has a dot per point, in time order, the highest bias on top', () => {
  const svg = historySvg(c.history);
  assert.match(svg, /data-points="3"/);
  const dots = [...svg.matchAll(/<circle cx="([\d.]+)" cy="([\d.]+)"[^>]*data-t="(\d+)" data-bias="([\d.]+)"/g)]
    .map((m) => ({ x: +m[1], y: +m[2], t: +m[3], bias: +m[4] }));
  assert.equal(dots.length, 3);
  assert.ok(dots[0].x < dots[1].x && dots[1].x < dots[2].x);
  assert.ok(dots[0].y > dots[2].y);  // 12 cm below 15.2 cm
  assert.match(svg, /cm, over the last 2 min/);
});

test('the scale pads a flat history and an empty one draws nothing', () => {
  const s = historyScale([{ t: 5, bias: 0.1, sigma: 0 }]);
  assert.ok(s.hi > s.lo);
  assert.equal(historySvg([]), '');
  assert.equal(historySvg(undefined), '');
  assert.equal(historyScale([{ t: NaN, bias: 0.1 }]), null);
});
