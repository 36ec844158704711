// The side panel: zones ranked against their requirement with the reasons of each bad one, zone
// events, search (tags, items, shelves, zones, anchors), the selected tag's or anchor's details, a tag's
// history with playback, and the export links.
import { api, authHeaders, params, token } from './api.js';
import { calibrationRows, historySvg } from './calibration.js';
import { age, clock, cm, esc, fmt, pct } from './format.js';
import { K95, covAxes, measuredCdf, rayleighCdf } from './geometry.js';
import { fitBounds, historyRenderer, ll, layers, map } from './floorplan.js';
import { redrawAll, zoneSeenSummary } from './live.js';
import { ANCHOR_COLOR, STATUS, rgbCss, viridis } from './palette.js';
import { search } from './search.js';
import { gapThreshold, pathLength, splitAtGaps, timeBins } from './track.js';
import { DEFAULT_REQUIREMENT, rankZones, sharedScale } from './zones.js';
import { state, $, MOVING, TRACK_MAX_PAGES, TRACK_PAGE, ZONE_PALETTE } from './state.js';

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

// ---- the panel itself: collapsible, so a small screen keeps the map ---------------------------------
export function setPanel(open) {
  document.body.classList.toggle('panel-collapsed', !open);
  $('panel-toggle').setAttribute('aria-expanded', String(open));
  $('panel-toggle').textContent = open ? 'Hide panel ›' : '‹ Panel';
  setTimeout(() => map.invalidateSize(), 0);
}
$('panel-toggle').addEventListener('click', () => setPanel(document.body.classList.contains('panel-collapsed')));

// ---- zones: ranked by distance from their requirement, with reasons ---------------------------------
const requirementParam = Number(params.get('requirement'));
const defaultRequirement = requirementParam > 0 ? requirementParam : DEFAULT_REQUIREMENT;
const MARK = { bad: '✗ misses', marginal: '≈ near', ok: '✓ meets' };

