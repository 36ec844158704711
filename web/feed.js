// The live feed: /ws/live on the port GET /api/v1/config names, reconnecting by itself with a capped
// exponential backoff (0.5 s doubling to 15 s, +-20 % jitter); 45 s of silence counts as a dead link.
import { token } from './api.js';
import { clock } from './format.js';
import { map } from './floorplan.js';
import { ingest, newestT } from './live.js';
import { addZoneEvent } from './panels.js';
import { state, $, FEED_SILENCE_MS } from './state.js';

let reconnectTimer = null, countdownTimer = null, silenceTimer = null, downSince = null;
export function setFeed(s, text) {
  state.feed = s;
  const c = $('conn');
  c.className = `conn conn-${s}`;
  $('conn-text').textContent = text;
  map.getContainer().classList.toggle('feed-down', s === 'down');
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
    state.attempt = 0; downSince = null;
    clearInterval(countdownTimer);
    $('feed-banner').hidden = true;
    setFeed('live', 'Live');
    armSilence();
  };
  ws.onmessage = (ev) => {
    armSilence();
    let m; try { m = JSON.parse(ev.data); } catch { return; }
    const now = performance.now();
    if (m.type === 'snapshot') ingest(m.fixes || [], now, newestT(m.fixes));
    else if (m.type === 'fixes') ingest(m.fixes || [], now);
    else if (m.type === 'zone') addZoneEvent(m);
  };
  ws.onclose = () => { if (state.ws === ws) { state.ws = null; clearTimeout(silenceTimer); scheduleReconnect(); } };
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

