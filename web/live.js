// The live layer: one entry per tag, updated in place from the feed's fixes. Cost (issue #20.11): the
// many markers (items, reference tags, and every vehicle's trail and 95 % ellipse) are drawn by one
// canvas layer (MarkerCanvas), only when data changed them, never per animation frame; AGVs and people
// are a few DOM markers (icon, heading, label) moved in 2D (L_DISABLE_3D: no layer per marker).
// ingest() marks tags dirty and asks for one draw pass, at most every DRAW_MS. The page's other periodic
// DOM writes (counters, the liveness pill, the selection's figures) go through the same pass (inFrame),
// so that a second's changes cost at most DRAW_MS's frames, not a frame per timer.
import { api } from './api.js';
import { K95, covAxes } from './geometry.js';
import { declutterLabels, ll, map } from './floorplan.js';
import { countTags, TAG_LIVE_MS } from './liveness.js';
import { KIND_COLOR } from './palette.js';
import { fillSearchList, renderSelection, selectTag } from './panels.js';
import { state, $, MOVING, STALE_SECONDS, TRAIL_MAX_POINTS, TRAIL_SECONDS } from './state.js';

const L = window.L;
// The feed batches fixes every 100 ms; drawing at most 5 times a second halves the canvas uploads, and an
// AGV at 1.5 m/s steps 30 cm a draw: 4 px at the whole-site zoom.
const DRAW_MS = 200;
const labelWidth = new Map();  // px, per vehicle id: its label measured once