export function renderZones(zones) {
  const list = $('zone-list');
  const refs = (state.site?.tags || []).filter((t) => t.kind === 'reference' && t.pos);
  const ranked = rankZones(zones, { siteZones: state.site?.zones || [], refs, live: zoneSeenSummary(), defaultRequirement });
  state.zoneRank = ranked;
  const byId = new Map(zones.map((z) => [z.id, z]));
  // One x-scale for every card's bar and CDF.
  const xmax = sharedScale(ranked.flatMap((r) => [r.figure, r.requirement, byId.get(r.id)?.stats?.predicted?.cep95]));
  const now = performance.now();
  const bad = ranked.filter((r) => r.status === 'bad').length;
  $('zones-summary').textContent = `${bad} of ${ranked.length} miss their CEP95 requirement · scale 0–${cm(xmax)} cm`;
  ranked.forEach((r, rank) => {
    const z = byId.get(r.id);
    let card = list.querySelector(`.zone-card[data-zone-id="${CSS.escape(z.id)}"]`);
    if (!card) {
      card = document.createElement('div');
      card.className = 'zone-card';
      card.dataset.zoneId = z.id;
      card.style.setProperty('--zc', state.zoneColor.get(z.id) || ZONE_PALETTE[0]);
      card.addEventListener('click', () => {
        if (z.polygon?.length) fitBounds(L.latLngBounds(z.polygon.map(([x, y]) => ll(x, y))), 30);
      });
    }
    if (list.children[rank] !== card) list.insertBefore(card, list.children[rank] || null);
    card.dataset.status = r.status; card.dataset.rank = String(rank + 1);
    const s = z.stats || {}, p = s.predicted || {}, lv = s.live || {};
    const m = s.measured && s.measured.n !== 0 ? s.measured : {}, w = m.within || {};
    const times = state.zoneFixTimes.get(z.id) || [];
    let k = 0; while (k < times.length && times[k] < now - 10000) k++;
    if (k) times.splice(0, k);
    const feedRate = times.length / 10;
    const serverRate = lv.fixes_per_s;
    const X = (v) => `${Math.min(100, (100 * (v || 0)) / xmax).toFixed(1)}%`;
    const html =
      `<div class="zhead"><span class="zstatus z-${r.status}" data-field="status">${MARK[r.status]}</span>` +
      `<span class="zname">${esc(z.name || z.id)}</span><span class="zid">${esc(z.id)}</span>` +
      `<span class="zrate" title="server: fixes per second over the last minute; feed: fixes this page received over the last 10 s">` +
      `<b class="z-rate">${fmt(serverRate ?? feedRate, 1)}</b> fixes/s</span></div>` +
      `<div class="zfig">CEP95 <b>${cm(r.figure)} cm</b> ${r.basis} vs <b>${cm(r.requirement)} cm</b> required` +
      `${Number.isFinite(r.ratio) ? ` (${r.ratio.toFixed(2)}×)` : ''}</div>` +
      `<div class="zbar" title="CEP95 on the shared scale 0–${cm(xmax)} cm; the tick is the requirement">` +
      `<span class="zbar-fill z-${r.status}" style="width:${X(r.figure)}"></span><span class="zbar-req" style="left:${X(r.requirement)}"></span></div>` +
      (r.reasons.length ? `<ul class="zreasons">${r.reasons.map((x) => `<li data-reason="${x.code}">${esc(x.text)}</li>`).join('')}</ul>` : '') +
      (r.note ? `<div class="znote muted small">${esc(r.note)}</div>` : '') +
      `<table><tr><th>cm</th><th>RMSE</th><th>CEP95</th><th>&le;8 cm</th><th>&le;15 cm</th><th>n</th></tr>` +
      `<tr><td class="muted">predicted</td><td>${cm(p.rmse)}</td><td>${cm(p.cep95)}</td><td>${pct(rayleighCdf(0.08, p.rmse))}</td><td>${pct(rayleighCdf(0.15, p.rmse))}</td><td></td></tr>` +
      `<tr><td class="muted">measured</td><td class="z-meas-rmse">${cm(m.rmse)}</td><td>${cm(m.cep95)}</td>` +
      `<td>${pct(w['0.08'] ?? w['0.080'])}</td><td>${pct(w['0.15'] ?? w['0.150'])}</td><td>${m.n ?? '–'}</td></tr>` +
      `<tr><td class="muted">live</td><td colspan="5" class="small">outliers ${pct(lv.outlier_share)} · residual ${cm(lv.residual_rms)} cm · feed ${fmt(feedRate, 1)} fixes/s</td></tr></table>` +
      `<img class="cdf" width="340" height="75" alt="Error CDF for zone ${esc(z.id)}" src="${cdfImage(s, xmax, r.requirement)}">`;
    // Rewritten only when a figure changed: the panel is not repainted every refresh.
    if (card._html !== html) { card.innerHTML = html; card._html = html; }
  });
}

// The CDF charts are images drawn on one canvas outside the page (a canvas in the page is a composited
// layer of its own, produced again on every frame's commit: eight of them cost more than the map's),
// each drawn again only when its figures change.
const cdfCanvas = document.createElement('canvas');
cdfCanvas.width = 680; cdfCanvas.height = 150;
const cdfCache = new Map();  // key of the chart's inputs -> data URL
function cdfImage(s, xmax, requirement) {
  const key = JSON.stringify([s.predicted?.rmse, s.measured && s.measured.n !== 0 ? s.measured : null, xmax, requirement]);
  let url = cdfCache.get(key);
  if (!url) {
    drawCdf(cdfCanvas, s, xmax, requirement);
    url = cdfCanvas.toDataURL('image/png');
    if (cdfCache.size > 64) cdfCache.clear();
    cdfCache.set(key, url);
  }
  return url;
}

