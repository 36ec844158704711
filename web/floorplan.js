// The floor plan: the Leaflet map in the site's metres (L.CRS.Simple, a LatLng is (y, x)), its panes and
// layer groups, and the site's shelves, aisles, zones, anchors and reference points from GET /api/v1/site.
// Leaflet's minified build (index.html loads it as a classic script before the modules): a third of the
// bytes of its ES module source, which matters where the server compresses each static file on the fly.
import { esc, fmt } from './format.js';
import { declutter } from './labels.js';
import { KIND_COLOR } from './palette.js';
import { state, $, ZONE_PALETTE } from './state.js';

const L = window.L;
export const ll = (x, y) => L.latLng(y, x);

export const map = L.map('map', {
  crs: L.CRS.Simple, zoomSnap: 0.25, zoomDelta: 0.5, wheelPxPerZoomLevel: 90, minZoom: -3, maxZoom: 7,
  attributionControl: false, preferCanvas: false,
});
state.map = map;  // for the console and the browser tests
map.createPane('floor').style.zIndex = 200;
map.createPane('heat').style.zIndex = 250;
map.createPane('plan').style.zIndex = 300;
// The marker canvas's pane sits above the plan's labels and anchors (Leaflet's marker and tooltip panes,
// 600 and 650): a composited canvas under them made each label above it a composited layer of its own
// (issue #20.11: 52 layers at the demo site, 19 now).
map.createPane('live').style.zIndex = 660;
map.createPane('history').style.zIndex = 420;   // a loaded track (panels.js), under anchors and labels
map.createPane('playhead').style.zIndex = 670;  // playback's head, over the track and the live markers
export const historyRenderer = L.canvas({ padding: 0.3, pane: 'history' });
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
export const layers = {
  floor: L.layerGroup().addTo(map), zones: L.layerGroup().addTo(map), plan: L.layerGroup().addTo(map),
  anchors: L.layerGroup().addTo(map), live: L.layerGroup().addTo(map), history: L.layerGroup().addTo(map),
  heat: null,
};
let siteBounds = null;
// Leaflet snaps fitBounds to whole zooms without 3D transforms (L_DISABLE_3D, index.html); the plan has
// no tiles, so a quarter-step zoom fits the site to the view instead.
export function fitBounds(b, pad = 16, maxZoom = 7) {
  const s = map.getSize(), sw = b.getSouthWest(), ne = b.getNorthEast();
  const z = Math.log2(Math.min((s.x - 2 * pad) / Math.max(1e-6, ne.lng - sw.lng), (s.y - 2 * pad) / Math.max(1e-6, ne.lat - sw.lat)));
  map.setView(b.getCenter(), Math.min(maxZoom, Math.floor(z * 4) / 4), { animate: false });
}
export function fitSite() { if (siteBounds) fitBounds(siteBounds); }

// Shelf labels only where they fit; anchor and vehicle labels from a middle zoom on.
function updateLabelClasses() {
  const z = map.getZoom(), c = map.getContainer().classList;
  c.toggle('hide-shelf-labels', z < 2.75);
  c.toggle('hide-anchor-labels', z < 2);
  c.toggle('hide-veh-labels', z < 1);
}
map.on('zoomend', updateLabelClasses);

// Label decluttering (labels.js): of overlapping labels the more important one stays (the selected tag,
// then vehicles, zones, anchors, shelves). The plan's labels only move with the view, so their boxes
// are measured once per view; the vehicles' labels are drawn on the marker canvas (live.js), which
// passes their boxes in and draws the ones this returns true for.
let staticBoxes = null;
map.on('moveend zoomend resize', () => { staticBoxes = null; });
const PRIO = { 'shelf-label': 0, 'anchor-label': 1, 'zone-label': 2 };
function measureStatic() {
  const c = map.getContainer().getBoundingClientRect(), out = [];
  for (const el of map.getContainer().querySelectorAll('.leaflet-tooltip.shelf-label, .leaflet-tooltip.anchor-label, .leaflet-tooltip.zone-label')) {
    const r = el.getBoundingClientRect();
    const cls = ['shelf-label', 'anchor-label', 'zone-label'].find((k) => el.classList.contains(k));
    out.push({ el, x: r.x - c.x, y: r.y - c.y, w: r.width, h: r.height, prio: PRIO[cls] });
  }
  return out;
}
// The plan's labels change their visibility at most once a second (and at once when the view changed):
// each change repaints the map's layer, and vehicles pass labels all the time. In between, a vehicle
// label that would cover a shown plan label is not drawn, so no two labels overlap at any moment.
const PLAN_LABELS_MS = 1000;
let lastFull = -Infinity;
export function declutterLabels(extra = []) {
  const now = performance.now();
  const full = !staticBoxes || now - lastFull >= PLAN_LABELS_MS;
  if (!staticBoxes) staticBoxes = measureStatic();
  if (!full) {
    const fixed = staticBoxes.filter((b) => b.el.style.visibility !== 'hidden').map((b) => ({ ...b, prio: 99 }));
    return declutter(fixed.concat(extra)).slice(fixed.length);
  }
  lastFull = now;
  const boxes = staticBoxes.concat(extra);
  const shown = declutter(boxes);
  for (let i = 0; i < staticBoxes.length; i++) {
    const v = shown[i] ? '' : 'hidden';
    if (staticBoxes[i].el.style.visibility !== v) staticBoxes[i].el.style.visibility = v;
  }
  return shown.slice(staticBoxes.length);
}

export function aisleQuads(polyline, width) {
  const out = [];
  for (let i = 0; i + 1 < polyline.length; i++) {
    const [x1, y1] = polyline[i], [x2, y2] = polyline[i + 1];
    const len = Math.hypot(x2 - x1, y2 - y1) || 1, nx = (-(y2 - y1) / len) * width / 2, ny = ((x2 - x1) / len) * width / 2;
    out.push([ll(x1 + nx, y1 + ny), ll(x2 + nx, y2 + ny), ll(x2 - nx, y2 - ny), ll(x1 - nx, y1 - ny)]);
  }
  return out;
}

export function drawSite(site) {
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
      icon: L.divIcon({ className: '', html: `<div class="anchor-icon" data-anchor-id="${esc(a.id)}"><span class="anchor-mark"></span></div>`, iconSize: [12, 11], iconAnchor: [6, 7] }),
      keyboard: false, title: `${a.id} (z ${fmt(a.pos[2], 1)} m)`,
    }).addTo(layers.anchors);
    m.bindTooltip(esc(a.id), { permanent: true, direction: 'bottom', offset: [0, 4], className: 'anchor-label' });
    m.on('click', () => state.onAnchorClick?.(a.id));  // panels.js sets it (no import cycle with the map)
    state.anchorMarkers.set(a.id, m);
  }
  // Reference tags: their surveyed position as a small cross (their live fix is drawn over it).
  for (const t of site.tags || []) {
    if (t.kind === 'reference' && t.pos) {
      const [x, y] = t.pos, d = 0.35;
      L.polyline([[ll(x - d, y), ll(x + d, y)], [ll(x, y - d), ll(x, y + d)]], { pane: 'plan', color: KIND_COLOR.reference, weight: 1.5, interactive: false })
        .addTo(layers.plan);
    }
  }
  updateLabelClasses();
}

