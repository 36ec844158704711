// Unit tests of web/liveness.js: the page's feed state and tag counts from the data's times.
import test from 'node:test';
import assert from 'node:assert/strict';
import { feedState, countTags, STALE_MS } from '../../web/liveness.js';

test('an open socket with a fix just received is live', () => {
  assert.equal(feedState({ connected: true, lastMsgMs: 1000, nowMs: 1000 + STALE_MS - 1 }), 'live');
});

test('an open socket to a paused server turns stale once nothing arrived for the stale time', () => {
  // SIGSTOP: no fixes, no pings, and the health probe does not answer either.
  assert.equal(feedState({ connected: true, lastMsgMs: 1000, lastProbeMs: 900, nowMs: 1000 + STALE_MS + 1 }), 'stale');
});

test('a server that answers its health probe but sends no fixes is quiet, not stale', () => {
  assert.equal(feedState({ connected: true, lastMsgMs: 0, lastProbeMs: 9000, nowMs: 10000 }), 'quiet');
});

test('a closed socket is down whatever arrived before', () => {
  assert.equal(feedState({ connected: false, lastMsgMs: 10000, nowMs: 10000 }), 'down');
  assert.equal(feedState({ connected: false, connecting: true, nowMs: 0 }), 'connecting');
});

test('tags are live when heard within the window, silent when heard only before it, uncounted when never', () => {
  // now 20 s; window 10 s: 19.5 and 10.0 s live (10 s ago is inside), 9.9 and 1 s silent, null neither.
  assert.deepEqual(countTags([19500, 10000, 9900, 1000, null], 20000, 10000), { live: 2, silent: 2 });
});
