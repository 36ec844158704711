// The predicted-accuracy heatmap (toggle in the top bar): the server's own prediction, per cell, from
// GET /api/v1/accuracy/grid (docs/api-extensions.md), the same Cramer-Rao bound with racks blocking
// anchors and the link limit whose zone means the zone panel shows, so the map and the panel cannot
// disagree. The page computes no bound of its own: a server without the endpoint gets a plain note.
// Hovering the map with the heatmap on reads the cell's figures out.
import { api } from './api.js';
import { cm } from './format.js';
import { ll, layers, map } from './floorplan.js';
import { HEAT_MAX, heatRgb } from './palette.js';
import { state, $ } from './state.js';

const L = window.L;

// The grid's cell holding (x, y): cell centres sit at origin + (i, j) * step.
export function cellAt(g, x, y) {
  const i = Math.round((x - g.origin[0]) / g.step), j = Math.round((y - g.origin[1]) / g.step);
  if (i < 0 || j < 0 || i >= g.nx || j >= g.ny) return null;
  const k = j * g.nx + i;
  return { i, j, rmse: g.rmse[k], cep95: g.cep95[k], x: g.origin[0] + i * g.step, y: g.origin[1] + j * g.step };
}

function buildOverlay(g) {
  const c = document.createElement('canvas'); c.width = g.nx; c.height = g.ny;
  const ctx = c.getContext('2d'), img = ctx.createImageData(g.nx, g.ny);
  for (let j = 0; j < g.ny; j++) {
    const row = g.ny - 1 - j;  // image rows go down, y goes up
    for (let i = 0; i < g.nx; i++) {
      const [r, gg, b] = heatRgb(g.rmse[j * g.nx + i]), o = 4 * (row * g.nx + i);
      img.data[o] = r; img.data[o + 1] = gg; img.data[o + 2] = b; img.data[o + 3] = 255;
    }
  }
  ctx.putImageData(img, 0, 0);
  const h = g.step / 2;
  const bounds = L.latLngBounds(ll(g.origin[0] - h, g.origin[1] - h), ll(g.origin[0] + (g.nx - 1) * g.step + h, g.origin[1] + (g.ny - 1) * g.step + h));
  return L.imageOverlay(c.toDataURL(), bounds, { pane: 'heat', opacity: 0.6, interactive: false, className: 'heatmap' });
}

let loading = null;
async function load() {
  if (state.heat) return state.heat;
  if (!loading) {
    loading = api('api/v1/accuracy/grid').then((g) => {
      let best = Infinity, worst = 0, none = 0;
      for (const v of g.rmse) { if (v == null) none++; else { best = Math.min(best, v); worst = Math.max(worst, v); } }
      state.heat = { grid: g, overlay: buildOverlay(g), best, worst, none };
      return state.heat;
    }).finally(() => { loading = null; });
  }
  return loading;
}

$('heatmap-toggle').addEventListener('change', async (ev) => {
  const on = ev.target.checked;
  $('heat-legend').hidden = !on;
  $('heat-readout').hidden = !on;
  if (!on) { if (layers.heat) layers.heat.remove(); return; }
  $('heat-note').textContent = 'Loading the server\'s prediction…';
  try {
    const h = await load();
    if (!$('heatmap-toggle').checked) return;
    layers.heat = h.overlay; h.overlay.addTo(map);
    const g = h.grid;
    $('heat-note').textContent = `${g.model.toUpperCase()}, ${g.step} m cells; anchors in line of sight within ${g.max_range} m` +
      `${g.max_links ? `, at most ${g.max_links} a fix` : ''}; best ${cm(h.best)} cm, worst ${cm(h.worst)} cm`;
  } catch (e) {
    $('heat-note').textContent = e.status === 404
      ? 'This server does not publish its prediction (GET /api/v1/accuracy/grid: 404); no heatmap is drawn.'
      : `Cannot load the prediction: ${e.message}`;
  }
});
$('heat-max').textContent = `≥${(HEAT_MAX * 100).toFixed(0)} cm`;

map.on('mousemove', (ev) => {
  const h = state.heat;
  if (!h || !$('heatmap-toggle').checked) return;
  const c = cellAt(h.grid, ev.latlng.lng, ev.latlng.lat);
  const out = $('heat-readout');
  if (!c) { out.textContent = 'Point at the map for the predicted accuracy there.'; return; }
  out.dataset.x = String(c.x); out.dataset.y = String(c.y);
  out.textContent = c.rmse == null
    ? `(${c.x.toFixed(1)}, ${c.y.toFixed(1)}) m: no fix predicted (rack, or too few anchors in view)`
    : `(${c.x.toFixed(1)}, ${c.y.toFixed(1)}) m: predicted RMSE ${cm(c.rmse)} cm · CEP95 ${cm(c.cep95)} cm`;
});