function drawCdf(canvas, s, xmax, requirement) {
  const ctx = canvas.getContext('2d'), W = canvas.width, H = canvas.height, dpr = 2;
  const padL = 30 * dpr, padR = 8 * dpr, padT = 8 * dpr, padB = 18 * dpr;
  const X = (e) => padL + (Math.min(e, xmax) / xmax) * (W - padL - padR), Y = (p) => H - padB - p * (H - padT - padB);
  ctx.clearRect(0, 0, W, H);
  ctx.font = `${10 * dpr}px system-ui, sans-serif`;
  ctx.strokeStyle = '#263243'; ctx.fillStyle = '#a3b0c2'; ctx.lineWidth = 1;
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
  if (requirement > 0) {  // the requirement: a vertical line at its CEP95
    ctx.strokeStyle = STATUS.marginal; ctx.lineWidth = 1.5 * dpr; ctx.setLineDash([2 * dpr, 3 * dpr]);
    ctx.beginPath(); ctx.moveTo(X(requirement), padT); ctx.lineTo(X(requirement), H - padB); ctx.stroke(); ctx.setLineDash([]);
  }
  const pr = s.predicted?.rmse;
  if (pr > 0) {
    ctx.strokeStyle = '#a3b0c2'; ctx.setLineDash([5 * dpr, 4 * dpr]); ctx.lineWidth = 1.5 * dpr;
    ctx.beginPath();
    for (let i = 0; i <= 90; i++) { const e = (xmax * i) / 90; const q = rayleighCdf(e, pr); i ? ctx.lineTo(X(e), Y(q)) : ctx.moveTo(X(e), Y(q)); }
    ctx.stroke(); ctx.setLineDash([]);
  }
  const mc = s.measured && s.measured.n !== 0 ? measuredCdf(s.measured) : null;
  if (mc) {
    ctx.strokeStyle = STATUS.ok; ctx.lineWidth = 2 * dpr;
    ctx.beginPath();
    mc.forEach(([e, p], i) => (i ? ctx.lineTo(X(e), Y(p)) : ctx.moveTo(X(e), Y(p))));
    const last = mc[mc.length - 1];
    if (last[0] < xmax) ctx.lineTo(X(xmax), Y(last[1]));
    ctx.stroke();
  } else {
    ctx.fillStyle = '#a3b0c2'; ctx.fillText('no measured errors yet', X(0.06 * xmax / 0.2), Y(0.62));
  }
  const lx = X(0.6 * xmax), step = 12 * dpr, y0 = H - padB - 3 * step;
  ctx.fillStyle = STATUS.ok; ctx.fillRect(lx, y0 - 3 * dpr, 14 * dpr, 2 * dpr);
  ctx.fillText('measured', lx + 18 * dpr, y0);
  ctx.fillStyle = '#a3b0c2'; ctx.fillRect(lx, y0 + step - 3 * dpr, 5 * dpr, 1.5 * dpr); ctx.fillRect(lx + 9 * dpr, y0 + step - 3 * dpr, 5 * dpr, 1.5 * dpr);
  ctx.fillText('predicted (CRB)', lx + 18 * dpr, y0 + step);
  ctx.fillStyle = STATUS.marginal; ctx.fillRect(lx + 6 * dpr, y0 + 2 * step - 8 * dpr, 2 * dpr, 9 * dpr);
  ctx.fillText('requirement', lx + 18 * dpr, y0 + 2 * step);
}

export async function refreshZones() {
  try { state.zones = await api('api/v1/zones'); renderZones(state.zones); } catch (e) { console.warn(e); }
}