// One canvas for every tag marker, trail, ellipse and vehicle label. Redrawn on data (draw()) and when
// the view changes; in between the browser only composites it. Shapes beside colours: AGV square with
// its heading arrow, person circle, unknown ringed circle, item small square, reference diamond.
const MarkerCanvas = L.Layer.extend({
  onAdd(m) {
    this._canvas = L.DomUtil.create('canvas', 'marker-canvas');
    m.getPane('live').appendChild(this._canvas);
    // Drawn through an OffscreenCanvas: its frames go to the compositor without a frame of the page's
    // own (style, layout, paint, commit) per draw, which cost a third of the draw pass here (#20.11).
    this._off = this._canvas.transferControlToOffscreen ? this._canvas.transferControlToOffscreen() : this._canvas;
    m.on('moveend zoomend resize viewreset', this._reset, this);
    m.on('zoomstart', this._hide, this);
    this._reset();
  },
  onRemove(m) { this._canvas.remove(); m.off('moveend zoomend resize viewreset', this._reset, this); m.off('zoomstart', this._hide, this); },
  _hide() { this._canvas.style.visibility = 'hidden'; },
  _reset() {
    const size = map.getSize(), dpr = window.devicePixelRatio || 1;
    this._origin = map.containerPointToLayerPoint([0, 0]);
    L.DomUtil.setPosition(this._canvas, this._origin);
    this._off.width = size.x * dpr; this._off.height = size.y * dpr;
    this._canvas.style.width = `${size.x}px`; this._canvas.style.height = `${size.y}px`;
    this._canvas.style.visibility = '';
    this.draw();
  },
  draw() {
    const c = this._off;
    if (!c) return;
    const ctx = c.getContext('2d'), dpr = window.devicePixelRatio || 1;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, c.width, c.height);
    const size = map.getSize();
    this.drawn = 0;
    // CRS.Simple is linear: the site's metres to container pixels by one scale and offset, instead of a
    // Leaflet LatLng and Point per marker and trail point.
    const o = map.latLngToContainerPoint(ll(0, 0)), u = map.latLngToContainerPoint(ll(1, 1));
    const sx = u.x - o.x, sy = u.y - o.y, ox = o.x, oy = o.y;
    // Vehicles' 20 s trails and 95 % ellipses first, under every marker.
    for (const e of state.tags.values()) {
      if (!e.vehicle || !e.fix || !e.shown || !e.marker._map) continue;
      const color = KIND_COLOR[e.kind] || KIND_COLOR.unknown;
      ctx.globalAlpha = e.stale ? 0.3 : 0.6; ctx.strokeStyle = color; ctx.lineWidth = 2;
      ctx.beginPath();
      e.trail.forEach(([x, y], i) => { const px = ox + x * sx, py = oy + y * sy; if (i) ctx.lineTo(px, py); else ctx.moveTo(px, py); });
      ctx.stroke();
      const f = e.fix;
      if (Array.isArray(f.cov) && f.cov.length === 3) {
        const { major, minor, angle } = covAxes(f.cov), k = K95 * Math.abs(sx);
        if (2 * k * major > 3) {  // drawn once it is more than 3 px across
          ctx.beginPath(); ctx.ellipse(ox + f.x * sx, oy + f.y * sy, k * major, k * minor, -angle, 0, 2 * Math.PI);
          ctx.globalAlpha = 0.15; ctx.fillStyle = color; ctx.fill(); ctx.globalAlpha = 0.8; ctx.lineWidth = 1; ctx.stroke();
        }
      }
    }
    // The resting markers (items, reference tags; ~200 at the demo site), one path per kind and state.
    const now = performance.now(), vehicles = [], groups = new Map();
    for (const e of state.tags.values()) {
      if (!e.fix || !e.shown || !e.marker._map) continue;
      const x = ox + e.fix.x * sx, y = oy + e.fix.y * sy;
      if (x < -20 || y < -20 || x > size.x + 20 || y > size.y + 20) { e.px = null; continue; }
      if (e.px) { e.px.x = x; e.px.y = y; } else e.px = { x, y };
      if (e.vehicle) { vehicles.push(e); continue; }
      const key = `${e.kind}|${e.silent ? 1 : 0}`;
      let g = groups.get(key); if (!g) groups.set(key, (g = []));
      g.push(e.px);
      this.drawn++;
    }
    ctx.strokeStyle = '#0e131a'; ctx.lineWidth = 1;
    for (const [key, pts] of groups) {
      const [kind, silent] = key.split('|');
      ctx.globalAlpha = silent === '1' ? 0.35 : 1;
      ctx.fillStyle = KIND_COLOR[kind] || KIND_COLOR.unknown;
      ctx.beginPath();
      for (const p of pts) {
        if (kind === 'reference') { const r = 5.5; ctx.moveTo(p.x, p.y - r); ctx.lineTo(p.x + r, p.y); ctx.lineTo(p.x, p.y + r); ctx.lineTo(p.x - r, p.y); ctx.closePath(); }
        else if (kind === 'item') ctx.rect(p.x - 3.5, p.y - 3.5, 7, 7);
        else { ctx.moveTo(p.x + 4, p.y); ctx.arc(p.x, p.y, 4, 0, 2 * Math.PI); }
      }
      ctx.fill(); ctx.stroke();
    }
    for (const e of vehicles) {
      const p = e.px, color = KIND_COLOR[e.kind] || KIND_COLOR.unknown;
      ctx.globalAlpha = (now - e.rx) / 1000 > STALE_SECONDS ? 0.45 : 1;
      ctx.save(); ctx.translate(p.x, p.y);
      if (e.heading != null) ctx.rotate(-e.heading);  // the map's y is up, the canvas's down
      ctx.lineWidth = 1.5; ctx.strokeStyle = '#0e131a'; ctx.fillStyle = color;
      ctx.beginPath();
      if (e.kind === 'person') ctx.arc(0, 0, 6, 0, 2 * Math.PI);
      else if (e.kind === 'unknown') ctx.arc(0, 0, 5.5, 0, 2 * Math.PI);
      else ctx.roundRect ? ctx.roundRect(-7, -6, 14, 12, 2.5) : ctx.rect(-7, -6, 14, 12);
      ctx.fill();
      if (e.kind === 'unknown') { ctx.strokeStyle = '#f2f2f2'; }
      ctx.stroke();
      ctx.beginPath(); ctx.moveTo(9.5, 0); ctx.lineTo(3.5, -3.8); ctx.lineTo(3.5, 3.8); ctx.closePath();  // heading arrow
      ctx.fillStyle = '#fff'; ctx.fill(); ctx.lineWidth = 1; ctx.strokeStyle = '#0e131a'; ctx.stroke();
      ctx.restore();
      this.drawn++;
    }
    // Vehicle labels, decluttered together with the plan's labels (floorplan.js).
    ctx.globalAlpha = 1;
    ctx.font = '700 10.5px system-ui, -apple-system, "Segoe UI", Roboto, "Noto Sans", "DejaVu Sans", sans-serif';
    const boxes = map.getZoom() < 1 ? [] : vehicles.map((e) => {
      let w = labelWidth.get(e.id);
      if (!w) { w = ctx.measureText(e.id).width + 4; labelWidth.set(e.id, w); }
      return { id: e.id, x: e.px.x + 10, y: e.px.y - 22, w, h: 14, prio: state.selected === e.id ? 5 : 3 };
    });
    const shown = declutterLabels(boxes);
    state.vehLabels = [];
    boxes.forEach((b, i) => {
      if (!shown[i]) return;
      ctx.fillStyle = 'rgba(14, 19, 26, 0.85)'; ctx.fillRect(b.x, b.y, b.w, b.h);
      ctx.fillStyle = '#d8dfe9'; ctx.fillText(b.id, b.x + 2, b.y + 11);
      state.vehLabels.push(b);
    });
    ctx.globalAlpha = 1;
  },
  // The canvas marker nearest to a container point, within `r` px.
  pick(pt, r = 8) {
    let best = null, bd = Infinity;
    for (const e of state.tags.values()) {
      if (!e.px || !e.shown || !e.marker._map) continue;
      const d = (e.px.x - pt.x) ** 2 + (e.px.y - pt.y) ** 2, rr = e.vehicle ? r + 4 : r;
      if (d < rr * rr && d - (e.vehicle ? 40 : 0) < bd) { bd = d - (e.vehicle ? 40 : 0); best = e; }
    }
    return best;
  },
});
export const markerCanvas = new MarkerCanvas();
markerCanvas.addTo(map);
map.on('click', (ev) => { const e = markerCanvas.pick(ev.containerPoint); if (e) selectTag(e.id); });
map.on('mousemove', (ev) => {
  const e = markerCanvas.pick(ev.containerPoint), c = map.getContainer();
  const cursor = e ? 'pointer' : '', title = e ? `${e.id} (${e.kind})` : '';
  if (c.style.cursor !== cursor) c.style.cursor = cursor;
  if (c.title !== title) c.title = title;
});

