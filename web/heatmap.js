// The predicted-accuracy heatmap (toggle in the top bar): the server's own prediction, per cell, from
// GET /api/v1/accuracy/grid (docs/api-extensions.md), the same Cramer-Rao bound with racks blocking
// anchors and the link limit whose zone means the zone panel shows, so the map and the panel cannot
// disagree. The page computes no bound of its own: a server without the endpoint gets a plain note.
// Hovering the map with the heatmap on reads the cell's figures out.
// The planner overlay: a site file with proposed anchors (rtls-plan --out) loaded in the legend is sent
// to POST /api/v1/accuracy/grid, which predicts its accuracy the same way; the legend switches the map
// between the current and the proposed heatmap, with the mean CEP95 of both, and draws the proposal's
// new and moved anchors (dashed). Nothing is applied: that is PUT /api/v1/site, an admin's decision.
import { api } from './api.js';
import { cm, esc } from './format.js';
import { ll, layers, map } from './floorplan.js';
import { HEAT_MAX, heatRgb } from './palette.js';
import { anchorChanges, compareGrids, parseSiteText, zoneComparison } from './proposal.js';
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

function heatOf(g) {
  let best = Infinity, worst = 0, none = 0;
  for (const v of g.rmse) { if (v == null) none++; else { best = Math.min(best, v); worst = Math.max(worst, v); } }
  return { grid: g, overlay: buildOverlay(g), best, worst, none };
}

let loading = null;
async function load() {
  if (state.heat) return state.heat;
  if (!loading) {
    loading = api('api/v1/accuracy/grid').then((g) => { state.heat = heatOf(g); return state.heat; })
      .finally(() => { loading = null; });
  }
  return loading;
}

// What the map shows: the current heatmap, or the proposal's (state.proposal) with its anchors.
const heatView = () => (state.proposal && document.querySelector('input[name="heat-view"]:checked')?.value === 'proposal' ? 'proposal' : 'current');
let proposalLayer = null;
function show(h) {
  if (layers.heat) layers.heat.remove();
  layers.heat = h.overlay; h.overlay.addTo(map);
  if (proposalLayer) { proposalLayer.remove(); proposalLayer = null; }
  if (h === state.proposal) {
    proposalLayer = L.layerGroup();
    for (const a of [...h.changes.added, ...h.changes.moved]) {
      L.circleMarker(ll(a.pos[0], a.pos[1]), { radius: 6, color: '#ffffff', weight: 2, fillOpacity: 0, className: 'proposed-anchor' })
        .bindTooltip(`${a.id}${a.from ? ` (moved ${a.by.toFixed(2)} m)` : ' (new)'}`).addTo(proposalLayer);
    }
    proposalLayer.addTo(map);
  }
  const g = h.grid;
  $('heat-note').textContent = `${h === state.proposal ? 'Proposal: ' : ''}${g.model.toUpperCase()}, ${g.step} m cells; anchors in line of sight within ${g.max_range} m` +
    `${g.max_links ? `, at most ${g.max_links} a fix` : ''}; best ${cm(h.best)} cm, worst ${cm(h.worst)} cm`;
}

// The proposal's zones, each with its predicted CEP95 before → after (the POST grid's `zones`), under the
// note; a table of its own, made here (rows carry data-zone, data-before, data-after).
function showZones(rows) {
  let t = $('proposal-zones');
  if (!t) {
    t = document.createElement('table');
    t.id = 'proposal-zones';
    t.className = 'small proposal-zones';
    $('proposal-note').after(t);
  }
  const v = (x) => (x == null ? '–' : cm(x));
  t.innerHTML = rows.length ? '<tr><th>zone</th><th>CEP95 cm</th><th></th></tr>' + rows.map((r) =>
    `<tr data-zone="${esc(r.id)}" data-before="${r.before ?? ''}" data-after="${r.after ?? ''}"><td>${esc(r.id)}${r.name ? ` ${esc(r.name)}` : ''}</td>` +
    `<td class="mono">${v(r.before)} → ${v(r.after)}</td><td class="mono">${r.change == null ? '' : `${r.change <= 0 ? '' : '+'}${(r.change * 100).toFixed(0)} %`}</td></tr>`).join('') : '';
}

