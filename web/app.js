// The live warehouse map: floor plan from GET /api/v1/site, live fixes from /ws/live, zone accuracy from
// GET /api/v1/zones, a tag's details and history from /api/v1/tags/{id}[/track]. Native ES modules, no
// build step; Leaflet comes from web/node_modules (served by rtls-server), so nothing is fetched from a CDN.
//   api.js       REST client (token, errors)           state.js    shared state and settings
//   floorplan.js the map and the site's plan           live.js     live layer and counters
//   feed.js      /ws/live with reconnect               heatmap.js  predicted-accuracy heatmap
//   panels.js    zones, anchors, events, search, selection, history and playback
//   pure, tested under node (tests/web/*_test.mjs): format.js, geometry.js, liveness.js, search.js,
//   zones.js (ranking), track.js (gaps, time bins), labels.js (declutter), palette.js (colours)
import { api, params } from './api.js';
import { drawSite } from './floorplan.js';
import { connectLive, setFeed } from './feed.js';
import './heatmap.js';
import { ingest, newestT, tick } from './live.js';
import { showLogin } from './login.js';
import { fillSearchList, refreshAnchors, refreshZones, selectTag, setPanel } from './panels.js';
import { state, $, ZONE_REFRESH_MS } from './state.js';

// ---- start ----------------------------------------------------------------------------------------------
async function start() {
  // A small screen starts with the panel folded away, so the map keeps the width (a selection opens it).
  setPanel(window.innerWidth >= 1200);
  try {
    const [config, site] = await Promise.all([api('api/v1/config').catch(() => ({})), api('api/v1/site')]);
    state.config = config; state.site = site;
    for (const t of site.tags || []) state.kinds.set(t.id, t.kind || 'unknown');
    drawSite(site);
  } catch (e) {
    if (e.status === 401) { showLogin(e.message); setFeed('down', 'Sign in'); return; }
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
  setInterval(tick, 1000);
  refreshAnchors();
  setInterval(refreshAnchors, 10000);
  refreshZones();  // the engine may take a while to answer; the map does not wait for it
  setInterval(refreshZones, ZONE_REFRESH_MS);
  if (params.get('tag')) selectTag(params.get('tag'), true);
  document.body.dataset.ready = '1';
}
start();
