// The live warehouse map: floor plan from GET /api/v1/site, live fixes from /ws/live, zone accuracy from
// GET /api/v1/zones, a tag's details and history from /api/v1/tags/{id}[/track]. Plain ES module, no build
// step; Leaflet comes from web/node_modules (served by rtls-server), so nothing is fetched from a CDN.
// Map units are metres in the site's frame with y up: L.CRS.Simple, and a LatLng is (y, x).
// Leaflet's minified build (index.html loads it as a classic script before this module): a third of the
// bytes of its ES module source, which matters where the server compresses each static file on the fly.
const L = window.L;
import { K95, HEAT_RANGE, covAxes, ellipseXY, rayleighCdf, measuredCdf, crbRmse, heatColor } from './geometry.js';

// ---- settings and small helpers -------------------------------------------------------------------
const TRAIL_SECONDS = 20;
const TRAIL_MAX_POINTS = 120;
const STALE_SECONDS = 10;            // a moving tag without a fix for this long is drawn faded
const FEED_SILENCE_MS = 45000;       // the server pings every 30 s; silence past this means a dead link
const ZONE_REFRESH_MS = 5000;
const TRACK_PAGE = 2000;
const TRACK_MAX_PAGES = 100;

const params = new URLSearchParams(location.search);
const token = params.get('token') || '';
const $ = (id) => document.getElementById(id);
const ll = (x, y) => L.latLng(y, x);
const fmt = (v, d = 2) => (v == null || !Number.isFinite(v) ? '–' : v.toFixed(d));
const cm = (m) => (m == null || !Number.isFinite(m) ? '–' : (m * 100).toFixed(1));
const pct = (p) => (p == null || !Number.isFinite(p) ? '–' : `${(p * 100).toFixed(0)} %`);
const clock = (t) => (t == null ? '–' : new Date(t * 1000).toLocaleTimeString([], { hour12: false }));
const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));

async function api(path) {
  const headers = token ? { Authorization: `Bearer ${token}` } : {};
  const r = await fetch(path, { headers, cache: 'no-store' });
  if (!r.ok) {
    let why = `${r.status} ${r.statusText}`;
    try { const j = await r.json(); if (j.error) why = `${r.status}: ${j.error}`; } catch { /* not JSON */ }
    throw new Error(`${path}: ${why}`);
  }
  return r.json();
}

// ---- state ----------------------------------------------------------------------------------------
const state = {
  site: null, config: null, kinds: new Map(), tags: new Map(), zones: [], zoneColor: new Map(),
  selected: null, selectedInfo: null, history: null, play: { on: false, t: 0, last: 0 },
  dirty: new Set(), fixTimes: [], zoneFixTimes: new Map(), feed: 'connecting', ws: null, attempt: 0,
};
window.rtls = state;  // for debugging from the console and for the browser tests

const ZONE_PALETTE = ['#3ea6ff', '#3ecf8e', '#f2b53a', '#c77dff', '#ff7a90', '#2fd4c0', '#ffa552', '#9fb4ff'];
const KIND_COLOR = { agv: '#ff9f1c', person: '#c77dff', item: '#e9d45c', reference: '#2fd4c0', unknown: '#a0acbd' };

// ---- the map ----------------------------------------------------------------------------------------
const map = L.map('map', {
  crs: L.CRS.Simple, zoomSnap: 0.25, zoomDelta: 0.5, wheelPxPerZoomLevel: 90, minZoom: -3, maxZoom: 7,
  attributionControl: false, preferCanvas: false,
});
map.createPane('floor').style.zIndex = 200;
map.createPane('heat').style.zIndex = 250;
map.createPane('plan').style.zIndex = 300;
map.createPane('live').style.zIndex = 420;
const liveRenderer = L.canvas({ padding: 0.3, pane: 'live' });
L.control.scale({ metric: true, imperial: false, maxWidth: 160, position: 'bottomright' }).addTo(map);
const FitControl = L.Control.extend({
  options: { position: 'topleft' },
  onAdd() {
    const div = L.DomUtil.create('div', 'leaflet-bar map-fit');
    const a = L.DomUtil.create('a', '', div);
    a.href = '#'; a.title = 'Fit to site'; a.id = 'fit-site'; a.setAttribute('role', 'button');
    a.innerHTML = '<svg viewBox="0 0 16 16" width="14" height="14" style="vertical-align:-2px"><path d="M1 5V1h4M11 1h4v4M15 11v4h-4M5 15H1v-4" fill="none" stroke="currentColor" stroke-width="2"/></svg>';
    L.DomEvent.on(a, 'click', (e) => { L.DomEvent.preventDefault(e); fitSite(); });
    L.DomEvent.disableClickPropagation(div);
    return div;
  },
});
new FitControl().addTo(map);
const layers = {
  floor: L.layerGroup().addTo(map), zones: L.layerGroup().addTo(map), plan: L.layerGroup().addTo(map),
  anchors: L.layerGroup().addTo(map), live: L.layerGroup().addTo(map), history: L.layerGroup().addTo(map),
  heat: null,
};
let siteBounds = null;
function fitSite() { if (siteBounds) map.fitBounds(siteBounds, { padding: [16, 16] }); }

