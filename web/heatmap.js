// The predicted-accuracy heatmap (toggle in the top bar).
import { cm } from './format.js';
import { HEAT_RANGE, crbRmse, heatColor } from './geometry.js';
import { ll, layers, map } from './floorplan.js';
import { state, $ } from './state.js';

const L = window.L;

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