// ---- anchors view (issue #17): colour by health from GET /api/v1/anchors (contract v1.1) ---------------
export async function refreshAnchors() {
  if (state.anchorHealth === false) return;  // the server has no such endpoint: asked once
  try {
    const list = await api('api/v1/anchors');
    state.anchorHealth = new Map(list.map((a) => [a.id, a]));
  } catch (e) {
    if (e.status === 404) { state.anchorHealth = false; $('anchors-note').textContent = 'Anchor health not served (GET /api/v1/anchors: 404)'; }
    else console.warn(e);
  }
  paintAnchors();
  if (state.selectedAnchor) renderAnchor();
}
function anchorHealth(id) { return state.anchorHealth instanceof Map ? state.anchorHealth.get(id)?.health || null : null; }
function paintAnchors() {
  const counts = { ok: 0, suspect: 0, silent: 0 };
  for (const [id, m] of state.anchorMarkers) {
    const h = anchorHealth(id), st = h?.state || 'unknown';
    if (counts[st] != null) counts[st]++;
    const el = m.getElement()?.querySelector('.anchor-icon');
    if (el) { el.dataset.health = st; el.style.setProperty('--ac', ANCHOR_COLOR[st] || ANCHOR_COLOR.unknown); }
  }
  if (state.anchorHealth instanceof Map) {
    $('anchors-note').textContent = `Anchors: ${counts.ok} ok · ${counts.suspect} suspect · ${counts.silent} silent (GET /api/v1/anchors)`;
  }
}
export function selectAnchor(id) {
  selectTag(null);
  state.selectedAnchor = id;
  setPanel(true);
  $('anchor-sel').hidden = false;
  renderAnchor();
}
function renderAnchor() {
  const id = state.selectedAnchor;
  if (!id) return;
  const a = (state.site?.anchors || []).find((x) => x.id === id) || {};
  const h = anchorHealth(id);
  const now = performance.now();
  const rej = state.anchorRejects.filter(([t, x]) => x === id && t >= now - 60000).length;
  const fixes = state.anchorFixes.length;
  $('anchor-id').textContent = id;
  const st = h?.state || 'unknown';
  $('anchor-state').textContent = st === 'unknown' ? 'no health' : st;
  $('anchor-state').dataset.health = st;
  const rows = [];
  const add = (k, v) => rows.push(`<dt>${k}</dt><dd data-field="${esc(k)}">${v}</dd>`);
  add('Position', `${(a.pos || []).map((v) => fmt(v, 2)).join(', ')} m`);
  if (h) {
    add('Health', esc(st));
    add('Reports/s', fmt(h.reports_per_s, 1));
    add('Rejected', pct(h.rejected_share));
    add('Residual mean', `${cm(h.residual_mean)} cm`);
    add('Bias', `${cm(h.bias)} cm`);
    add('Last heard', h.last_heard ? `${clock(h.last_heard)} (${age(Date.now() / 1000 - h.last_heard)} ago)` : '–');
  } else {
    add('Health', '<span class="muted">not served (GET /api/v1/anchors)</span>');
  }
  add('Rejected here', `${rej} of the last ${fixes} fixes this page saw (60 s)`);
  // The online calibration (web/calibration.js): learnt bias, sigma, applied, history.
  const cal = state.anchorHealth instanceof Map ? state.anchorHealth.get(id)?.calibration : null;
  for (const [k, v] of calibrationRows(cal, h)) add(k, v);
  const chart = cal ? historySvg(cal.history) : '';
  if (chart) add('Bias history', chart);
  $('anchor-details').innerHTML = rows.join('');
}
state.onAnchorClick = selectAnchor;
state.selectTag = selectTag;  // for the console and the browser tests
$('anchor-close').addEventListener('click', () => { state.selectedAnchor = null; $('anchor-sel').hidden = true; });