// Shelf labels only where they fit; anchor and vehicle labels from a middle zoom on.
function updateLabelClasses() {
  const z = map.getZoom(), c = map.getContainer().classList;
  c.toggle('hide-shelf-labels', z < 2.75);
  c.toggle('hide-anchor-labels', z < 2);
  c.toggle('hide-veh-labels', z < 1);
}
map.on('zoomend', updateLabelClasses);

function aisleQuads(polyline, width) {
  const out = [];
  for (let i = 0; i + 1 < polyline.length; i++) {
    const [x1, y1] = polyline[i], [x2, y2] = polyline[i + 1];
    const len = Math.hypot(x2 - x1, y2 - y1) || 1, nx = (-(y2 - y1) / len) * width / 2, ny = ((x2 - x1) / len) * width / 2;
    out.push([ll(x1 + nx, y1 + ny), ll(x2 + nx, y2 + ny), ll(x2 - nx, y2 - ny), ll(x1 - nx, y1 - ny)]);
  }
  return out;
}

function drawSite(site) {
  $('site-name').textContent = site.name || 'site';
  document.title = `RTLS – ${site.name || 'live map'}`;
  const [x0, y0] = site.bounds.min, [x1, y1] = site.bounds.max;
  siteBounds = L.latLngBounds(ll(x0, y0), ll(x1, y1));
  map.setMaxBounds(siteBounds.pad(0.6));
  fitSite();  // first: until the map has a view, layers are added later and have no element yet
  L.rectangle(siteBounds, { pane: 'floor', color: '#2b384b', weight: 1, fillColor: '#161e29', fillOpacity: 1, interactive: false })
    .addTo(layers.floor);
  for (const a of site.aisles || []) {
    for (const q of aisleQuads(a.polyline, a.width || 2)) {
      L.polygon(q, { pane: 'floor', stroke: false, fillColor: '#1f2a38', fillOpacity: 1, interactive: false }).addTo(layers.floor);
    }
    L.polyline(a.polyline.map(([x, y]) => ll(x, y)), { pane: 'floor', color: '#3a4a60', weight: 1, dashArray: '6 6', interactive: false, className: 'aisle' })
      .addTo(layers.floor);
  }
  (site.zones || []).forEach((z, i) => {
    const color = ZONE_PALETTE[i % ZONE_PALETTE.length];
    state.zoneColor.set(z.id, color);
    const poly = L.polygon(z.polygon.map(([x, y]) => ll(x, y)), {
      pane: 'floor', color, weight: 1.2, opacity: 0.7, dashArray: '4 4', fillColor: color, fillOpacity: 0.08, className: 'zone',
    }).addTo(layers.zones);
    poly.bindTooltip(esc(z.name || z.id), { permanent: true, direction: 'center', className: 'zone-label', opacity: 0.9 });
    poly.getElement()?.setAttribute('data-zone-id', z.id);
    poly.on('click', () => document.querySelector(`.zone-card[data-zone-id="${CSS.escape(z.id)}"]`)?.scrollIntoView({ block: 'nearest', behavior: 'smooth' }));
    const tip = poly.getTooltip()?.getElement(); if (tip) tip.style.setProperty('--zc', color);
  });
  for (const s of site.shelves || []) {
    const poly = L.polygon(s.polygon.map(([x, y]) => ll(x, y)), {
      pane: 'plan', color: '#55698a', weight: 1, fillColor: '#33435a', fillOpacity: 1, className: 'shelf',
    });
    poly.addTo(layers.plan);
    poly.getElement()?.setAttribute('data-shelf-id', s.id);
    poly.bindTooltip(esc(s.id), { permanent: true, direction: 'center', className: 'shelf-label' });
    poly.on('click', () => poly.openTooltip());
  }
  for (const a of site.anchors || []) {
    const m = L.marker(ll(a.pos[0], a.pos[1]), {
      icon: L.divIcon({ className: '', html: `<div class="anchor-icon" data-anchor-id="${esc(a.id)}"></div>`, iconSize: [12, 11], iconAnchor: [6, 7] }),
      keyboard: false, title: `${a.id} (z ${fmt(a.pos[2], 1)} m)`,
    }).addTo(layers.anchors);
    m.bindTooltip(esc(a.id), { permanent: true, direction: 'bottom', offset: [0, 4], className: 'anchor-label' });
  }
  // Reference tags: their surveyed position as a small cross (their live fix is drawn over it).
  for (const t of site.tags || []) {
    if (t.kind === 'reference' && t.pos) {
      const [x, y] = t.pos, d = 0.35;
      L.polyline([[ll(x - d, y), ll(x + d, y)], [ll(x, y - d), ll(x, y + d)]], { pane: 'plan', color: '#2fd4c0', weight: 1.5, interactive: false })
        .addTo(layers.plan);
    }
  }
  updateLabelClasses();
}

// ---- live tags --------------------------------------------------------------------------------------
const MOVING = new Set(['agv', 'person', 'unknown']);

function vehicleIcon(id, kind) {
  const color = KIND_COLOR[kind] || KIND_COLOR.unknown;
  const body = kind === 'person'
    ? `<circle cx="11" cy="11" r="6" fill="${color}" stroke="#0e131a" stroke-width="1.5"/>`
    : `<rect x="4" y="5" width="14" height="12" rx="2.5" fill="${color}" stroke="#0e131a" stroke-width="1.5"/>`;
  // The arrow points along +x (east) when not rotated; it is rotated to the heading.
  const html = `<div class="veh veh-${kind}" data-tag-id="${esc(id)}"><svg viewBox="0 0 22 22" width="22" height="22">` +
    `<g class="hdg">${body}<path d="M20.5 11 L14.5 7.2 L14.5 14.8 Z" fill="#fff" stroke="#0e131a" stroke-width="1"/></g></svg>` +
    `<span class="veh-label">${esc(id)}</span></div>`;
  return L.divIcon({ className: '', html, iconSize: [22, 22], iconAnchor: [11, 11] });
}

