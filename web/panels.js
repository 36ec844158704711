// The side panel: zone accuracy cards with their error CDFs, zone events, search, the selected tag's
// details, its history with playback, and the export links.
import { api, token } from './api.js';
import { clock, cm, esc, fmt, pct } from './format.js';
import { K95, covAxes, measuredCdf, rayleighCdf } from './geometry.js';
import { ll, layers, liveRenderer, map } from './floorplan.js';
import { state, $, TRACK_MAX_PAGES, TRACK_PAGE, ZONE_PALETTE } from './state.js';

const L = window.L;

export function addZoneEvent(m) {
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
export function renderZones(zones) {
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

export async function refreshZones() {
  try { state.zones = await api('api/v1/zones'); renderZones(state.zones); } catch (e) { console.warn(e); }
}

// ---- search and selection ---------------------------------------------------------------------------
export function fillSearchList() {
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

let infoTimer = null;
export async function selectTag(id, pan = false) {
  if (state.selected) state.tags.get(state.selected)?.marker.getElement()?.querySelector('.veh')?.classList.remove('selected');
  stopPlayback(); layers.history.clearLayers(); state.history = null;
  clearInterval(infoTimer);
  state.selected = id; state.selectedInfo = null;
  if (state.highlight) { state.highlight.remove(); state.highlight = null; }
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
    state.highlight = L.circleMarker(ll(e.fix.x, e.fix.y), { pane: 'live', radius: 13, color: '#3ea6ff', weight: 2.5, fill: false, interactive: false, className: 'sel-ring' }).addTo(map);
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

export function renderSelection() {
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
export function advancePlayback(ts) {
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