async function loadProposal(file) {
  const note = $('proposal-note');
  const text = await file.text();
  const parsed = parseSiteText(text);
  if (parsed.error) { note.textContent = `${file.name}: ${parsed.error}`; return; }
  note.textContent = `Predicting ${file.name}…`;
  try {
    const [current, g] = await Promise.all([load(), api('api/v1/accuracy/grid', { body: text })]);
    const changes = anchorChanges(state.site || {}, parsed.site);
    const c = compareGrids(current.grid, g);
    state.proposal = { ...heatOf(g), site: parsed.site, changes, name: file.name, compare: c };
    $('proposal-view').hidden = false;
    note.dataset.before = String(c.before); note.dataset.after = String(c.after);
    const what = [changes.added.length && `+${changes.added.length} anchors`, changes.moved.length && `${changes.moved.length} moved`,
      changes.removed.length && `${changes.removed.length} removed`].filter(Boolean).join(', ') || 'no anchor changed';
    note.textContent = `${file.name} (${what}): mean CEP95 ${cm(c.before)} → ${cm(c.after)} cm (${c.change <= 0 ? '' : '+'}${(c.change * 100).toFixed(0)} %), covered ${(c.coveredBefore * 100).toFixed(0)} → ${(c.coveredAfter * 100).toFixed(0)} %`;
    showZones(zoneComparison(g.zones));
    document.querySelector('input[name="heat-view"][value="proposal"]').checked = true;
    if ($('heatmap-toggle').checked) show(state.proposal);
  } catch (e) {
    note.textContent = `${file.name}: ${e.message}`;
  }
}
$('proposal-file').addEventListener('change', (ev) => { const f = ev.target.files[0]; if (f) loadProposal(f); });
for (const r of document.querySelectorAll('input[name="heat-view"]')) {
  r.addEventListener('change', async () => { if ($('heatmap-toggle').checked) show(heatView() === 'proposal' ? state.proposal : await load()); });
}

$('heatmap-toggle').addEventListener('change', async (ev) => {
  const on = ev.target.checked;
  $('heat-legend').hidden = !on;
  $('heat-readout').hidden = !on;
  if (!on) {
    if (layers.heat) layers.heat.remove();
    if (proposalLayer) { proposalLayer.remove(); proposalLayer = null; }
    return;
  }
  $('heat-note').textContent = 'Loading the server\'s prediction…';
  try {
    const h = await load();
    if (!$('heatmap-toggle').checked) return;
    show(heatView() === 'proposal' ? state.proposal : h);
  } catch (e) {
    $('heat-note').textContent = e.status === 404
      ? 'This server does not publish its prediction (GET /api/v1/accuracy/grid: 404); no heatmap is drawn.'
      : `Cannot load the prediction: ${e.message}`;
  }
});
$('heat-max').textContent = `≥${(HEAT_MAX * 100).toFixed(0)} cm`;

map.on('mousemove', (ev) => {
  const h = heatView() === 'proposal' ? state.proposal : state.heat;
  if (!h || !$('heatmap-toggle').checked) return;
  const c = cellAt(h.grid, ev.latlng.lng, ev.latlng.lat);
  const out = $('heat-readout');
  if (!c) { out.textContent = 'Point at the map for the predicted accuracy there.'; return; }
  out.dataset.x = String(c.x); out.dataset.y = String(c.y);
  out.textContent = c.rmse == null
    ? `(${c.x.toFixed(1)}, ${c.y.toFixed(1)}) m: no fix predicted (rack, or too few anchors in view)`
    : `(${c.x.toFixed(1)}, ${c.y.toFixed(1)}) m: predicted RMSE ${cm(c.rmse)} cm · CEP95 ${cm(c.cep95)} cm`;
});