function tagEntry(id) {
  let e = state.tags.get(id);
  if (e) return e;
  const kind = state.kinds.get(id) || 'unknown';
  e = { id, kind, fix: null, trail: [], heading: null, marker: null, trailLine: null, ellipse: null, lastDrawn: 0, stale: false };
  const color = KIND_COLOR[kind] || KIND_COLOR.unknown;
  if (MOVING.has(kind)) {
    e.trailLine = L.polyline([], { renderer: liveRenderer, color, weight: 2, opacity: 0.55, interactive: false });
    e.ellipse = L.polygon([], { renderer: liveRenderer, color, weight: 1, opacity: 0.8, fillColor: color, fillOpacity: 0.15, interactive: false });
    e.marker = L.marker(ll(0, 0), { icon: vehicleIcon(id, kind), keyboard: false, zIndexOffset: 500 });
    e.trailLine.addTo(layers.live); e.ellipse.addTo(layers.live);
  } else {
    const opts = kind === 'reference'
      ? { radius: 5, color: '#0e131a', weight: 1.5, fillColor: color, fillOpacity: 1 }
      : { radius: 3.5, color: '#0e131a', weight: 1, fillColor: color, fillOpacity: 0.95 };
    e.marker = L.circleMarker(ll(0, 0), { ...opts, renderer: liveRenderer });
  }
  if (kind === 'unknown') refreshKindsSoon();
  e.marker.on('click', () => selectTag(id));
  e.marker.bindTooltip(esc(id), { direction: 'top', offset: [0, -6] });
  state.tags.set(id, e);
  return e;
}

// A tag that the site does not list: ask the server for its kind, then redraw it as that kind.
let kindsTimer = null;
function refreshKindsSoon() {
  if (kindsTimer) return;
  kindsTimer = setTimeout(async () => {
    try {
      const tags = await api('api/v1/tags');
      for (const t of tags) {
        if (!t.kind || t.kind === 'unknown') continue;
        state.kinds.set(t.id, t.kind);
        const e = state.tags.get(t.id);
        if (e && e.kind !== t.kind) {
          for (const l of [e.marker, e.trailLine, e.ellipse]) l?.remove();
          state.tags.delete(t.id);
          if (e.fix) { ingest([e.fix], e.rx); }
        }
      }
      fillSearchList();
    } catch (err) { console.warn(err); }
    kindsTimer = null;
  }, 2000);
}

// `now`: performance.now() at receipt. A snapshot's fixes carry their own ages: `refT` is the newest t in
// it, and a fix that much older counts as received that much earlier. Ages on the page are measured in
// receive time, so a server running behind the clock (or a skewed clock) does not fade every marker.
function ingest(fixes, now, refT = null) {
  for (const f of fixes) {
    if (!f || !f.tag || !Number.isFinite(f.x) || !Number.isFinite(f.y)) continue;
    const e = tagEntry(f.tag);
    const prev = e.fix;
    if (prev && f.t < prev.t) continue;  // late duplicate
    e.fix = f;
    e.rx = refT == null ? now : now - 1000 * Math.max(0, refT - f.t);
    // Resting tags (items, references) report often without moving: redraw only a visible change.
    if (!e.trailLine && prev && e.marker._map && Math.abs(f.x - prev.x) < 0.005 && Math.abs(f.y - prev.y) < 0.005) {
      countFix(f, now);
      continue;
    }
    if (e.trailLine) {
      e.trail.push([f.x, f.y, f.t]);
      const cut = f.t - TRAIL_SECONDS;
      let k = 0; while (k < e.trail.length && e.trail[k][2] < cut) k++;
      if (k) e.trail.splice(0, k);
      if (e.trail.length > TRAIL_MAX_POINTS) e.trail.splice(0, e.trail.length - TRAIL_MAX_POINTS);
      // Heading from the way it moved over the last half metre (the Fix carries no heading).
      if (Number.isFinite(f.heading)) e.heading = f.heading;
      else {
        for (let i = e.trail.length - 2; i >= 0; i--) {
          const dx = f.x - e.trail[i][0], dy = f.y - e.trail[i][1];
          if (dx * dx + dy * dy > 0.25) { e.heading = Math.atan2(dy, dx); break; }
        }
      }
    }
    state.dirty.add(f.tag);
    countFix(f, now);
  }
}
function newestT(fixes) { let t = -Infinity; for (const f of fixes || []) if (f && f.t > t) t = f.t; return t; }
function countFix(f, now) {
  state.fixTimes.push(now);
  if (f.zone) { let a = state.zoneFixTimes.get(f.zone); if (!a) state.zoneFixTimes.set(f.zone, (a = [])); a.push(now); }
  if (state.selected === f.tag) selectionDirty = true;
}

