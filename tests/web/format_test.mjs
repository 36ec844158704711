// Unit tests of web/format.js (how the page writes figures), under node's test runner.
import test from 'node:test';
import assert from 'node:assert/strict';
import { age, cm, esc, fmt, pct } from '../../web/format.js';

test('missing or non-finite figures read as a dash, never NaN', () => {
  for (const f of [fmt, cm, pct, age]) { assert.equal(f(null), '–'); assert.equal(f(NaN), '–'); assert.equal(f(Infinity), '–'); }
});

test('metres are shown in centimetres with one decimal, shares in whole percent', () => {
  assert.equal(cm(0.0346), '3.5');
  assert.equal(cm(0.15), '15.0');
  assert.equal(pct(0.974), '97 %');
});

test('ages switch from tenths of a second to seconds to minutes', () => {
  assert.equal(age(0.23), '0.2 s');
  assert.equal(age(-1), '0.0 s');  // a clock a little ahead never shows a negative age
  assert.equal(age(45.4), '45 s');
  assert.equal(age(300), '5 min');
});

test('text put into HTML is escaped', () => {
  assert.equal(esc('<a href="x">&\'</a>'), '&lt;a href=&quot;x&quot;&gt;&amp;&#39;&lt;/a&gt;');
});