export function kindShown(kind) { return !state.hiddenKinds.has(kind); }

export function tagEntry(id) {
  let e = state.tags.get(id);
  if (e) return e;
  const kind = state.kinds.get(id) || 'unknown';
  e = { id, kind, fix: null, trail: [], heading: null, marker: null, vehicle: false, stale: false, shown: kindShown(kind), rx: null };
  e.vehicle = MOVING.has(kind);  // a trail, a heading and a label
  // Drawn by the marker canvas; `marker._map` is set while the tag is on the map (the tests read it).
  e.marker = { _map: null, getElement: () => null, remove() { this._map = null; } };
  if (kind === 'unknown') refreshKindsSoon();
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
          e.marker._map = null;
          state.tags.delete(t.id);
          if (e.fix) ingest([e.fix], e.rx);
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
export function ingest(fixes, now, refT = null) {
  for (const f of fixes) {
    if (!f || !f.tag || !Number.isFinite(f.x) || !Number.isFinite(f.y)) continue;
    const e = tagEntry(f.tag);
    const prev = e.fix;
    if (prev && f.t < prev.t) continue;  // late duplicate
    e.fix = f;
    e.rx = refT == null ? now : now - 1000 * Math.max(0, refT - f.t);
    if (refT == null) state.lastFixRx = now;
    countFix(f, now);
    // Resting tags (items, references) report often without moving: redraw only a visible change.
    if (!e.vehicle && prev && e.marker._map && Math.abs(f.x - prev.x) < 0.005 && Math.abs(f.y - prev.y) < 0.005 && !e.silent) continue;
    if (e.vehicle) {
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
  }
  requestDraw();
}
export function newestT(fixes) { let t = -Infinity; for (const f of fixes || []) if (f && f.t > t) t = f.t; return t; }

// What this page saw per zone over the last minute: fixes, anchors used and anchors rejected (the
// zone ranking's reasons), and per anchor how often fixes rejected it (the anchors view).
function countFix(f, now) {
  state.fixTimes.push(now);
  if (f.zone) {
    let a = state.zoneFixTimes.get(f.zone); if (!a) state.zoneFixTimes.set(f.zone, (a = [])); a.push(now);
    if (MOVING.has(state.kinds.get(f.tag) || 'unknown') || (state.kinds.get(f.tag) === 'reference')) {
      let z = state.zoneSeen.get(f.zone); if (!z) state.zoneSeen.set(f.zone, (z = []));
      z.push([now, f.anchors || 0, f.rejected || null]);
    }
  }
  if (f.rejected?.length) for (const a of f.rejected) state.anchorRejects.push([now, a]);
  state.anchorFixes.push(now);
  if (state.selected === f.tag) state.selectionDirty = true;
}
export function zoneSeenSummary(now = performance.now()) {
  const out = new Map(), cut = now - 60000;
  for (const [zone, rows] of state.zoneSeen) {
    let k = 0; while (k < rows.length && rows[k][0] < cut) k++;
    if (k) rows.splice(0, k);
    const s = { fixes: rows.length, anchorsSum: 0, rejected: new Map() };
    for (const [, n, rej] of rows) { s.anchorsSum += n; if (rej) for (const a of rej) s.rejected.set(a, (s.rejected.get(a) || 0) + 1); }
    out.set(zone, s);
  }
  return out;
}

function drawTag(e) {
  e.marker._map = e.shown ? map : null;
  if (e.vehicle && e.shown && state.highlight && state.selected === e.id) state.highlight.setLatLng(ll(e.fix.x, e.fix.y));
  if (e.vehicle && e.shown && state.follow && state.selected === e.id) follow(ll(e.fix.x, e.fix.y));
}

// Follow mode: keep the selected tag inside the middle 60 % of the view, panning when it leaves it.
function follow(pos) {
  const p = map.latLngToContainerPoint(pos), s = map.getSize();
  if (p.x < 0.2 * s.x || p.x > 0.8 * s.x || p.y < 0.2 * s.y || p.y > 0.8 * s.y) map.panTo(pos, { animate: true, duration: 0.4 });
}

let drawTimer = null, lastDraw = 0, canvasDirty = false;
const frameTasks = new Map();  // key -> function: DOM writes waiting for the next pass (the last one per key)
export function requestDraw() {
  if (drawTimer) return;
  const wait = Math.max(0, DRAW_MS - (performance.now() - lastDraw));
  drawTimer = setTimeout(() => requestAnimationFrame(drawPass), wait);
}
// Runs fn in the next draw pass (within DRAW_MS), in the same frame as the canvas: a periodic DOM write
// (a counter, the pill) then costs no frame of its own.
export function inFrame(key, fn) { frameTasks.set(key, fn); requestDraw(); }
export function drawPass() {
  drawTimer = null;
  lastDraw = performance.now();
  const tasks = [...frameTasks.values()];
  frameTasks.clear();
  for (const fn of tasks) fn();
  if (state.play.on) return;  // paused while playing back: the fixes stay dirty until playback stops
  const any = state.dirty.size > 0 || canvasDirty;
  for (const id of state.dirty) {
    const e = state.tags.get(id);
    if (!e || !e.fix) continue;
    drawTag(e);
  }
  state.dirty.clear();
  canvasDirty = false;
  if (any) { state.draws = (state.draws || 0) + 1; markerCanvas.draw(); }
}
// Everything again (a filter changed, playback ended).
export function redrawAll() {
  for (const e of state.tags.values()) { e.shown = kindShown(e.kind); if (e.fix) state.dirty.add(e.id); }
  requestDraw();
}

// Once a second (app.js): the counters, faded markers, and the selection's figures, written in the next
// draw pass.
export function tick() {
  inFrame('tick', () => {
    if (state.selectionDirty) { state.selectionDirty = false; renderSelection(); }
    updateCounters();
  });
}
const setText = (id, v) => { const el = $(id); if (el.textContent !== v) el.textContent = v; };

function updateCounters() {
  const now = performance.now(), cut = now - 5000;
  let k = 0; while (k < state.fixTimes.length && state.fixTimes[k] < cut) k++;
  if (k) state.fixTimes.splice(0, k);
  for (const arr of [state.anchorRejects, state.anchorFixes]) {
    let j = 0; while (j < arr.length && (arr[j][0] ?? arr[j]) < now - 60000) j++;
    if (j) arr.splice(0, j);
  }
  setText('fix-rate', (state.fixTimes.length / 5).toFixed(1));
  const rx = [];
  let canvasChanged = false;
  for (const e of state.tags.values()) {
    if (!e.fix) continue;
    rx.push(e.rx);
    const age = (now - e.rx) / 1000;
    const silent = now - e.rx > TAG_LIVE_MS;
    if (silent !== !!e.silent) { e.silent = silent; canvasChanged = true; }
    const stale = e.vehicle && age > STALE_SECONDS;
    if (stale !== !!e.stale) { e.stale = stale; canvasChanged = true; }
  }
  if (canvasChanged) canvasDirty = true;  // drawn by this very pass (tick runs before the canvas)
  const { live, silent } = countTags(rx, now);
  state.counts = { live, silent };
  setText('count-tags', String(live));
  setText('count-silent', String(silent));
  if ($('count-silent-wrap').hidden !== (silent === 0)) $('count-silent-wrap').hidden = silent === 0;
}
