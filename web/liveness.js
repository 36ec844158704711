// Liveness from the data, not from the socket (issue #20.1): a socket to a paused server (SIGSTOP) stays
// open for minutes, so the page calls itself live only while something actually arrives. Pure, tested in
// tests/web/liveness_test.mjs. Times in ms of one monotonic clock (performance.now()).
export const STALE_MS = 3000;       // no fix, ping or health answer for this long: stale
export const TAG_LIVE_MS = 10000;   // a tag heard within this is "live"; one heard before is "silent"

// state: 'down' (socket closed), 'connecting', 'live' (a message within STALE_MS), 'quiet' (no message,
// but the server answered its health probe within STALE_MS: up, with nothing to say), 'stale' (neither).
export function feedState({ connected, connecting = false, lastMsgMs = null, lastProbeMs = null, nowMs, staleMs = STALE_MS }) {
  if (!connected) return connecting ? 'connecting' : 'down';
  const heard = (t) => t != null && nowMs - t <= staleMs;
  if (heard(lastMsgMs)) return 'live';
  if (heard(lastProbeMs)) return 'quiet';
  return 'stale';
}

// Tags heard within windowMs (live) and those heard once but not since (silent). `rxTimes`: each tag's
// last receive time (ms), null for a tag never heard.
export function countTags(rxTimes, nowMs, windowMs = TAG_LIVE_MS) {
  let live = 0, silent = 0;
  for (const t of rxTimes) {
    if (t == null) continue;
    if (nowMs - t <= windowMs) live++; else silent++;
  }
  return { live, silent };
}