// ---- search: tags, items, shelves, zones and anchors, forgiving case, spaces and leading zeros --------
function searchItems() {
  const out = [];
  const ids = new Set([...state.kinds.keys(), ...state.tags.keys()]);
  for (const id of ids) { const k = state.kinds.get(id) || 'unknown'; out.push({ type: k === 'item' ? 'item' : 'tag', id, kind: k }); }
  for (const s of state.site?.shelves || []) out.push({ type: 'shelf', id: s.id });
  for (const z of state.site?.zones || []) out.push({ type: 'zone', id: z.id, name: z.name });
  for (const a of state.site?.anchors || []) out.push({ type: 'anchor', id: a.id });
  return out;
}
let pool = [];
export function fillSearchList() { pool = searchItems(); }
let suggestions = [], active = 0;
function showSuggestions() {
  const q = $('search').value;
  suggestions = search(pool, q);
  active = 0;
  const ul = $('search-suggest');
  if (!q.trim()) { ul.hidden = true; return; }
  ul.innerHTML = suggestions.length
    ? suggestions.map((s, i) => `<li role="option" data-i="${i}" class="${i === 0 ? 'active' : ''}"><b>${esc(s.id)}</b>${s.name ? ` ${esc(s.name)}` : ''} <span class="muted">${esc(s.type === 'tag' || s.type === 'item' ? s.kind : s.type)}</span></li>`).join('')
    : `<li class="muted none">Nothing matches “${esc(q.trim())}”</li>`;
  ul.hidden = false;
}
function choose(s) {
  $('search-suggest').hidden = true;
  if (!s) return;
  $('search').value = s.id;
  if (s.type === 'tag' || s.type === 'item') selectTag(s.id, true);
  else if (s.type === 'anchor') { selectAnchor(s.id); const a = state.site.anchors.find((x) => x.id === s.id); if (a) map.panTo(ll(a.pos[0], a.pos[1])); }
  else showPlace(s);
}
// A shelf or zone found by search: outlined on the map, fitted into view, and named in the panel.
let placeLayer = null;
function showPlace(s) {
  const src = s.type === 'shelf' ? state.site.shelves.find((x) => x.id === s.id) : state.site.zones.find((x) => x.id === s.id);
  if (!src) return;
  placeLayer?.remove();
  placeLayer = L.polygon(src.polygon.map(([x, y]) => ll(x, y)), { pane: 'plan', color: '#ffffff', weight: 3, fill: false, dashArray: '6 4', className: 'search-hit', interactive: false }).addTo(map);
  placeLayer.getElement()?.setAttribute('data-hit', `${s.type}:${s.id}`);
  fitBounds(placeLayer.getBounds(), 60, 4);
  $('place').hidden = false;
  $('place-title').textContent = `${s.type === 'shelf' ? 'Shelf' : 'Zone'} ${s.id}${src.name ? ` · ${src.name}` : ''}`;
  const onIt = [...state.tags.values()].filter((e) => e.fix && (s.type === 'zone' ? e.fix.zone === s.id : false)).length;
  $('place-body').textContent = s.type === 'zone'
    ? `${onIt} tags in this zone now.`
    : `Height ${fmt(src.height, 1)} m.`;
  if (s.type === 'zone') {
    setPanel(true);
    const card = document.querySelector(`.zone-card[data-zone-id="${CSS.escape(s.id)}"]`);
    if (card) { card.classList.add('flash'); card.scrollIntoView({ block: 'nearest' }); setTimeout(() => card.classList.remove('flash'), 2000); }
  }
}
$('place-close').addEventListener('click', () => { $('place').hidden = true; placeLayer?.remove(); placeLayer = null; });
$('search').addEventListener('input', showSuggestions);
$('search').addEventListener('keydown', (ev) => {
  const ul = $('search-suggest');
  if (ev.key === 'ArrowDown' || ev.key === 'ArrowUp') {
    ev.preventDefault();
    if (!suggestions.length) return;
    active = (active + (ev.key === 'ArrowDown' ? 1 : suggestions.length - 1)) % suggestions.length;
    ul.querySelectorAll('li').forEach((li, i) => li.classList.toggle('active', i === active));
  } else if (ev.key === 'Escape') ul.hidden = true;
});
$('search-suggest').addEventListener('mousedown', (ev) => {
  const li = ev.target.closest('li[data-i]');
  if (li) { ev.preventDefault(); choose(suggestions[Number(li.dataset.i)]); }
});
$('search').addEventListener('blur', () => setTimeout(() => { if (document.activeElement !== $('search')) $('search-suggest').hidden = true; }, 150));
$('search-form').addEventListener('submit', (ev) => {
  ev.preventDefault();
  if (!suggestions.length || $('search-suggest').hidden) showSuggestions();
  if (suggestions.length) choose(suggestions[active] || suggestions[0]);
});
$('sel-close').addEventListener('click', () => selectTag(null));
document.addEventListener('keydown', (ev) => {
  if (ev.key === 'Escape' && state.selected && document.activeElement?.tagName !== 'INPUT') selectTag(null);
  if (ev.key === '/' && document.activeElement?.tagName !== 'INPUT') { ev.preventDefault(); $('search').focus(); }
});

