// The live layer: one entry per tag with its marker, trail and 95 % ellipse, updated in place from the
// feed's fixes (ingest marks tags dirty; one requestAnimationFrame pass draws them), and the top bar's
// counters.
import { api } from './api.js';
import { esc } from './format.js';
import { covAxes, ellipseXY } from './geometry.js';
import { ll, layers, liveRenderer } from './floorplan.js';
import { advancePlayback, fillSearchList, renderSelection, selectTag } from './panels.js';
import { state, $, KIND_COLOR, MOVING, STALE_SECONDS, TRAIL_MAX_POINTS, TRAIL_SECONDS } from './state.js';

const L = window.L;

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

export function tagEntry(id) {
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
export function ingest(fixes, now, refT = null) {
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
export function newestT(fixes) { let t = -Infinity; for (const f of fixes || []) if (f && f.t > t) t = f.t; return t; }
function countFix(f, now) {
  state.fixTimes.push(now);
  if (f.zone) { let a = state.zoneFixTimes.get(f.zone); if (!a) state.zoneFixTimes.set(f.zone, (a = [])); a.push(now); }
  if (state.selected === f.tag) state.selectionDirty = true;
}

function drawTag(e) {
  const f = e.fix;
  const pos = ll(f.x, f.y);
  if (!e.marker._map) e.marker.addTo(layers.live);
  e.marker.setLatLng(pos);
  if (state.highlight && state.selected === e.id) state.highlight.setLatLng(pos);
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

let lastPanelTick = 0;
export function frame(ts) {
  if (state.dirty.size) {
    for (const id of state.dirty) { const e = state.tags.get(id); if (e && e.fix) drawTag(e); }
    state.dirty.clear();
  }
  if (state.play.on) advancePlayback(ts);
  if (ts - lastPanelTick > 250) {
    lastPanelTick = ts;
    if (state.selectionDirty) { state.selectionDirty = false; renderSelection(); }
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

