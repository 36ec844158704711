// The live feed: /ws/live on the port GET /api/v1/config names, reconnecting by itself with a capped
// exponential backoff (0.5 s doubling to 15 s, +-20 % jitter). Liveness comes from the data
// (liveness.js): the pill says "Live" only while fixes or pings arrive; with nothing for STALE_MS it
// asks /healthz once a second, and a server that answers neither (paused, hung) turns the page "Stale"
// within a few seconds, long before its socket closes. 45 s of silence closes the socket.
import { token } from './api.js';
import { age, clock } from './format.js';
import { map } from './floorplan.js';
import { feedState, STALE_MS } from './liveness.js';
import { inFrame, ingest, newestT } from './live.js';
import { addZoneEvent } from './panels.js';
import { state, $, FEED_SILENCE_MS } from './state.js';

let reconnectTimer = null, countdownTimer = null, silenceTimer = null, downSince = null;
let connected = false;

export function setFeed(s, text) {
  state.feed = s;
  const c = $('conn');
  c.className = `conn conn-${s}`;
  $('conn-text').textContent = text;
  map.getContainer().classList.toggle('feed-down', s === 'down' || s === 'stale');
}
function wsUrl() {
  const cfg = state.config || {};
  const httpPort = Number(location.port || (location.protocol === 'https:' ? 443 : 80));
  const port = cfg.ws_port || (cfg.http_port ? cfg.http_port + 1 : httpPort + 1);
  const proto = location.protocol === 'https:' ? 'wss' : 'ws';
  return `${proto}://${location.hostname}:${port}/ws/live${token ? `?token=${encodeURIComponent(token)}` : ''}`;
}
function armSilence() {
  clearTimeout(silenceTimer);
  silenceTimer = setTimeout(() => { try { state.ws?.close(); } catch { /* closing anyway */ } }, FEED_SILENCE_MS);
}
export function connectLive() {
  clearTimeout(reconnectTimer);
  setFeed(state.attempt ? 'down' : 'connecting', state.attempt ? 'Reconnecting' : 'Connecting');
  let ws;
  try { ws = new WebSocket(wsUrl()); } catch (e) { scheduleReconnect(String(e)); return; }
  state.ws = ws;
  ws.onopen = () => {
    state.attempt = 0; downSince = null; connected = true;
    state.lastMsgMs = performance.now();
    clearInterval(countdownTimer);
    $('feed-banner').hidden = true;
    setFeed('live', 'Live');
    armSilence();
  };
  ws.onmessage = (ev) => {
    armSilence();
    const now = performance.now();
    state.lastMsgMs = now;
    let m; try { m = JSON.parse(ev.data); } catch { return; }
    if (m.type === 'snapshot') ingest(m.fixes || [], now, newestT(m.fixes));
    else if (m.type === 'fixes') ingest(m.fixes || [], now);
    else if (m.type === 'zone') addZoneEvent(m);
  };
  ws.onclose = () => { if (state.ws === ws) { state.ws = null; connected = false; clearTimeout(silenceTimer); scheduleReconnect(); } };
  ws.onerror = () => { /* onclose follows */ };
}
function scheduleReconnect() {
  state.attempt++;
  if (!downSince) downSince = Date.now();
  const base = Math.min(15000, 500 * 2 ** Math.min(state.attempt - 1, 5));
  const delay = Math.round(base * (0.8 + 0.4 * Math.random()));
  const due = Date.now() + delay;
  setFeed('down', 'Feed down');
  const banner = $('feed-banner');
  const show = () => {
    const s = Math.max(0, Math.ceil((due - Date.now()) / 1000));
    banner.textContent = `Live feed down since ${clock(downSince / 1000)} — positions on the map are not updating. ` +
      `Reconnecting in ${s} s (attempt ${state.attempt}).`;
  };
  banner.hidden = false; show();
  clearInterval(countdownTimer); countdownTimer = setInterval(show, 500);
  reconnectTimer = setTimeout(connectLive, delay);
}

// The health probe: only while the feed is silent (a busy feed needs no probe), one at a time, with a
// timeout below the stale time so that a paused server cannot keep an old answer fresh.
let probing = false;
async function probe() {
  if (probing || !connected) return;
  if (state.lastMsgMs != null && performance.now() - state.lastMsgMs < 1000) return;
  probing = true;
  const ctl = new AbortController(), timer = setTimeout(() => ctl.abort(), 1500);
  try {
    const r = await fetch('healthz', { cache: 'no-store', signal: ctl.signal });
    if (r.ok) state.lastProbeMs = performance.now();
  } catch { /* no answer: that is the point */ }
  clearTimeout(timer);
  probing = false;
}

// Four times a second: the pill from the data's ages, with the newest fix's age beside it. Computed here,
// written only when something shown changes, and then in the next draw pass (live.js inFrame): a live feed's
// pill costs no frame of its own.
function updateLiveness() {
  const now = performance.now();
  if (!connected) return;  // connectLive / scheduleReconnect own the pill and banner then
  const s = feedState({ connected, lastMsgMs: state.lastMsgMs, lastProbeMs: state.lastProbeMs, nowMs: now });
  const fixAge = state.lastFixRx != null ? (now - state.lastFixRx) / 1000 : null;
  const silentFor = state.lastMsgMs != null ? (now - state.lastMsgMs) / 1000 : null;
  // Whole seconds while live (the text changes once a second, not four times), tenths once it lags.
  const ageText = fixAge == null ? 'no fix yet' : fixAge < 1 ? 'newest fix < 1 s ago' : `newest fix ${age(fixAge)} ago`;
  const banner = $('feed-banner');
  const bannerText = s === 'stale' ? `No data from the server for ${age(silentFor)} and no answer to its health check — it may be paused or ` +
    `overloaded. Positions on the map are ${fixAge == null ? 'old' : `${age(fixAge)}`} old.` : null;
  if ($('fix-age').textContent === ageText && state.feed === s && banner.hidden === (bannerText == null) &&
      (bannerText == null || banner.textContent === bannerText)) return;
  inFrame('liveness', () => {
    if (!connected) return;
    if ($('fix-age').textContent !== ageText) $('fix-age').textContent = ageText;
    if (s === 'live') {
      if (state.feed !== 'live') setFeed('live', 'Live');
      banner.hidden = true;
    } else if (s === 'quiet') {
      if (state.feed !== 'quiet') setFeed('quiet', 'Live · quiet');
      banner.hidden = true;
    } else {
      if (state.feed !== 'stale') setFeed('stale', 'Stale');
      banner.hidden = false;
      if (banner.textContent !== bannerText) banner.textContent = bannerText;
    }
  });
}
setInterval(updateLiveness, 250);
setInterval(probe, 1000);
export { STALE_MS };