// ---- filters by kind and follow mode --------------------------------------------------------------------
document.querySelectorAll('input[data-kind-filter]').forEach((cb) => cb.addEventListener('change', () => {
  const k = cb.dataset.kindFilter;
  if (cb.checked) state.hiddenKinds.delete(k); else state.hiddenKinds.add(k);
  redrawAll();
}));
$('follow').addEventListener('change', (ev) => {
  state.follow = ev.target.checked;
  const e = state.tags.get(state.selected);
  if (state.follow && e?.fix) map.panTo(ll(e.fix.x, e.fix.y));
});

// ---- selection --------------------------------------------------------------------------------------------
let infoTimer = null;
export async function selectTag(id, pan = false) {
  stopPlayback(); clearHistory();
  clearInterval(infoTimer); infoTimer = null;
  state.selected = id; state.selectedInfo = null;
  if (state.highlight) { state.highlight.remove(); state.highlight = null; }
  if (!id) { $('selection').hidden = true; state.follow = false; $('follow').checked = false; return; }
  state.selectedAnchor = null; $('anchor-sel').hidden = true;
  setPanel(true);
  $('selection').hidden = false;
  $('sel-id').textContent = id;
  $('sel-kind').textContent = state.kinds.get(id) || '';
  $('hist-status').textContent = 'No history loaded.';
  resetPlaybackUi();
  setRange(300);
  const e = state.tags.get(id);
  if (e?.fix) {
    state.highlight = L.circleMarker(ll(e.fix.x, e.fix.y), { pane: 'live', radius: 13, color: '#ffffff', weight: 2.5, fill: false, interactive: false, className: 'sel-ring' }).addTo(map);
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
        pan = false;
      }
      renderSelection();
    } catch (err) {
      if (state.selected !== id) return;
      // A tag the server does not know is not asked for again every 5 s: say so, with suggestions.
      if (err.status === 404 || err.status === 400) {
        clearInterval(infoTimer); infoTimer = null;
        const near = search(pool, id).filter((s) => s.id !== id).slice(0, 3).map((s) => s.id);
        state.selectedInfo = { error: `No tag “${id}” on this server.${near.length ? ` Did you mean ${near.join(', ')}?` : ''}` };
      } else state.selectedInfo = { error: err.message };
      renderSelection();
    }
  };
  await fetchInfo();
  if (state.selected === id && !state.selectedInfo?.error) infoTimer = setInterval(fetchInfo, 5000);
  if (!state.selectedInfo?.error) loadHistory();
}