function drawTag(e) {
  const f = e.fix;
  const pos = ll(f.x, f.y);
  if (!e.marker._map) e.marker.addTo(layers.live);
  e.marker.setLatLng(pos);
  if (highlight && state.selected === e.id) highlight.setLatLng(pos);
  if (e.trailLine) {
    e.trailLine.setLatLngs(e.trail.map(([x, y]) => ll(x, y)));
    if (Array.isArray(f.cov) && f.cov.length === 3) e.ellipse.setLatLngs(ellipseXY(f.x, f.y, f.cov).map(([x, y]) => ll(x, y)));
    const el = e.marker.getElement();
    if (el) {
      if (e.heading != null) { const g = el.querySelector('.hdg'); if (g) g.setAttribute('transform', `rotate(${(-e.heading * 180) / Math.PI} 11 11)`); }
      if (e.stale) { el.querySelector('.veh')?.classList.remove('stale'); e.stale = false; }
    }
  }
}

let selectionDirty = false;
let lastPanelTick = 0;
function frame(ts) {
  if (state.dirty.size) {
    for (const id of state.dirty) { const e = state.tags.get(id); if (e && e.fix) drawTag(e); }
    state.dirty.clear();
  }
  if (state.play.on) advancePlayback(ts);
  if (ts - lastPanelTick > 250) {
    lastPanelTick = ts;
    if (selectionDirty) { selectionDirty = false; renderSelection(); }
    updateCounters();
  }
  requestAnimationFrame(frame);
}

function updateCounters() {
  const now = performance.now(), cut = now - 5000;
  let k = 0; while (k < state.fixTimes.length && state.fixTimes[k] < cut) k++;
  if (k) state.fixTimes.splice(0, k);
  $('fix-rate').textContent = (state.fixTimes.length / 5).toFixed(1);
  let live = 0;
  for (const e of state.tags.values()) {
    if (!e.fix) continue;
    const age = (now - e.rx) / 1000;
    if (age < 60 || !MOVING.has(e.kind)) live++;
    if (e.trailLine && age > STALE_SECONDS && !e.stale) {
      const el = e.marker.getElement()?.querySelector('.veh');
      if (el) { el.classList.add('stale'); e.stale = true; }
    }
  }
  $('count-tags').textContent = String(live);
}