const STATE_TEXT = { settling: 'settling (just stopped)', at_rest: 'at rest', moving: 'moving' };
export function renderSelection() {
  const id = state.selected;
  if (!id) return;
  const info = state.selectedInfo || {};
  const live = state.tags.get(id)?.fix;
  const f = live && (!info.last || live.t >= info.last.t) ? live : info.last;
  const rows = [];
  const add = (k, v, cls = '') => rows.push(`<dt>${k}</dt><dd class="${cls}" data-field="${esc(k)}">${v}</dd>`);
  if (info.error) add('Error', esc(info.error), 'bad');
  const it = info.item;
  if (it?.state) add('State', `<span class="state-${it.state}">${STATE_TEXT[it.state] || esc(it.state)}</span>`);
  if (f) {
    const a = Date.now() / 1000 - f.t;
    add('Last fix', `${clock(f.t)} <span class="muted">(${age(a)} ago)</span>`);
    add('Position', `${fmt(f.x, 2)}, ${fmt(f.y, 2)}${f.z != null ? `, ${fmt(f.z, 2)}` : ''} m`);
    if (Array.isArray(f.cov)) {
      const { major, minor } = covAxes(f.cov);
      add('Uncertainty', `σ ${cm(Math.sqrt(f.cov[0] + f.cov[2]))} cm · 95 % ellipse ${cm(K95 * major)} × ${cm(K95 * minor)} cm`);
    }
    add('Zone', f.zone ? `<span style="color:${state.zoneColor.get(f.zone) || 'inherit'}">${esc(f.zone)}</span>` : '<span class="muted">none</span>');
    add('Anchors used', `${f.anchors ?? '–'}`);
    add('Rejected', f.rejected?.length ? `<span class="bad">✗ ${f.rejected.map(esc).join(', ')}</span>` : '<span class="muted">none</span>');
    add('Residual', `${cm(f.residual)} cm`);
    add('Source', `${esc(f.source ?? '–')}${f.filtered ? ' · filtered' : ''}`);
  } else if (!info.error) {
    add('Last fix', '<span class="muted">none yet</span>');
  }
  if (it) {
    // A moving item is on no shelf: the shelf it rested on is history, not where it is.
    const moving = it.state === 'moving';
    add('Shelf', moving ? '<span class="muted">none while moving</span>' : it.shelf ? esc(it.shelf) : '<span class="muted">not on a shelf</span>');
    add('Item zone', it.zone ? esc(it.zone) : '<span class="muted">none</span>');
    if (!moving) {
      add('Item position', `${(it.pos || []).map((v) => fmt(v, 2)).join(', ')} m · σ ${cm(it.sigma)} cm`);
      add('Resting since', clock(it.since));
    }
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
      const r = await fetch(a.href, { headers: authHeaders() });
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

// Distance for a tag that moves, from the server's smoothed track (the export with smoothed=1), so that
// fix noise is not summed as metres; tags at rest (items, reference tags) get none.
async function smoothedDistance(id, from, to) {
  const q = new URLSearchParams({ tags: id, from: String(from), to: String(to), format: 'ndjson', smoothed: '1' });
  const r = await fetch(`api/v1/export?${q}`, { headers: authHeaders(), cache: 'no-store' });
  if (!r.ok) return null;
  const pts = (await r.text()).split('\n').filter((l) => l.trim()).map((l) => JSON.parse(l));
  return pathLength(splitAtGaps(pts).flat(), 0.02);
}

// The track's canvas goes with the track: an empty full-size canvas left on the map was one more layer
// to composite under every draw of the markers (#20.11). Leaflet adds the renderer again with a track.
function clearHistory() {
  layers.history.clearLayers(); state.history = null;
  historyRenderer.remove();
}

const HIST_BINS = 10;
const binColor = (b) => rgbCss(viridis(0.2 + (0.8 * b) / Math.max(1, HIST_BINS - 1)));
let historySeq = 0;
async function loadHistory() {
  const id = state.selected, { from, to } = getRange();
  if (!id || from == null || to == null) return;
  updateExportLinks();
  const seq = ++historySeq;
  stopPlayback(); clearHistory(); resetPlaybackUi();
  $('hist-status').textContent = 'Loading…';
  let pts;
  try { pts = await fetchTrack(id, from, to); } catch (e) { if (seq === historySeq) $('hist-status').textContent = `Failed: ${e.message}`; return; }
  if (seq !== historySeq || state.selected !== id) return;
  if (!pts.length) { $('hist-status').textContent = `No fixes between ${clock(from)} and ${clock(to)}.`; return; }
  const t0 = pts[0].t, t1 = pts[pts.length - 1].t;
  const gap = gapThreshold(pts);
  const segments = splitAtGaps(pts, gap);
  state.history = { id, pts, t0, t1, idx: 0, segments, gap };
  // Coloured by time (old dark, new bright), one polyline per time bin of each unbroken piece.
  let lines = 0;
  const colours = new Set();
  for (const seg of segments) {
    for (const { bin, pts: bp } of timeBins(seg, t0, t1, HIST_BINS)) {
      if (bp.length < 2) continue;
      colours.add(bin);
      L.polyline(bp.map((p) => ll(p.x, p.y)), { renderer: historyRenderer, color: binColor(bin), weight: 3, opacity: 0.9, interactive: false, className: 'hist-line' }).addTo(layers.history);
      lines++;
    }
  }
  state.history.lines = lines; state.history.colours = colours.size;
  const kind = state.kinds.get(id) || 'unknown';
  const moving = MOVING.has(kind) || state.selectedInfo?.item?.state === 'moving';
  const gaps = segments.length - 1;
  const base = `${pts.length} fixes, ${clock(t0)}–${clock(t1)}${gaps ? `, ${gaps} gap${gaps > 1 ? 's' : ''} over ${fmt(gap, 1)} s (not drawn)` : ''}`;
  $('hist-status').textContent = moving ? `${base}; distance…` : `${base}; at rest, no distance counted.`;
  $('hist-legend').hidden = false;
  $('hist-t0').textContent = clock(t0); $('hist-t1').textContent = clock(t1);
  if (moving) {
    smoothedDistance(id, from, to).then((d) => {
      if (seq === historySeq) $('hist-status').textContent = `${base}; ${d == null ? 'distance unavailable' : `${fmt(d, 1)} m travelled (smoothed track)`}.`;
    }).catch(() => { if (seq === historySeq) $('hist-status').textContent = `${base}.`; });
  }
  state.history.head = L.marker(ll(pts[0].x, pts[0].y), {
    icon: L.divIcon({ className: '', html: '<div class="playhead" id="playhead"></div>', iconSize: [14, 14], iconAnchor: [7, 7] }), pane: 'playhead',
  }).addTo(layers.history);
  const slider = $('play-slider');
  slider.max = String(Math.max(1, Math.round((t1 - t0) * 10)));  // 0.1 s steps
  slider.value = '0'; slider.disabled = false; $('play').disabled = false;
  seek(t0);
}
function resetPlaybackUi() {
  const s = $('play-slider'); s.value = '0'; s.max = '0'; s.disabled = true;
  $('play').disabled = true; $('play').innerHTML = '&#9654;'; $('play-time').textContent = '–';
  $('hist-legend').hidden = true;
}
function seek(t) {
  const h = state.history;
  if (!h) return;
  t = Math.min(Math.max(t, h.t0), h.t1);
  state.play.t = t;
  // Binary search for the last point at or before t, then interpolate to the next (not across a gap).
  let lo = 0, hi = h.pts.length - 1;
  while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (h.pts[mid].t <= t) lo = mid; else hi = mid - 1; }
  const a = h.pts[lo], b = h.pts[Math.min(lo + 1, h.pts.length - 1)];
  const f = b.t > a.t && b.t - a.t <= h.gap ? (t - a.t) / (b.t - a.t) : 0;
  h.head.setLatLng(ll(a.x + f * (b.x - a.x), a.y + f * (b.y - a.y)));
  $('play-slider').value = String(Math.round((t - h.t0) * 10));
  const inGap = b.t - a.t > h.gap && t > a.t;
  $('play-time').textContent = `${clock(t)} · fix ${lo + 1}/${h.pts.length} · ${fmt(a.x, 2)}, ${fmt(a.y, 2)} m${a.zone ? ` · ${a.zone}` : ''}${inGap ? ' · not heard' : ''}`;
}
let playRaf = 0;
function playFrame(ts) {
  if (!state.play.on) return;
  const h = state.history;
  if (!h) { stopPlayback(); return; }
  const dt = (ts - state.play.last) / 1000;
  state.play.last = ts;
  const next = state.play.t + dt * Number($('play-speed').value);
  seek(next);
  if (next >= h.t1) { stopPlayback(); return; }
  playRaf = requestAnimationFrame(playFrame);
}
// While playing back, the live layer is paused and dimmed, so live markers do not move over the track.
function setLivePaused(paused) {
  map.getContainer().classList.toggle('playing', paused);
  $('play-note').hidden = !paused;
  if (!paused) redrawAll();  // what arrived while playing is drawn at once
}
function stopPlayback() {
  const was = state.play.on;
  state.play.on = false; cancelAnimationFrame(playRaf);
  $('play').innerHTML = '&#9654;';
  if (was) setLivePaused(false);
}
$('play').addEventListener('click', () => {
  const h = state.history;
  if (!h) return;
  if (state.play.on) { stopPlayback(); return; }
  if (state.play.t >= h.t1) seek(h.t0);
  state.play.on = true; state.play.last = performance.now();
  $('play').innerHTML = '&#10074;&#10074;';
  setLivePaused(true);
  playRaf = requestAnimationFrame(playFrame);
});
$('play-slider').addEventListener('input', (ev) => { const h = state.history; if (h) seek(h.t0 + Number(ev.target.value) / 10); });