// ---- the live feed: reconnects by itself with a capped exponential backoff ---------------------------
let reconnectTimer = null, countdownTimer = null, silenceTimer = null, downSince = null;
function setFeed(s, text) {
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
function connectLive() {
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

function addZoneEvent(m) {
  const li = document.createElement('li');
  li.innerHTML = `<span class="mono muted">${clock(m.t)}</span> <b>${esc(m.tag)}</b> ${m.event === 'enter' ? 'entered' : 'left'} ` +
    `<span style="color:${state.zoneColor.get(m.zone) || 'inherit'}">${esc(m.zone)}</span>`;
  li.addEventListener('click', () => selectTag(m.tag));
  const list = $('event-list');
  list.prepend(li);
  while (list.children.length > 30) list.lastChild.remove();
}

// ---- zones panel ------------------------------------------------------------------------------------
function quality(m, predicted) {
  if (m == null || !Number.isFinite(m)) return '';
  if (predicted && m <= predicted * 1.25) return 'good';
  return m <= 0.08 ? 'fair' : 'poor';
}
function renderZones(zones) {
  const list = $('zone-list');
  const now = performance.now();
  for (const z of zones) {
    let card = list.querySelector(`.zone-card[data-zone-id="${CSS.escape(z.id)}"]`);
    if (!card) {
      card = document.createElement('div');
      card.className = 'zone-card';
      card.dataset.zoneId = z.id;
      card.style.setProperty('--zc', state.zoneColor.get(z.id) || ZONE_PALETTE[0]);
      card.addEventListener('click', () => {
        if (z.polygon?.length) map.fitBounds(L.latLngBounds(z.polygon.map(([x, y]) => ll(x, y))), { padding: [30, 30] });
      });
      list.appendChild(card);
    }
    const s = z.stats || {}, p = s.predicted || {}, lv = s.live || {};
    // n = 0: no reference fix yet, every measured figure is a placeholder 0.
    const m = s.measured && s.measured.n !== 0 ? s.measured : {}, w = m.within || {};
    const times = state.zoneFixTimes.get(z.id) || [];
    let k = 0; while (k < times.length && times[k] < now - 10000) k++;
    if (k) times.splice(0, k);
    const feedRate = times.length / 10;
    const serverRate = lv.fixes_per_s;
    card.innerHTML =
      `<div><span class="zname">${esc(z.name || z.id)}</span><span class="zid">${esc(z.id)}</span>` +
      `<span class="zrate" title="server: fixes per second over the last minute; feed: fixes this page received over the last 10 s">` +
      `<b class="z-rate">${fmt(serverRate ?? feedRate, 1)}</b> fixes/s${serverRate != null ? ` · feed ${fmt(feedRate, 1)}` : ''}</span></div>` +
      `<table><tr><th>cm</th><th>RMSE</th><th>CEP95</th><th>&le;8 cm</th><th>&le;15 cm</th><th>n</th></tr>` +
      `<tr><td class="muted">predicted</td><td>${cm(p.rmse)}</td><td>${cm(p.cep95)}</td><td>${pct(rayleighCdf(0.08, p.rmse))}</td><td>${pct(rayleighCdf(0.15, p.rmse))}</td><td></td></tr>` +
      `<tr><td class="muted">measured</td><td class="${quality(m.rmse, p.rmse)} z-meas-rmse">${cm(m.rmse)}</td><td class="${quality(m.cep95, p.cep95)}">${cm(m.cep95)}</td>` +
      `<td>${pct(w['0.08'] ?? w['0.080'])}</td><td>${pct(w['0.15'] ?? w['0.150'])}</td><td>${m.n ?? '–'}</td></tr></table>` +
      `<canvas width="680" height="168" aria-label="Error CDF for zone ${esc(z.id)}"></canvas>`;
    drawCdf(card.querySelector('canvas'), s);
  }
}

function drawCdf(canvas, s) {
  const ctx = canvas.getContext('2d'), W = canvas.width, H = canvas.height, dpr = 2;
  const padL = 30 * dpr, padR = 8 * dpr, padT = 8 * dpr, padB = 18 * dpr;
  // 0-20 cm, the range the contract's 8 and 15 cm thresholds live in; wider when the measured CEP95 is.
  const c95 = s.measured && s.measured.n !== 0 ? s.measured.cep95 : 0;
  const xmax = [0.2, 0.5, 1, 2, 5].find((v) => v >= (c95 || 0) * 1.1) || 5;
  const X = (e) => padL + (Math.min(e, xmax) / xmax) * (W - padL - padR), Y = (p) => H - padB - p * (H - padT - padB);
  ctx.clearRect(0, 0, W, H);
  ctx.font = `${10 * dpr}px system-ui, sans-serif`;
  ctx.strokeStyle = '#263243'; ctx.fillStyle = '#8593a6'; ctx.lineWidth = 1;
  for (const e of [0, 0.25, 0.5, 0.75, 1].map((f) => f * xmax)) {
    ctx.beginPath(); ctx.moveTo(X(e), padT); ctx.lineTo(X(e), H - padB); ctx.stroke();
    const label = e === xmax ? `${+(e * 100).toFixed(1)} cm` : `${+(e * 100).toFixed(1)}`;
    const w = ctx.measureText(label).width;
    ctx.fillText(label, e === xmax ? W - padR - w : X(e) - w / 2, H - 4 * dpr);
  }
  for (const p of [0, 0.5, 0.95]) {
    ctx.beginPath(); ctx.moveTo(padL, Y(p)); ctx.lineTo(W - padR, Y(p)); ctx.stroke();
    ctx.fillText(p === 0.95 ? '95%' : `${p * 100}%`, 2 * dpr, Y(p) + 4 * dpr);
  }
  const pr = s.predicted?.rmse;
  if (pr > 0) {
    ctx.strokeStyle = '#8593a6'; ctx.setLineDash([5 * dpr, 4 * dpr]); ctx.lineWidth = 1.5 * dpr;
    ctx.beginPath();
    for (let i = 0; i <= 90; i++) { const e = (xmax * i) / 90; const q = rayleighCdf(e, pr); i ? ctx.lineTo(X(e), Y(q)) : ctx.moveTo(X(e), Y(q)); }
    ctx.stroke(); ctx.setLineDash([]);
  }
  const mc = s.measured && s.measured.n !== 0 ? measuredCdf(s.measured) : null;
  if (mc) {
    ctx.strokeStyle = '#3ea6ff'; ctx.lineWidth = 2 * dpr;
    ctx.beginPath();
    mc.forEach(([e, p], i) => (i ? ctx.lineTo(X(e), Y(p)) : ctx.moveTo(X(e), Y(p))));
    const last = mc[mc.length - 1];
    if (last[0] < xmax) ctx.lineTo(X(xmax), Y(last[1]));
    ctx.stroke();
  } else {
    ctx.fillStyle = '#8593a6'; ctx.fillText('no measured errors yet', X(0.06), Y(0.62));
  }
  // Legend in the lower right, where a CDF is already near 1.
  const lx = X(0.575 * xmax);
  ctx.fillStyle = '#3ea6ff'; ctx.fillRect(lx, Y(0.3) - 3 * dpr, 14 * dpr, 2 * dpr);
  ctx.fillText('measured', lx + 18 * dpr, Y(0.3));
  ctx.fillStyle = '#8593a6'; ctx.fillRect(lx, Y(0.12) - 3 * dpr, 5 * dpr, 1.5 * dpr); ctx.fillRect(lx + 9 * dpr, Y(0.12) - 3 * dpr, 5 * dpr, 1.5 * dpr);
  ctx.fillText('predicted (CRB)', lx + 18 * dpr, Y(0.12));
}

async function refreshZones() {
  try { state.zones = await api('api/v1/zones'); renderZones(state.zones); } catch (e) { console.warn(e); }
}

// ---- predicted-accuracy heatmap (Cramer-Rao bound, computed here from the site) ----------------------
function buildHeatmap(site) {
  const [x0, y0] = site.bounds.min, [x1, y1] = site.bounds.max;
  const cell = Math.max(0.25, Math.max(x1 - x0, y1 - y0) / 320);
  const nx = Math.ceil((x1 - x0) / cell), ny = Math.ceil((y1 - y0) / cell);
  const range = site.radio?.max_range || HEAT_RANGE;
  const c = document.createElement('canvas'); c.width = nx; c.height = ny;
  const ctx = c.getContext('2d'), img = ctx.createImageData(nx, ny);
  let best = Infinity, worst = 0;
  for (let j = 0; j < ny; j++) {
    const y = y1 - (j + 0.5) * cell;  // image rows go down, y goes up
    for (let i = 0; i < nx; i++) {
      const v = crbRmse(site, x0 + (i + 0.5) * cell, y, range);
      if (Number.isFinite(v)) { best = Math.min(best, v); worst = Math.max(worst, v); }
      const [r, g, b] = heatColor(v), o = 4 * (j * nx + i);
      img.data[o] = r; img.data[o + 1] = g; img.data[o + 2] = b; img.data[o + 3] = 255;
    }
  }
  ctx.putImageData(img, 0, 0);
  // The image spans nx*cell by ny*cell from the top-left corner (x0, y1).
  const overlay = L.imageOverlay(c.toDataURL(), L.latLngBounds(ll(x0, y1 - ny * cell), ll(x0 + nx * cell, y1)), {
    pane: 'heat', opacity: 0.55, interactive: false, className: 'heatmap',
  });
  const mode = site.radio?.mode === 'tdoa' ? `TDOA, range-difference σ ${cm(site.radio?.tdoa_sigma || 0.05)} cm` : `TOA, σ ${cm(site.radio?.range_sigma || 0.05)} cm`;
  $('heat-note').textContent = `${mode}, anchors within ${range} m; best ${cm(best)} cm, worst ${cm(worst)} cm`;
  return overlay;
}
$('heatmap-toggle').addEventListener('change', (ev) => {
  if (!state.site) return;
  if (ev.target.checked) { layers.heat = layers.heat || buildHeatmap(state.site); layers.heat.addTo(map); }
  else if (layers.heat) layers.heat.remove();
  $('heat-legend').hidden = !ev.target.checked;
});

// ---- search and selection ---------------------------------------------------------------------------
function fillSearchList() {
  const ids = new Set([...state.kinds.keys(), ...state.tags.keys()]);
  const dl = $('tag-list');
  dl.innerHTML = '';
  for (const id of [...ids].sort()) { const o = document.createElement('option'); o.value = id; o.label = state.kinds.get(id) || ''; dl.appendChild(o); }
}
$('search-form').addEventListener('submit', (ev) => {
  ev.preventDefault();
  const q = $('search').value.trim();
  if (!q) return;
  const ids = [...new Set([...state.kinds.keys(), ...state.tags.keys()])];
  const id = ids.find((i) => i === q) || ids.find((i) => i.toLowerCase() === q.toLowerCase()) ||
    ids.sort().find((i) => i.toLowerCase().includes(q.toLowerCase())) || q;
  selectTag(id, true);
});
$('search').addEventListener('change', () => {
  const q = $('search').value.trim();
  if (state.kinds.has(q) || state.tags.has(q)) selectTag(q, true);
});
$('sel-close').addEventListener('click', () => selectTag(null));
document.addEventListener('keydown', (ev) => {
  if (ev.key === 'Escape' && state.selected && document.activeElement?.tagName !== 'INPUT') selectTag(null);
  if (ev.key === '/' && document.activeElement?.tagName !== 'INPUT') { ev.preventDefault(); $('search').focus(); }
});

let highlight = null, infoTimer = null;
async function selectTag(id, pan = false) {
  if (state.selected) state.tags.get(state.selected)?.marker.getElement()?.querySelector('.veh')?.classList.remove('selected');
  stopPlayback(); layers.history.clearLayers(); state.history = null;
  clearInterval(infoTimer);
  state.selected = id; state.selectedInfo = null;
  if (highlight) { highlight.remove(); highlight = null; }
  if (!id) { $('selection').hidden = true; return; }
  $('selection').hidden = false;
  $('sel-id').textContent = id;
  $('sel-kind').textContent = state.kinds.get(id) || '';
  $('hist-status').textContent = 'No history loaded.';
  resetPlaybackUi();
  setRange(300);
  const e = state.tags.get(id);
  e?.marker.getElement()?.querySelector('.veh')?.classList.add('selected');
  if (e?.fix) {
    highlight = L.circleMarker(ll(e.fix.x, e.fix.y), { pane: 'live', radius: 13, color: '#3ea6ff', weight: 2.5, fill: false, interactive: false, className: 'sel-ring' }).addTo(map);
    if (pan) map.panTo(ll(e.fix.x, e.fix.y));
  }
  renderSelection();
  const fetchInfo = async () => {
    try {
      const info = await api(`api/v1/tags/${encodeURIComponent(id)}`);
      if (state.selected !== id) return;
      state.selectedInfo = info;
      if (info.kind) $('sel-kind').textContent = info.kind;
      if (pan && !e?.fix && (info.last || info.item)) {
        const p = info.last ? [info.last.x, info.last.y] : info.item.pos;
        map.panTo(ll(p[0], p[1]));
      }
      renderSelection();
    } catch (err) {
      if (state.selected !== id) return;
      state.selectedInfo = { error: err.message };
      renderSelection();
    }
  };
  await fetchInfo();
  infoTimer = setInterval(fetchInfo, 5000);
  loadHistory();
}

function renderSelection() {
  const id = state.selected;
  if (!id) return;
  const info = state.selectedInfo || {};
  const live = state.tags.get(id)?.fix;
  const f = live && (!info.last || live.t >= info.last.t) ? live : info.last;
  const rows = [];
  const add = (k, v, cls = '') => rows.push(`<dt>${k}</dt><dd class="${cls}" data-field="${esc(k)}">${v}</dd>`);
  if (info.error) add('Error', esc(info.error), 'bad');
  if (f) {
    const age = Date.now() / 1000 - f.t;
    add('Last fix', `${clock(f.t)} <span class="muted">(${age < 120 ? `${fmt(Math.max(0, age), 1)} s` : `${fmt(age / 60, 0)} min`} ago)</span>`);
    add('Position', `${fmt(f.x, 2)}, ${fmt(f.y, 2)}${f.z != null ? `, ${fmt(f.z, 2)}` : ''} m`);
    if (Array.isArray(f.cov)) {
      const { major, minor } = covAxes(f.cov);
      add('Uncertainty', `σ ${cm(Math.sqrt(f.cov[0] + f.cov[2]))} cm · 95 % ellipse ${cm(K95 * major)} × ${cm(K95 * minor)} cm`);
    }
    add('Zone', f.zone ? `<span style="color:${state.zoneColor.get(f.zone) || 'inherit'}">${esc(f.zone)}</span>` : '<span class="muted">none</span>');
    add('Anchors used', `${f.anchors ?? '–'}`);
    add('Rejected', f.rejected?.length ? `<span class="bad">${f.rejected.map(esc).join(', ')}</span>` : '<span class="muted">none</span>');
    add('Residual', `${cm(f.residual)} cm`);
    add('Source', `${esc(f.source ?? '–')}${f.filtered ? ' · filtered' : ''}`);
  } else if (!info.error) {
    add('Last fix', '<span class="muted">none yet</span>');
  }
  if (info.item) {
    const it = info.item;
    add('Shelf', it.shelf ? esc(it.shelf) : '<span class="muted">not on a shelf</span>');
    add('Item zone', it.zone ? esc(it.zone) : '<span class="muted">none</span>');
    add('Item position', `${(it.pos || []).map((v) => fmt(v, 2)).join(', ')} m · σ ${cm(it.sigma)} cm`);
    add('Resting since', clock(it.since));
  }
  $('sel-details').innerHTML = rows.join('');
}

// ---- history: range, track paging, playback, export -------------------------------------------------
const pad2 = (n) => String(n).padStart(2, '0');
function toLocalInput(t) {
  const d = new Date(t * 1000);
  return `${d.getFullYear()}-${pad2(d.getMonth() + 1)}-${pad2(d.getDate())}T${pad2(d.getHours())}:${pad2(d.getMinutes())}:${pad2(d.getSeconds())}`;
}
function fromLocalInput(v) { const t = new Date(v).getTime(); return Number.isFinite(t) ? t / 1000 : null; }
function getRange() { return { from: fromLocalInput($('hist-from').value), to: fromLocalInput($('hist-to').value) }; }
function setRange(seconds) {
  const to = Math.floor(Date.now() / 1000);
  $('hist-from').value = toLocalInput(to - seconds);
  $('hist-to').value = toLocalInput(to);
  updateExportLinks();
}
document.querySelectorAll('[data-range]').forEach((b) => b.addEventListener('click', () => { setRange(Number(b.dataset.range)); loadHistory(); }));
$('hist-load').addEventListener('click', () => loadHistory());
$('hist-from').addEventListener('change', updateExportLinks);
$('hist-to').addEventListener('change', updateExportLinks);

function updateExportLinks() {
  const id = state.selected, { from, to } = getRange();
  for (const format of ['csv', 'geojson', 'ndjson']) {
    const a = $(`export-${format}`);
    if (!id || from == null || to == null) { a.removeAttribute('href'); continue; }
    const q = new URLSearchParams({ tags: id, from: String(from), to: String(to), format });
    a.href = `api/v1/export?${q}`;
    a.download = `${id}_${from}_${to}.${format}`;
  }
}
// With a read token the download goes through fetch (a plain link cannot send the Authorization header).
for (const format of ['csv', 'geojson', 'ndjson']) {
  $(`export-${format}`).addEventListener('click', async (ev) => {
    const a = ev.currentTarget;
    if (!token || a.dataset.blob) return;
    ev.preventDefault();
    try {
      const r = await fetch(a.href, { headers: { Authorization: `Bearer ${token}` } });
      if (!r.ok) throw new Error(`${r.status}`);
      const url = URL.createObjectURL(await r.blob());
      const tmp = document.createElement('a');
      tmp.href = url; tmp.download = a.download; tmp.dataset.blob = '1';
      document.body.appendChild(tmp); tmp.click(); tmp.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    } catch (err) { $('hist-status').textContent = `Export failed: ${err.message}`; }
  });
}

async function fetchTrack(id, from, to) {
  const pts = [];
  let cursor = from, lastT = -Infinity;
  for (let page = 0; page < TRACK_MAX_PAGES; page++) {
    const q = new URLSearchParams({ from: String(cursor), to: String(to), limit: String(TRACK_PAGE) });
    const r = await api(`api/v1/tags/${encodeURIComponent(id)}/track?${q}`);
    for (const p of r.points || []) if (p.t > lastT) { pts.push(p); lastT = p.t; }
    if (r.next == null || !(r.points || []).length || r.next <= cursor) break;
    cursor = r.next;
  }
  return pts;
}

let historySeq = 0;
async function loadHistory() {
  const id = state.selected, { from, to } = getRange();
  if (!id || from == null || to == null) return;
  updateExportLinks();
  const seq = ++historySeq;
  stopPlayback(); layers.history.clearLayers(); state.history = null; resetPlaybackUi();
  $('hist-status').textContent = 'Loading…';
  let pts;
  try { pts = await fetchTrack(id, from, to); } catch (e) { if (seq === historySeq) $('hist-status').textContent = `Failed: ${e.message}`; return; }
  if (seq !== historySeq || state.selected !== id) return;
  if (!pts.length) { $('hist-status').textContent = `No fixes between ${clock(from)} and ${clock(to)}.`; return; }
  const t0 = pts[0].t, t1 = pts[pts.length - 1].t;
  state.history = { id, pts, t0, t1, idx: 0 };
  let dist = 0;
  for (let i = 1; i < pts.length; i++) dist += Math.hypot(pts[i].x - pts[i - 1].x, pts[i].y - pts[i - 1].y);
  $('hist-status').textContent = `${pts.length} fixes, ${clock(t0)}–${clock(t1)}, ${fmt(dist, 1)} m travelled.`;
  L.polyline(pts.map((p) => ll(p.x, p.y)), { renderer: liveRenderer, color: '#3ea6ff', weight: 2.5, opacity: 0.85, interactive: false }).addTo(layers.history);
  state.history.head = L.marker(ll(pts[0].x, pts[0].y), {
    icon: L.divIcon({ className: '', html: '<div class="playhead" id="playhead"></div>', iconSize: [14, 14], iconAnchor: [7, 7] }), zIndexOffset: 1000,
  }).addTo(layers.history);
  const slider = $('play-slider');
  slider.max = String(Math.max(1, Math.round((t1 - t0) * 10)));  // 0.1 s steps
  slider.value = '0'; slider.disabled = false; $('play').disabled = false;
  seek(t0);
}
function resetPlaybackUi() {
  const s = $('play-slider'); s.value = '0'; s.max = '0'; s.disabled = true;
  $('play').disabled = true; $('play').innerHTML = '&#9654;'; $('play-time').textContent = '–';
}
function seek(t) {
  const h = state.history;
  if (!h) return;
  t = Math.min(Math.max(t, h.t0), h.t1);
  state.play.t = t;
  // Binary search for the last point at or before t, then interpolate to the next.
  let lo = 0, hi = h.pts.length - 1;
  while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (h.pts[mid].t <= t) lo = mid; else hi = mid - 1; }
  const a = h.pts[lo], b = h.pts[Math.min(lo + 1, h.pts.length - 1)];
  const f = b.t > a.t ? (t - a.t) / (b.t - a.t) : 0;
  h.head.setLatLng(ll(a.x + f * (b.x - a.x), a.y + f * (b.y - a.y)));
  $('play-slider').value = String(Math.round((t - h.t0) * 10));
  $('play-time').textContent = `${clock(t)} · fix ${lo + 1}/${h.pts.length} · ${fmt(a.x, 2)}, ${fmt(a.y, 2)} m${a.zone ? ` · ${a.zone}` : ''}`;
}
function advancePlayback(ts) {
  const h = state.history;
  if (!h) { stopPlayback(); return; }
  const dt = (ts - state.play.last) / 1000;
  state.play.last = ts;
  const next = state.play.t + dt * Number($('play-speed').value);
  seek(next);
  if (next >= h.t1) stopPlayback();
}
function stopPlayback() { state.play.on = false; $('play').innerHTML = '&#9654;'; }
$('play').addEventListener('click', () => {
  const h = state.history;
  if (!h) return;
  if (state.play.on) { stopPlayback(); return; }
  if (state.play.t >= h.t1) seek(h.t0);
  state.play.on = true; state.play.last = performance.now();
  $('play').innerHTML = '&#10074;&#10074;';
});
$('play-slider').addEventListener('input', (ev) => { const h = state.history; if (h) seek(h.t0 + Number(ev.target.value) / 10); });

// ---- start ----------------------------------------------------------------------------------------------
async function start() {
  try {
    const [config, site] = await Promise.all([api('api/v1/config').catch(() => ({})), api('api/v1/site')]);
    state.config = config; state.site = site;
    for (const t of site.tags || []) state.kinds.set(t.id, t.kind || 'unknown');
    drawSite(site);
  } catch (e) {
    const box = $('load-error');
    box.hidden = false;
    box.textContent = `Cannot load the site: ${e.message}${/401|403/.test(e.message) ? ' — open the page with ?token=<read token>' : ''}`;
    setFeed('down', 'No site');
    return;
  }
  try {
    const tags = await api('api/v1/tags');
    for (const t of tags) if (t.kind) state.kinds.set(t.id, t.kind);
    const lasts = tags.map((t) => t.last).filter(Boolean);
    ingest(lasts, performance.now(), newestT(lasts));
  } catch (e) { console.warn(e); }
  fillSearchList();
  setInterval(fillSearchList, 30000);
  connectLive();
  requestAnimationFrame(frame);
  refreshZones();  // the engine may take a while to answer; the map does not wait for it
  setInterval(refreshZones, ZONE_REFRESH_MS);
  if (params.get('tag')) selectTag(params.get('tag'), true);
  document.body.dataset.ready = '1';
}
start();
