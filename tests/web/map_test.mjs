// Browser acceptance test of the live map (web/): headless Chromium driven by playwright-core against a
// running server, either the real rtls-server with its simulator or the contract fixture
// (fixture_server.mjs). It starts the server itself on free ports, parses the printed HTTP port, waits for
// /healthz with a bounded poll, and kills the server at the end.
//
//   node tests/web/map_test.mjs --server build/server/rtls-server --site config/demo-warehouse.json [--out DIR]
//   node tests/web/map_test.mjs --fixture [--out DIR]
//   options: --screenshot FILE (also save the final view there), --docs DIR (the
//   map-*.png screenshots of docs/map.md), --proposal FILE (the planner overlay's site file, e.g. from
//   rtls-plan --out; by default the test writes one), --headed
//   env: RTLS_CHROMIUM (default /usr/bin/chromium)
// Exit codes: 0 all checks passed, 1 a check failed, 77 skipped (no chromium, no node_modules, no server
// binary or site file): ctest's SKIP_RETURN_CODE.
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import url from 'node:url';

const here = path.dirname(url.fileURLToPath(import.meta.url));
const repo = path.resolve(here, '../..');
const argv = process.argv.slice(2);
const opt = (name, def = null) => { const i = argv.indexOf(name); return i >= 0 ? argv[i + 1] : def; };
const flag = (name) => argv.includes(name);
const SKIP = 77;
const skip = (why) => { console.log(`skipped: ${why}`); process.exit(SKIP); };

const fixture = flag('--fixture');
const serverBin = opt('--server');
const siteFile = opt('--site', path.join(repo, 'config/demo-warehouse.json'));
const outDir = path.resolve(opt('--out', path.join(os.tmpdir(), `rtls-web-test-${process.pid}`)));
const screenshotFile = opt('--screenshot');
const proposalFile = opt('--proposal') ? path.resolve(opt('--proposal')) : null;
const docsDir = opt('--docs') ? path.resolve(opt('--docs')) : null;  // README-grade screenshots go there (e.g. docs/)
const chromiumPath = process.env.RTLS_CHROMIUM || '/usr/bin/chromium';
const pwEntry = path.join(repo, 'web/node_modules/playwright-core/index.mjs');

if (!fixture && !serverBin) { console.error('usage: map_test.mjs --fixture | --server BIN [--site FILE]'); process.exit(2); }
if (!fs.existsSync(chromiumPath)) skip(`no Chromium at ${chromiumPath} (apt-get install chromium, or set RTLS_CHROMIUM)`);
if (!fs.existsSync(pwEntry)) skip('web/node_modules is missing (run tools/web-setup.sh or npm ci --prefix web)');
if (!fs.existsSync(path.join(repo, 'web/node_modules/leaflet/dist/leaflet.js'))) skip('leaflet is not installed in web/node_modules');
if (!fixture && !fs.existsSync(serverBin)) skip(`no server binary at ${serverBin}`);
if (!fixture && !fs.existsSync(siteFile)) skip(`no site file at ${siteFile}`);
const { chromium } = await import(url.pathToFileURL(pwEntry).href);
fs.mkdirSync(outDir, { recursive: true });

// ---- bookkeeping --------------------------------------------------------------------------------------
const results = [];
const children = [];
const tmpDirs = [];
let browserCtx = null;
const log = (...a) => console.log(...a);
async function check(name, fn) {
  const t0 = Date.now();
  try {
    const note = await fn();
    results.push({ name, ok: true });
    log(`ok - ${name}${note ? ` (${note})` : ''} [${Date.now() - t0} ms]`);
  } catch (e) {
    results.push({ name, ok: false });
    log(`not ok - ${name}: ${e && e.message ? e.message : e}`);
  }
}
function assert(cond, msg) { if (!cond) throw new Error(msg); }
async function poll(what, fn, timeoutMs = 15000, everyMs = 100) {
  const end = Date.now() + timeoutMs;
  let last;
  for (;;) {
    try { last = await fn(); if (last) return last; } catch (e) { last = e; }
    if (Date.now() > end) throw new Error(`timed out after ${timeoutMs} ms waiting for ${what}${last instanceof Error ? `: ${last.message}` : ''}`);
    await new Promise((r) => setTimeout(r, everyMs));
  }
}
async function cleanup() {
  try { if (browserCtx) await browserCtx.close(); } catch { /* already gone */ }
  for (const c of children) {
    if (c.exitCode === null && c.signalCode === null) {
      c.kill('SIGTERM');
      const gone = await Promise.race([new Promise((r) => c.once('exit', () => r(true))), new Promise((r) => setTimeout(() => r(false), 10000))]);
      if (!gone) c.kill('SIGKILL');
    }
  }
  for (const d of tmpDirs) fs.rmSync(d, { recursive: true, force: true });
}
const hardStop = setTimeout(async () => { log('not ok - the whole test took over 420 s'); await cleanup(); process.exit(1); }, 420000);
process.on('SIGTERM', async () => { await cleanup(); process.exit(1); });

// Starts a server and returns its base URL once /healthz answers. The HTTP port is parsed from the
// first printed line that names one ("http port 8080", "HTTP listening on 127.0.0.1:8080", "http=8080").
async function startServer(cmd, args, label) {
  const child = spawn(cmd, args, { cwd: repo, stdio: ['ignore', 'pipe', 'pipe'] });
  children.push(child);
  let out = '';
  const logFile = fs.createWriteStream(path.join(outDir, `${label}.log`));
  const onData = (d) => { out += d.toString(); logFile.write(d); };
  child.stdout.on('data', onData);
  child.stderr.on('data', onData);
  const port = await poll(`${label} to print its HTTP port`, () => {
    if (child.exitCode !== null) throw new Error(`${label} exited with ${child.exitCode}: ${out.slice(-800)}`);
    for (const line of out.split('\n')) {
      if (!/http/i.test(line)) continue;
      const m = line.replace(/\bws[-_ ]?port\D*\d+/ig, '').match(/(?:port\D{0,3}|:|=)(\d{2,5})\b/i);
      if (m && Number(m[1]) > 0) return Number(m[1]);
    }
    return null;
  }, 30000, 50);
  const base = `http://127.0.0.1:${port}`;
  await poll(`${label} /healthz`, async () => (await fetch(`${base}/healthz`)).ok, 30000, 100);
  return { child, base, output: () => out };
}

// A 503 ("the engine is busy, retry") is retried for up to 30 s; any other failure throws.
async function getJson(base, p, token) {
  const end = Date.now() + 30000;
  for (;;) {
    const r = await fetch(base + p, { headers: token ? { Authorization: `Bearer ${token}` } : {} });
    if (r.ok) return r.json();
    const body = await r.text();
    if (r.status !== 503 || Date.now() > end) throw new Error(`GET ${p}: ${r.status} ${body}`);
    await new Promise((res) => setTimeout(res, 250));
  }
}
async function fetchTrack(base, id, from, to) {
  const pts = [];
  let cursor = from, lastT = -Infinity;
  for (let page = 0; page < 200; page++) {
    const r = await getJson(base, `/api/v1/tags/${encodeURIComponent(id)}/track?from=${cursor}&to=${to}&limit=1000`);
    for (const p of r.points) if (p.t > lastT) { pts.push(p); lastT = p.t; }
    if (r.next == null || !r.points.length || r.next <= cursor) break;
    cursor = r.next;
  }
  return pts;
}


// CPU ticks (USER_HZ) of every Chromium process below this one, by pid, with its --type (browser, renderer,
// gpu-process, utility...): /proc/<pid>/stat fields 14 and 15 are utime and stime.
function chromiumCpu() {
  const procs = new Map();
  for (const d of fs.readdirSync('/proc')) {
    if (!/^\d+$/.test(d)) continue;
    try {
      const stat = fs.readFileSync(`/proc/${d}/stat`, 'utf8');
      const rest = stat.slice(stat.lastIndexOf(')') + 2).split(' ');
      procs.set(Number(d), { ppid: Number(rest[1]), ticks: Number(rest[11]) + Number(rest[12]), cmd: fs.readFileSync(`/proc/${d}/cmdline`, 'utf8') });
    } catch { /* gone */ }
  }
  const out = new Map();
  for (const [pid, p] of procs) {
    let q = p.ppid, mine = false;
    for (let i = 0; i < 20 && q > 1; i++) { if (q === process.pid) { mine = true; break; } q = procs.get(q)?.ppid ?? 0; }
    if (!mine || !/chrom/i.test(p.cmd)) continue;
    const type = (p.cmd.match(/--type=([\w-]+)/) || [null, 'browser'])[1];
    out.set(pid, { ticks: p.ticks, type });
  }
  return out;
}

// ---- run ------------------------------------------------------------------------------------------------
let exitCode = 1;
try {
  const srv = fixture
    ? await startServer(process.execPath, [path.join(here, 'fixture_server.mjs'), '--port', '0', '--ws-port', '0'], 'fixture')
    : await (async () => {
      const dbDir = fs.mkdtempSync(path.join(os.tmpdir(), 'rtls-web-db-'));
      tmpDirs.push(dbDir);
      // A calibration history point every 2 s of the reference tags' time (60 s by default), so that the
      // anchor panel's history chart has points within the test.
      const config = path.join(dbDir, 'server.json');
      fs.writeFileSync(config, JSON.stringify({ calibration: { history_interval_s: 2 } }));
      return startServer(serverBin, ['--site', siteFile, '--db', path.join(dbDir, 'test.db'), '--config', config, '--port', '0', '--ws-port', '0', '--simulate'], 'rtls-server');
    })();
  const base = srv.base;
  log(`# server at ${base} (${fixture ? 'fixture' : serverBin}); artifacts in ${outDir}`);
  const site = await getJson(base, '/api/v1/site');
  const config = await getJson(base, '/api/v1/config');
  log(`# site ${site.name}: ${site.shelves.length} shelves, ${site.zones.length} zones, ${site.anchors.length} anchors, ${site.tags.length} tags; ws_port ${config.ws_port}`);

  const userDir = fs.mkdtempSync(path.join(os.tmpdir(), 'rtls-web-chromium-'));
  tmpDirs.push(userDir);
  browserCtx = await chromium.launchPersistentContext(userDir, {
    executablePath: chromiumPath, headless: !flag('--headed'), acceptDownloads: true, viewport: { width: 1600, height: 900 },
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync'],
  });
  const page = browserCtx.pages()[0] || await browserCtx.newPage();
  const pageErrors = [], foreign = [];
  page.on('pageerror', (e) => pageErrors.push(e.message));
  page.on('console', (m) => { if (m.type() === 'error') pageErrors.push(`console: ${m.text()}`); });
  page.on('request', (r) => { const u = new URL(r.url()); if (!['127.0.0.1', 'localhost'].includes(u.hostname) && !/^(data|blob):/.test(r.url())) foreign.push(r.url()); });

  await check('page loads from the server at / with the site drawn', async () => {
    await page.goto(base + '/', { waitUntil: 'load', timeout: 20000 });
    await page.waitForSelector('body[data-ready="1"]', { timeout: 20000 });
    const name = await page.textContent('#site-name');
    assert(name === site.name, `site name shows "${name}", expected "${site.name}"`);
  });

  await check('map shows every shelf of the site as an SVG path with its id', async () => {
    const ids = await page.$$eval('path.shelf[data-shelf-id]', (els) => els.map((e) => e.getAttribute('data-shelf-id')));
    const want = site.shelves.map((s) => s.id).sort();
    assert(ids.length === want.length, `${ids.length} shelf paths, site has ${want.length}`);
    assert(JSON.stringify(ids.sort()) === JSON.stringify(want), 'shelf ids differ from the site');
    const zones = await page.$$eval('path.zone[data-zone-id]', (els) => els.length);
    assert(zones === site.zones.length, `${zones} zone paths, site has ${site.zones.length}`);
    const anchors = await page.$$eval('[data-anchor-id]', (els) => els.length);
    assert(anchors === site.anchors.length, `${anchors} anchor markers, site has ${site.anchors.length}`);
    return `${ids.length} shelves, ${zones} zones, ${anchors} anchors`;
  });

  await check('a scale bar in metres is shown', async () => {
    const t = await page.textContent('.leaflet-control-scale-line');
    assert(/^\d+(\.\d+)? (m|km)$/.test(t.trim()), `scale bar reads "${t}"`);
    return t.trim();
  });

  await check('live feed connects', async () => {
    await page.waitForSelector('#conn.conn-live', { timeout: 20000 });
    assert(await page.isHidden('#feed-banner'), 'the feed-down banner is shown while live');
  });

  const agvIds = site.tags.filter((t) => t.kind === 'agv').map((t) => t.id);
  await check('AGV markers move between two screenshots', async () => {
    assert(agvIds.length > 0, 'the site lists no AGV');
    // Markers are drawn on one canvas: where the page drew each AGV (container pixels) is in window.rtls.
    await poll('AGV markers on the map', () => page.evaluate(() => [...window.rtls.tags.values()].some((e) => e.kind === 'agv' && e.px && e.marker._map)), 20000);
    const where = () => page.evaluate(() => {
      const out = {};
      for (const e of window.rtls.tags.values()) if (e.kind === 'agv' && e.px && e.marker._map) out[e.id] = [e.px.x, e.px.y];
      const s = document.querySelector('path.shelf')?.getBoundingClientRect();
      return { agv: out, shelf: s ? [s.x, s.y] : null };
    });
    const a = await where();
    await page.screenshot({ path: path.join(outDir, 'move-1.png') });
    let moved = [];
    const b = await poll('an AGV marker to move by more than 3 px', async () => {
      const w = await where();
      moved = Object.keys(a.agv).filter((id) => w.agv[id] && Math.hypot(w.agv[id][0] - a.agv[id][0], w.agv[id][1] - a.agv[id][1]) > 3);
      return moved.length ? w : null;
    }, 20000, 250);
    await page.screenshot({ path: path.join(outDir, 'move-2.png') });
    assert(a.shelf && b.shelf && Math.hypot(a.shelf[0] - b.shelf[0], a.shelf[1] - b.shelf[1]) < 0.5, 'the map itself moved');
    return `${moved.length}/${Object.keys(a.agv).length} AGVs moved`;
  });

  await check('every tag the API has a position for is on the map', async () => {
    const positions = await getJson(base, '/api/v1/positions');
    const want = positions.map((f) => f.tag);
    const missing = await poll('the page to hold every positioned tag', async () => {
      const have = new Set(await page.evaluate(() => [...window.rtls.tags.values()].filter((e) => e.fix && e.marker._map).map((e) => e.id)));
      const miss = want.filter((id) => !have.has(id));
      return miss.length === 0 ? [] : null;
    }, 15000, 250).catch(async (e) => {
      const have = new Set(await page.evaluate(() => [...window.rtls.tags.keys()]));
      throw new Error(`${e.message}; missing ${want.filter((id) => !have.has(id)).slice(0, 10).join(', ')}`);
    });
    const kinds = await page.evaluate(() => { const k = {}; for (const e of window.rtls.tags.values()) k[e.kind] = (k[e.kind] || 0) + 1; return k; });
    return `${want.length} positioned tags, ${missing.length} missing; by kind ${JSON.stringify(kinds)}`;
  });

  await check('zone panel lists every zone with predicted and measured accuracy and a CDF plot', async () => {
    const zones = await getJson(base, '/api/v1/zones');
    await poll('zone cards', () => page.$$eval('.zone-card', (els, n) => els.length === n, zones.length), 30000, 250);
    const cards = await page.$$eval('.zone-card', (els) => els.map((e) => ({ id: e.dataset.zoneId, text: e.textContent, canvas: !!e.querySelector('img.cdf[src^="data:image/png"]') })));
    for (const z of zones) {
      const c = cards.find((x) => x.id === z.id);
      assert(c, `no card for zone ${z.id}`);
      assert(c.canvas, `no CDF plot for zone ${z.id}`);
      const pr = z.stats?.predicted?.rmse;
      if (Number.isFinite(pr)) assert(c.text.includes((pr * 100).toFixed(1)), `zone ${z.id}: predicted RMSE ${(pr * 100).toFixed(1)} cm not shown`);
    }
    return `${cards.length} zones`;
  });

  await check('predicted-accuracy heatmap toggles on and off', async () => {
    await page.check('#heatmap-toggle');
    await page.waitForSelector('img.heatmap', { timeout: 10000 });
    assert(await page.isVisible('#heat-legend'), 'no heatmap legend');
    const note = await page.textContent('#heat-note');
    await page.uncheck('#heatmap-toggle');
    await poll('the heatmap to go', async () => (await page.$$('img.heatmap')).length === 0, 5000);
    return note;
  });

  const agv = agvIds[0];
  await check(`searching and selecting ${agv} shows its details`, async () => {
    await page.fill('#search', agv);
    await page.press('#search', 'Enter');
    await page.waitForSelector('#selection:not([hidden])', { timeout: 5000 });
    assert((await page.textContent('#sel-id')) === agv, 'selection shows another id');
    const api = await getJson(base, `/api/v1/tags/${agv}`);
    assert(api.last, `the API has no last fix for ${agv}`);
    await poll('details with position, zone and anchors', async () => {
      const t = await page.textContent('#sel-details');
      return ['Last fix', 'Position', 'Zone', 'Anchors used', 'Rejected'].every((k) => t.includes(k));
    }, 10000);
    const pos = await page.textContent('#sel-details [data-field="Position"]');
    const [x, y] = pos.split(',').map(parseFloat);
    const fresh = await getJson(base, `/api/v1/tags/${agv}`);
    assert(Math.hypot(x - fresh.last.x, y - fresh.last.y) < 5, `page shows ${x}, ${y}; the API ${fresh.last.x}, ${fresh.last.y}`);
    assert((await page.textContent('#sel-kind')).toLowerCase() === 'agv', 'kind badge is not agv');
    return pos.trim();
  });

  await check('history of the selected tag loads and playback moves the slider', async () => {
    await poll('a loaded history', async () => {
      const s = await page.textContent('#hist-status');
      if (/^\d+ fixes/.test(s)) return true;
      if (/^No fixes|^Failed/.test(s)) { await page.click('[data-range="300"]'); }
      return false;
    }, 20000, 500);
    const status = await page.textContent('#hist-status');
    await page.selectOption('#play-speed', '2');
    const v0 = Number(await page.inputValue('#play-slider'));
    await page.click('#play');
    const v1 = await poll('the slider to move', async () => { const v = Number(await page.inputValue('#play-slider')); return v > v0 ? v : null; }, 5000, 50);
    const label = await page.textContent('#play-time');
    assert(/fix \d+\/\d+/.test(label), `playback label reads "${label}"`);
    return `${status.trim()}; slider ${v0} -> ${v1}`;
  });

  // Export: the CSV, NDJSON and GeoJSON the page links to hold exactly the fixes of the track API.
  let exportRange = null;
  const download = async (format) => {
    const href = await page.getAttribute(`#export-${format}`, 'href');
    assert(href, `no href on the ${format} export link`);
    const q = new URL(href, base).searchParams;
    assert(q.get('tags') === agv && q.get('format') === format, `export link is ${href}`);
    const from = Number(q.get('from')), to = Number(q.get('to'));
    // Both reads must see the same fixes: wait until the server has fixed the tag past the range's end
    // (a loaded pipeline runs behind the clock) and the stored count for the range holds for 1 s.
    await poll(`${agv} to have a fix later than the range's end`, async () => {
      const t = await getJson(base, `/api/v1/tags/${agv}`);
      return t.last && t.last.t > to + 1;
    }, 60000, 250);
    let count = -1, since = 0;
    await poll('the stored fixes of the range to settle', async () => {
      const n = (await fetchTrack(base, agv, from, to)).length;
      if (n !== count) { count = n; since = Date.now(); return false; }
      return Date.now() - since >= 1000;
    }, 60000, 250);
    const [dl] = await Promise.all([page.waitForEvent('download', { timeout: 15000 }), page.click(`#export-${format}`)]);
    const file = path.join(outDir, `export.${format}`);
    await dl.saveAs(file);
    exportRange = { from, to };
    return { text: fs.readFileSync(file, 'utf8'), from, to };
  };
  const sameFixes = (rows, track, what) => {
    assert(rows.length > 0, `${what}: no rows`);
    assert(rows.length === track.length, `${what}: ${rows.length} rows, track API has ${track.length}`);
    for (let i = 0; i < rows.length; i++) {
      const r = rows[i], p = track[i];
      assert(r.tag === p.tag, `${what} row ${i}: tag ${r.tag} vs ${p.tag}`);
      assert(Math.abs(r.t - p.t) < 1e-3, `${what} row ${i}: t ${r.t} vs ${p.t}`);
      assert(Math.abs(r.x - p.x) < 1e-3 && Math.abs(r.y - p.y) < 1e-3, `${what} row ${i}: (${r.x}, ${r.y}) vs (${p.x}, ${p.y})`);
    }
  };

  await check('CSV export downloads a file whose rows match the track API', async () => {
    const { text, from, to } = await download('csv');
    const lines = text.split(/\r?\n/).filter((l) => l.length);
    assert(lines[0] === 'tag,t,x,y,z,cov_xx,cov_xy,cov_yy,zone,anchors,residual,source,filtered', `CSV header is "${lines[0]}"`);
    const head = lines[0].split(',');
    const rows = lines.slice(1).map((l) => { const c = l.split(','); const o = {}; head.forEach((h, i) => { o[h] = c[i]; }); return { ...o, t: Number(o.t), x: Number(o.x), y: Number(o.y) }; });
    const track = await fetchTrack(base, agv, from, to);
    sameFixes(rows, track, 'CSV');
    return `${rows.length} rows in [${from}, ${to}]`;
  });

  await check('NDJSON export matches the track API', async () => {
    const { text } = await download('ndjson');
    const rows = text.split('\n').filter((l) => l.trim()).map((l) => JSON.parse(l));
    const track = await fetchTrack(base, agv, exportRange.from, exportRange.to);
    sameFixes(rows, track, 'NDJSON');
    return `${rows.length} lines`;
  });

  await check('GeoJSON export matches the track API', async () => {
    const { text } = await download('geojson');
    const fc = JSON.parse(text);
    assert(fc.type === 'FeatureCollection', `type ${fc.type}`);
    const rows = fc.features.map((f) => ({ tag: f.properties.tag, t: f.properties.t, x: f.geometry.coordinates[0], y: f.geometry.coordinates[1] }));
    const track = await fetchTrack(base, agv, exportRange.from, exportRange.to);
    sameFixes(rows, track, 'GeoJSON');
    return `${rows.length} features`;
  });

  // Any item at rest: the simulator carries some items from shelf to shelf, so a given one may be
  // on the move (no resting estimate) for longer than the wait.
  const itemTags = site.tags.filter((t) => t.kind === 'item').slice(0, 40);
  if (itemTags.length > 0) {
    await check('selecting an item at rest shows its shelf and zone', async () => {
      const api = await poll('the API to know where an item rests', async () => {
        for (const t of itemTags) {
          const r = await fetch(`${base}/api/v1/tags/${t.id}`);
          if (!r.ok) continue;
          const j = await r.json();
          if (j.item) return j;
        }
        return null;
      }, 30000, 500);
      const itemTag = { id: api.id };
      await page.fill('#search', itemTag.id);
      await page.press('#search', 'Enter');
      await poll('the item fields', async () => (await page.textContent('#sel-details')).includes('Shelf'), 10000);
      const shelf = (await page.textContent('#sel-details [data-field="Shelf"]')).trim();
      if (api.item.shelf) assert(shelf === api.item.shelf, `page shows shelf "${shelf}", API "${api.item.shelf}"`);
      return `${itemTag.id}: shelf ${shelf}`;
    });
  }


  // ---- issue #20: the map tells the truth at a glance -------------------------------------------------
  // #20.4: no distance for a tag at rest (fix noise is not metres); a moving tag's from the smoothed track.
  const refTag = site.tags.find((t) => t.kind === 'reference');
  if (refTag) {
    await check('a tag at rest gets no distance, a moving AGV its distance from the smoothed track', async () => {
      await page.evaluate((t) => window.rtls.selectTag(t), refTag.id);
      const rs = await poll(`${refTag.id}'s history`, async () => {
        const s = await page.textContent('#hist-status');
        return /^\d+ fixes/.test(s) && !/distance…/.test(s) ? s : null;
      }, 20000, 250);
      assert(/at rest, no distance counted/.test(rs) && !/travelled/.test(rs), `${refTag.id}: "${rs}"`);
      let as = null;
      if (!fixture) {  // the fixture's export has no smoothed track
        await page.evaluate((t) => window.rtls.selectTag(t), agv);
        as = await poll(`${agv}'s distance`, async () => {
          const s = await page.textContent('#hist-status');
          return /m travelled \(smoothed track\)|distance unavailable/.test(s) ? s : null;
        }, 20000, 250);
        assert(/m travelled \(smoothed track\)/.test(as), `${agv}: "${as}"`);
      }
      await page.evaluate(() => window.rtls.selectTag(null));
      return `${refTag.id}: "${rs.replace(/^.*; /, '')}"${as ? `; ${agv}: "${as.replace(/^.*; /, '')}"` : ''}`;
    });
  }

  const agvQuery = (id) => id.toUpperCase().replace(/[-_]+/g, ' ').replace(/\b0+(\d)/g, '$1');  // agv-03 -> "AGV 3"
  const spaced = (id) => id.toLowerCase().replace(/^([a-z]+)0*(\d)/, '$1 $2');                 // R12 -> "r 12"

  await check('search forgives case, spaces and leading zeros: "AGV 3" style finds the AGV, with suggestions', async () => {
    // agv-03 ("AGV 3", the issue's example) where the site has it, else another with a leading zero.
    const id = agvIds.find((x) => /^agv[-_ ]?0*3$/i.test(x)) || agvIds.find((x) => /0\d/.test(x)) || agvIds[0];
    const q = agvQuery(id);
    await page.fill('#search', '');
    await page.type('#search', q);
    await page.waitForSelector('#search-suggest:not([hidden]) li[data-i]', { timeout: 5000 });
    const first = await page.textContent('#search-suggest li[data-i="0"] b');
    assert(first === id, `first suggestion for "${q}" is ${first}, expected ${id}`);
    const n = await page.$$eval('#search-suggest li[data-i]', (els) => els.length);
    await page.press('#search', 'Enter');
    await poll(`${id} selected`, async () => (await page.textContent('#sel-id')) === id, 5000);
    return `"${q}" -> ${id} (${n} suggestions)`;
  });

  await check('search finds a shelf and a zone and shows them on the map', async () => {
    const shelf = site.shelves[Math.min(site.shelves.length - 1, 11)].id, zone = site.zones[Math.min(site.zones.length - 1, 3)].id;
    const out = [];
    for (const [type, id] of [['shelf', shelf], ['zone', zone]]) {
      const q = spaced(id);
      await page.fill('#search', '');
      await page.type('#search', q);
      await page.waitForSelector('#search-suggest li[data-i]', { timeout: 5000 });
      await page.press('#search', 'Enter');
      await page.waitForSelector(`path.search-hit[data-hit="${type}:${id}"]`, { timeout: 5000 });
      const title = await page.textContent('#place-title');
      assert(title.includes(id), `the panel names "${title}" for ${type} ${id}`);
      out.push(`"${q}" -> ${title}`);
    }
    await page.click('#place-close');
    await page.fill('#search', 'no-such-thing-here');
    await page.waitForSelector('#search-suggest li.none', { timeout: 5000 });
    await page.fill('#search', '');
    return out.join('; ');
  });

  await check('a tag the server does not know is asked for once, not every 5 s, and the page says so', async () => {
    let asked = 0;
    const onReq = (r) => { if (r.url().includes('/api/v1/tags/no-such-tag-9')) asked++; };
    page.on('request', onReq);
    await page.evaluate(() => window.rtls.selectTag('no-such-tag-9'));
    await poll('the error row', async () => /No tag/.test(await page.textContent('#sel-details')), 5000);
    await page.waitForTimeout(6500);  // past one refresh period: a retry loop would have asked again
    page.off('request', onReq);
    assert(asked === 1, `asked ${asked} times`);
    await page.evaluate(() => window.rtls.selectTag(null));
    return `asked ${asked} time in 6.5 s`;
  });

  await check('kind filters hide the items and show them again; other kinds stay', async () => {
    const shownItems = () => page.evaluate(() => [...window.rtls.tags.values()].filter((e) => e.kind === 'item' && e.marker._map).length);
    const before = await shownItems();
    assert(before > 0, 'no item on the map to hide');
    await page.uncheck('input[data-kind-filter="item"]');
    await poll('the items to go', async () => (await shownItems()) === 0, 5000);
    const agvs = await page.evaluate(() => [...window.rtls.tags.values()].filter((e) => e.kind === 'agv' && e.marker._map).length);
    assert(agvs > 0, 'the AGVs went with the items');
    await page.check('input[data-kind-filter="item"]');
    await poll('the items to come back', async () => (await shownItems()) === before, 5000);
    return `${before} items hidden and shown, ${agvs} AGVs kept`;
  });

  // 60 s of the simulator's (or the fixture's) own clock: both run in real time, so this check takes a
  // minute; sampled twice a second.
  const FOLLOW_S = 60;
  await check(`follow keeps a moving AGV in view for ${FOLLOW_S} s at close zoom`, async () => {
    // The AGV that moved most over 2 s: a parked one would not test following.
    const p0 = new Map((await getJson(base, '/api/v1/positions')).map((f) => [f.tag, f]));
    await new Promise((r) => setTimeout(r, 2000));
    const p1 = await getJson(base, '/api/v1/positions');
    let id = agvIds[0], best = -1;
    for (const f of p1) { const a = p0.get(f.tag); if (a && agvIds.includes(f.tag)) { const d = Math.hypot(f.x - a.x, f.y - a.y); if (d > best) { best = d; id = f.tag; } } }
    await page.evaluate((t) => window.rtls.selectTag(t, true), id);
    await page.evaluate(() => window.rtls.map.setZoom(6, { animate: false }));  // 64 px/m: a view about 19 x 13 m
    await page.check('#follow');
    const start = await page.evaluate((t) => window.rtls.tags.get(t).fix, id);
    const c0 = await page.evaluate(() => window.rtls.map.getCenter());
    let out = 0, samples = 0, maxOff = 0, travelled = 0, farthest = 0, pans = 0, prev = start, prevC = c0;
    const t0 = Date.now();
    while (Date.now() - t0 < FOLLOW_S * 1000) {
      await page.waitForTimeout(500);
      const r = await page.evaluate((t) => {
        const m = document.querySelector('#map').getBoundingClientRect(), e = window.rtls.tags.get(t);
        if (!e || !e.fix) return null;
        const q = window.rtls.map.latLngToContainerPoint([e.fix.y, e.fix.x]), cx = m.x + q.x, cy = m.y + q.y;
        return { fix: e.fix, c: window.rtls.map.getCenter(), inside: cx >= m.x && cx <= m.x + m.width && cy >= m.y && cy <= m.y + m.height,
          off: Math.max(Math.abs(cx - (m.x + m.width / 2)) / m.width, Math.abs(cy - (m.y + m.height / 2)) / m.height) };
      }, id);
      samples++;
      if (!r || !r.inside) { out++; continue; }
      maxOff = Math.max(maxOff, r.off);
      travelled += Math.hypot(r.fix.x - prev.x, r.fix.y - prev.y); prev = r.fix;
      farthest = Math.max(farthest, Math.hypot(r.fix.x - start.x, r.fix.y - start.y));
      if (Math.hypot(r.c.lng - prevC.lng, r.c.lat - prevC.lat) > 0.01) pans++;
      prevC = r.c;
    }
    const followed = (Date.now() - t0) / 1000;
    const end = await page.evaluate((t) => window.rtls.tags.get(t).fix, id);
    const c1 = await page.evaluate(() => window.rtls.map.getCenter());
    const panned = Math.hypot(c1.lng - c0.lng, c1.lat - c0.lat);
    const [viewW, viewH] = await page.evaluate(() => { const b = window.rtls.map.getBounds(); return [b.getEast() - b.getWest(), b.getNorth() - b.getSouth()]; });
    await page.uncheck('#follow');
    await page.evaluate(() => window.rtls.selectTag(null));
    await page.click('#fit-site');
    assert(out === 0, `${id} was out of view in ${out} of ${samples} samples`);
    assert(end.t - start.t >= FOLLOW_S - 2, `the tag's fixes span ${(end.t - start.t).toFixed(1)} s of the ${FOLLOW_S} s followed`);
    assert(travelled >= 3, `${id} travelled only ${travelled.toFixed(1)} m in ${FOLLOW_S} s: following was not tested`);
    // Follow pans once the tag leaves the middle 60 % of the view: a tag that got farther than that from
    // where it started must have been followed (a map that did not move: following did nothing).
    if (farthest > 0.3 * Math.max(viewW, viewH)) assert(pans > 0, `the map never panned while ${id} got ${farthest.toFixed(1)} m from its start`);
    return `${id} followed ${followed.toFixed(0)} s (its fixes over ${(end.t - start.t).toFixed(0)} s): ${travelled.toFixed(0)} m travelled, at most ${farthest.toFixed(1)} m from its start; ` +
      `the map panned ${pans} times (${panned.toFixed(1)} m net; view ${viewW.toFixed(0)} x ${viewH.toFixed(0)} m); in view in ${samples}/${samples} samples, at most ${(maxOff * 100).toFixed(0)} % off centre`;
  });

  await check('the heatmap draws the server\'s prediction: the value read at a point is the server\'s for that cell', async () => {
    const g = await getJson(base, '/api/v1/accuracy/grid');
    await page.check('#heatmap-toggle');
    await page.waitForSelector('img.heatmap', { timeout: 30000 });
    // Three cells: the best, the worst, and one in the middle of the covered range.
    const cov = [];
    g.rmse.forEach((v, k) => { if (v != null) cov.push([v, k]); });
    cov.sort((a, b) => a[0] - b[0]);
    // Only cells drawn in the middle of the map, clear of its controls, the legend and the readout.
    const inner = await page.evaluate((cells) => {
      const s = window.rtls.map.getSize();
      return cells.filter(([, x, y]) => { const q = window.rtls.map.latLngToContainerPoint([y, x]); return q.x > 0.3 * s.x && q.x < 0.9 * s.x && q.y > 0.15 * s.y && q.y < 0.85 * s.y; });
    }, cov.map(([v, k]) => [v, g.origin[0] + (k % g.nx) * g.step, g.origin[1] + Math.floor(k / g.nx) * g.step]));
    assert(inner.length > 10, 'no heatmap cell in the middle of the map');
    const picks = [inner[0], inner[Math.floor(inner.length / 2)], inner[inner.length - 1]];
    const rect = await page.evaluate(() => { const r = document.querySelector('#map').getBoundingClientRect(); return { x: r.x, y: r.y }; });
    const read = [];
    for (const [v, x, y] of picks) {
      const p = await page.evaluate(([xx, yy]) => { const q = window.rtls.map.latLngToContainerPoint([yy, xx]); return { x: q.x, y: q.y }; }, [x, y]);
      await page.evaluate(() => { document.querySelector('#heat-readout').textContent = ''; });
      // Hover the cell's centre (from a pixel beside it, so that the browser sees a move every time).
      const text = await poll('the readout', async () => {
        await page.mouse.move(rect.x + p.x + 2, rect.y + p.y + 2);
        await page.mouse.move(rect.x + p.x, rect.y + p.y);
        const t = await page.textContent('#heat-readout');
        return /RMSE/.test(t) ? t : null;
      }, 5000, 100);
      const shown = Number(text.match(/RMSE ([\d.]+) cm/)[1]);
      assert(Math.abs(shown - v * 100) <= 0.051, `at (${x}, ${y}) the page reads ${shown} cm, the server ${(v * 100).toFixed(2)} cm`);
      read.push(`(${x}, ${y}): ${shown} cm`);
    }
    if (!fixture) {
      // One source of truth: every zone's predicted RMSE is the mean of the same prediction over the zone.
      const zones = await getJson(base, '/api/v1/zones');
      for (const z of zones) {
        const zg = await getJson(base, `/api/v1/accuracy/grid?zone=${encodeURIComponent(z.id)}`);
        assert(Math.abs(zg.mean_rmse - z.stats.predicted.rmse) < 1e-4, `zone ${z.id}: grid mean ${zg.mean_rmse}, zone panel ${z.stats.predicted.rmse}`);
      }
      assert(cov[cov.length - 1][0] > 2 * cov[0][0], 'the prediction is flat over the site');
      // Bad input is named, never a crash: a bad step, an unknown zone, a parameter it does not take.
      for (const [q, status, field] of [['step=abc', 400, 'step'], ['step=0.01', 400, 'step'], ['zone=NOPE', 404, 'zone'], ['bogus=1', 400, 'bogus']]) {
        const r = await fetch(`${base}/api/v1/accuracy/grid?${q}`);
        const j = await r.json();
        assert(r.status === status && j.error.includes(field) && j.code, `?${q}: ${r.status} ${JSON.stringify(j)}`);
      }
    }
    return `${read.join('; ')}; ${cov.length} covered cells, ${(cov[0][0] * 100).toFixed(1)}-${(cov[cov.length - 1][0] * 100).toFixed(1)} cm`;
  });
  if (docsDir) await page.screenshot({ path: path.join(docsDir, 'map-heatmap.png') });

  await check('planner overlay: a proposal file turns the heatmap into the server\'s prediction for it, with its anchors and both means', async () => {
    const site = await getJson(base, '/api/v1/site');
    const before = await getJson(base, '/api/v1/accuracy/grid');
    // The proposal: --proposal's file, else the site with four anchors more at the worst covered cells
    // at least 12 m apart (not a good plan: with 6 links a fix a new anchor can displace a better one;
    // what is checked is that the page shows the server's prediction for it, whatever it is).
    let proposal, file = proposalFile;
    if (file) {
      proposal = JSON.parse(fs.readFileSync(file, 'utf8'));
    } else {
      const picked = [];
      before.rmse.map((v, k) => [v, k]).filter(([v]) => v != null).sort((p, q) => q[0] - p[0]).forEach(([, k]) => {
        const x = before.origin[0] + (k % before.nx) * before.step, y = before.origin[1] + Math.floor(k / before.nx) * before.step;
        if (picked.length < 4 && picked.every((w) => Math.hypot(w[0] - x, w[1] - y) >= 12)) picked.push([x, y]);
      });
      const z = site.anchors.map((a) => a.pos[2]).sort((p, q) => p - q)[Math.floor(site.anchors.length / 2)];
      proposal = { ...site, anchors: [...site.anchors, ...picked.map(([x, y], k) => ({ id: `P0${k + 1}`, pos: [x, y, z] }))] };
      file = path.join(outDir, 'proposal.json');
      fs.writeFileSync(file, JSON.stringify(proposal, null, 1));
    }
    const known = new Set(site.anchors.map((a) => a.id));
    const worst = proposal.anchors.filter((a) => !known.has(a.id)).map((a) => [a.pos[0], a.pos[1]]);
    assert(worst.length > 0, 'the proposal adds no anchor');
    const r = await fetch(`${base}/api/v1/accuracy/grid`, { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(proposal) });
    if (!r.ok) throw new Error(`POST /api/v1/accuracy/grid: ${r.status} ${await r.text()}`);
    const after = await r.json();
    assert(after.mean_cep95 !== before.mean_cep95, `the proposal's grid is the site's (${after.mean_cep95}): nothing to tell apart`);
    const srcBefore = await page.getAttribute('img.heatmap', 'src');
    await page.setInputFiles('#proposal-file', file);
    await poll('the proposal\'s figures', async () => /→/.test(await page.textContent('#proposal-note')), 30000);
    const shown = await page.evaluate(() => ({ ...document.querySelector('#proposal-note').dataset }));
    assert(Math.abs(Number(shown.before) - before.mean_cep95) < 1e-9 && Math.abs(Number(shown.after) - after.mean_cep95) < 1e-9,
      `the note says ${shown.before} -> ${shown.after}, the server ${before.mean_cep95} -> ${after.mean_cep95}`);
    assert(await page.getAttribute('img.heatmap', 'src') !== srcBefore, 'the heatmap did not change to the proposal');
    // Per zone: the server's predicted CEP95 before and after, every zone listed with the answer's figures.
    assert(Array.isArray(after.zones) && after.zones.length === proposal.zones.length, `the POST grid answers ${after.zones?.length} zones for ${proposal.zones.length}`);
    const zoneRows = await page.$$eval('#proposal-zones tr[data-zone]', (els) => els.map((e) => ({ id: e.dataset.zone, before: e.dataset.before, after: e.dataset.after, text: e.textContent })));
    assert(zoneRows.length === after.zones.length, `${zoneRows.length} zones listed, ${after.zones.length} answered`);
    for (const z of after.zones) {
      const row = zoneRows.find((x) => x.id === z.id);
      assert(row, `zone ${z.id} not listed`);
      const want = (f) => (f && f.covered > 0 ? String(f.cep95) : '');
      assert(row.before === want(z.before) && row.after === want(z.after), `zone ${z.id}: listed ${row.before} -> ${row.after}, answered ${want(z.before)} -> ${want(z.after)}`);
    }
    const better = after.zones.filter((z) => z.before && z.after.cep95 < z.before.cep95 - 1e-6).length;
    const markers = await page.$$('path.proposed-anchor');
    assert(markers.length === worst.length, `${markers.length} proposed anchors drawn, ${worst.length} added`);
    // The readout at a new anchor where the two predictions differ is the proposal's, not the current one.
    const cellAt = (g, x, y) => { const i = Math.round((x - g.origin[0]) / g.step), j = Math.round((y - g.origin[1]) / g.step); return g.rmse[j * g.nx + i]; };
    const spot = worst.find(([x, y]) => cellAt(after, x, y) != null && cellAt(before, x, y) != null && Math.abs(cellAt(after, x, y) - cellAt(before, x, y)) > 0.002);
    assert(spot, 'the prediction is the same at every new anchor');
    const [ax, ay] = spot;
    const cellOf = (g) => cellAt(g, ax, ay);
    await page.evaluate(([x, y]) => window.rtls.map.panTo([y, x], { animate: false }), [ax, ay]);
    const rect = await page.evaluate(() => { const b = document.querySelector('#map').getBoundingClientRect(); return { x: b.x, y: b.y }; });
    const q = await page.evaluate(([x, y]) => { const p = window.rtls.map.latLngToContainerPoint([y, x]); return { x: p.x, y: p.y }; }, [ax, ay]);
    const text = await poll('the readout', async () => {
      await page.mouse.move(rect.x + q.x + 2, rect.y + q.y + 2);
      await page.mouse.move(rect.x + q.x, rect.y + q.y);
      const t = await page.textContent('#heat-readout');
      return /RMSE/.test(t) ? t : null;
    }, 5000, 100);
    const read = Number(text.match(/RMSE ([\d.]+) cm/)[1]);
    assert(Math.abs(read - cellOf(after) * 100) <= 0.051, `at the new anchor the page reads ${read} cm, the proposal ${(cellOf(after) * 100).toFixed(2)} cm (current ${(cellOf(before) * 100).toFixed(2)} cm)`);
    if (docsDir) {
      await page.evaluate(() => { const b = window.rtls.site.bounds; window.rtls.map.fitBounds([[b.min[1], b.min[0]], [b.max[1], b.max[0]]], { animate: false }); });
      await page.screenshot({ path: path.join(docsDir, 'map-planner.png') });
    }
    await page.check('input[name="heat-view"][value="current"]');
    await poll('the current heatmap back', async () => (await page.getAttribute('img.heatmap', 'src')) === srcBefore, 5000);
    assert((await page.$$('path.proposed-anchor')).length === 0, 'the proposed anchors stay drawn on the current heatmap');
    return `${proposalFile ? path.basename(proposalFile) : 'the test\'s proposal'}: mean CEP95 ${(before.mean_cep95 * 100).toFixed(1)} -> ${(after.mean_cep95 * 100).toFixed(1)} cm with ${worst.length} anchors more; at (${ax}, ${ay}) ${(cellOf(before) * 100).toFixed(1)} -> ${read} cm; ${zoneRows.length} zones listed, ${better} better`;
  });
  await page.uncheck('#heatmap-toggle');

  await check('zones are ranked worst first against their requirement, with a reason for every bad zone', async () => {
    await poll('ranked zone cards', () => page.$$eval('.zone-card[data-rank]', (els, n) => els.length === n, site.zones.length), 30000, 250);
    await page.waitForTimeout(5500);  // one more refresh, with this page's own minute of fixes behind it
    const cards = await page.$$eval('.zone-card', (els) => els.map((e) => ({
      id: e.dataset.zoneId, status: e.dataset.status, fig: e.querySelector('.zfig')?.textContent || '',
      reasons: [...e.querySelectorAll('li[data-reason]')].map((li) => li.textContent), note: e.querySelector('.znote')?.textContent || '',
    })));
    const ratio = (c) => { const m = c.fig.match(/\(([\d.]+)×\)/); return m ? Number(m[1]) : Infinity; };
    for (let i = 1; i < cards.length; i++) assert(ratio(cards[i]) <= ratio(cards[i - 1]) + 1e-9, `card ${i} (${cards[i].id}, ${ratio(cards[i])}) ranked below ${cards[i - 1].id} (${ratio(cards[i - 1])})`);
    const bad = cards.filter((c) => c.status === 'bad');
    for (const c of bad) assert(c.reasons.length > 0, `bad zone ${c.id} has no reason`);
    if (!fixture) assert(bad.length > 0, 'no zone misses the requirement: nothing was explained');
    return cards.map((c) => `${c.id} ${ratio(c)}× ${c.status}${c.reasons.length ? ` [${c.reasons.join('; ')}]` : ''}`).join(' | ');
  });
  if (docsDir) {
    const bad = await page.$('.zone-card[data-status="bad"]');
    if (bad) {
      await page.check('#heatmap-toggle');
      await page.waitForSelector('img.heatmap', { timeout: 30000 });
      await bad.click();  // fits the zone
      await page.waitForTimeout(600);
      await page.screenshot({ path: path.join(docsDir, 'map-bad-zone.png') });
      await page.uncheck('#heatmap-toggle');
      await page.click('#fit-site');
    }
  }

  if (!fixture) {
    await check('playback breaks the track at a gap, colours it by time and pauses the live layer', async () => {
      // A tag of our own, heard for 10 s, silent for 30 s, heard for 10 s more (ranges from its true place).
      const id = 'gaptest-1', h = site.tag_height ?? 1, now = Date.now() / 1000, t0 = now - 100, reports = [];
      for (const [off, x0] of [[0, 10], [40, 30]]) {
        for (let k = 0; k < 50; k++) {
          const x = x0 + 0.1 * k, y = 1.2, t = t0 + off + 0.2 * k;
          const ranges = site.anchors.filter((a) => Math.hypot(a.pos[0] - x, a.pos[1] - y) < 30)
            .map((a) => ({ anchor: a.id, d: Math.hypot(a.pos[0] - x, a.pos[1] - y, (a.pos[2] ?? h) - h) }));
          reports.push({ type: 'ranges', tag: id, t, ranges });
        }
      }
      const r = await fetch(`${base}/api/v1/reports`, { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(reports) });
      const ack = await r.json();
      assert(r.status === 202 && ack.accepted === reports.length, `POST answered ${r.status} ${JSON.stringify(ack).slice(0, 200)}`);
      await poll('the stored track', async () => (await fetchTrack(base, id, t0 - 1, t0 + 60)).length >= 80, 20000, 250);
      await page.evaluate((t) => window.rtls.selectTag(t), id);
      await poll('a loaded history', async () => {
        const s = await page.textContent('#hist-status');
        if (/^No fixes/.test(s)) await page.click('[data-range="300"]');
        return /^\d+ fixes/.test(s);
      }, 20000, 300);
      const hs = await page.evaluate(() => ({ segs: window.rtls.history.segments.map((s) => s.length), lines: window.rtls.history.lines }));
      const status = await page.textContent('#hist-status');
      assert(hs.segs.length === 2, `the track has ${hs.segs.length} pieces (${hs.segs.join(', ')}), expected 2`);
      assert(/1 gap/.test(status), `status reads "${status}"`);
      const colours = await page.evaluate(() => window.rtls.history.colours);
      assert(colours >= 2, `the track is drawn in ${colours} colour(s)`);
      await page.click('#play');
      await page.waitForSelector('#map.playing, .playing #map, #map-wrap #map.playing', { timeout: 3000 }).catch(() => {});
      const paused = await page.evaluate(() => document.querySelector('#map').classList.contains('playing') && !document.querySelector('#play-note').hidden);
      await page.click('#play');
      assert(paused, 'the live layer was not paused while playing');
      return `${hs.segs.join(' + ')} fixes in 2 pieces, ${hs.lines} time-coloured lines (${colours} colours); ${status.trim()}`;
    });
    await page.evaluate(() => window.rtls.selectTag(null));
  }

  await check('no two labels overlap at the default zoom', async () => {
    await page.click('#fit-site');
    await page.waitForTimeout(700);
    const r = await page.evaluate(() => {
      const els = [...document.querySelectorAll('.leaflet-tooltip.shelf-label, .leaflet-tooltip.zone-label, .leaflet-tooltip.anchor-label')];
      const m = document.querySelector('#map').getBoundingClientRect();
      // The vehicles' labels as the marker canvas drew them (container pixels).
      const shown = (window.rtls.vehLabels || []).map((b) => ({ t: b.id, x: m.x + b.x, y: m.y + b.y, w: b.w, h: b.h }));
      let hidden = 0;
      for (const el of els) {
        const cs = getComputedStyle(el), b = el.getBoundingClientRect();
        if (cs.display === 'none' || b.width === 0) continue;
        if (cs.visibility === 'hidden') { hidden++; continue; }
        shown.push({ t: el.textContent, x: b.x, y: b.y, w: b.width, h: b.height });
      }
      const pairs = [];
      for (let i = 0; i < shown.length; i++) for (let j = i + 1; j < shown.length; j++) {
        const a = shown[i], b = shown[j];
        if (a.x < b.x + b.w - 0.5 && b.x < a.x + a.w - 0.5 && a.y < b.y + b.h - 0.5 && b.y < a.y + a.h - 0.5) pairs.push(`${a.t}/${b.t}`);
      }
      return { shown: shown.length, hidden, pairs, veh: (window.rtls.vehLabels || []).length };
    });
    assert(r.pairs.length === 0, `${r.pairs.length} overlapping pairs: ${r.pairs.slice(0, 8).join(', ')}`);
    assert(r.shown > 0, 'no label shown at all');
    return `${r.shown} labels shown (${r.veh} vehicle labels), ${r.hidden} plan labels hidden to declutter, 0 overlapping`;
  });

  await check('colours: text contrast at least 4.5:1, kind colours distinct under deuteranopia', async () => {
    const pal = await import(url.pathToFileURL(path.join(repo, 'web/palette.js')).href);
    const samples = await page.evaluate(() => {
      const parse = (c) => { const m = c.match(/[\d.]+/g); return m ? m.map(Number) : null; };
      const bgOf = (el) => {
        for (let e = el; e; e = e.parentElement) {
          const c = parse(getComputedStyle(e).backgroundColor);
          if (c && (c.length < 4 || c[3] > 0.5)) return c.slice(0, 3);
          if (e.classList?.contains('leaflet-container')) return [22, 30, 41];  // the floor under the map's labels
        }
        return [14, 19, 26];
      };
      const out = [];
      const sel = '.topbar .stat, #conn-text, .legend label, .legend div, .zone-card .zname, .zone-card .zfig, .zone-card td, .zone-card th, .zone-card li, .zone-card .zstatus, .details dt, .details dd, .leaflet-tooltip.zone-label, .veh-label, #zones-summary, .sec-head h2';
      for (const el of document.querySelectorAll(sel)) {
        const cs = getComputedStyle(el), b = el.getBoundingClientRect();
        if (cs.display === 'none' || cs.visibility === 'hidden' || b.width === 0 || !el.textContent.trim()) continue;
        out.push({ what: `${el.className || el.tagName} "${el.textContent.trim().slice(0, 20)}"`, fg: parse(cs.color).slice(0, 3), bg: bgOf(el) });
      }
      const kinds = {};
      for (const k of ['agv', 'person', 'item', 'ref']) kinds[k] = parse(getComputedStyle(document.querySelector(`.sw-${k}`)).backgroundColor).slice(0, 3);
      return { out, kinds };
    });
    let worst = { c: 99 };
    for (const s of samples.out) { const c = pal.contrast(s.fg, s.bg); if (c < worst.c) worst = { c, s }; }
    assert(worst.c >= 4.5, `contrast ${worst.c.toFixed(2)}:1 for ${worst.s?.what} (${worst.s?.fg} on ${worst.s?.bg})`);
    const names = Object.keys(samples.kinds);
    let closest = { d: 1e9 };
    for (let i = 0; i < names.length; i++) for (let j = i + 1; j < names.length; j++) {
      const d = pal.deltaE(pal.deuteranopia(samples.kinds[names[i]]), pal.deuteranopia(samples.kinds[names[j]]));
      if (d < closest.d) closest = { d, pair: `${names[i]}/${names[j]}` };
    }
    assert(closest.d >= 20, `under deuteranopia ${closest.pair} differ by only ${closest.d.toFixed(1)} (CIE76)`);
    return `${samples.out.length} text samples, lowest contrast ${worst.c.toFixed(1)}:1; closest kinds under deuteranopia ${closest.pair} dE ${closest.d.toFixed(0)}`;
  });

  await check('at 1024x768 the map keeps at least 70 % of the width with the panel collapsed', async () => {
    const p2 = await browserCtx.newPage();
    await p2.setViewportSize({ width: 1024, height: 768 });
    await p2.goto(`${base}/`);
    await p2.waitForSelector('body[data-ready="1"]', { timeout: 20000 });
    const share = () => p2.evaluate(() => document.querySelector('#map').getBoundingClientRect().width / window.innerWidth);
    const legend = () => p2.evaluate(() => document.querySelector('#legend').getBoundingClientRect().width / document.querySelector('#map').getBoundingClientRect().width);
    const start = await share();
    await p2.click('#panel-toggle');
    await p2.waitForTimeout(300);
    const open = await share();
    await p2.click('#panel-toggle');
    await p2.waitForTimeout(300);
    const collapsed = await share(), leg = await legend();
    if (docsDir) await p2.screenshot({ path: path.join(docsDir, 'map-1024.png') });
    await p2.close();
    assert(collapsed >= 0.7, `collapsed, the map has ${(collapsed * 100).toFixed(0)} % of the width`);
    assert(open < collapsed, 'the panel toggle changed nothing');
    return `map ${(start * 100).toFixed(0)} % at start, ${(open * 100).toFixed(0)} % with the panel open, ${(collapsed * 100).toFixed(0)} % collapsed; legend ${(leg * 100).toFixed(0)} % of the map`;
  });

  // 30 s against the server (the figure of docs/map.md and the README); 10 s against the fixture, whose
  // figure only shows that the measurement works (CI time).
  const CPU_S = fixture ? 10 : 30;
  await check(`browser CPU over ${CPU_S} s live with nothing selected (measured, not asserted)`, async () => {
    await page.evaluate(() => window.rtls.selectTag(null));
    await page.click('#fit-site');
    await page.mouse.move(4, 4);  // off the map, as on a wall display: no hover work
    await page.waitForTimeout(1000);
    // The composited layers (Chromium's layer tree over DevTools), counted before and not during the run.
    let layerCount = null;
    try {
      const cdp = await browserCtx.newCDPSession(page);
      const got = new Promise((r) => cdp.on('LayerTree.layerTreeDidChange', (e) => { if (e.layers) r(e.layers.length); }));
      await cdp.send('LayerTree.enable');
      layerCount = await Promise.race([got, new Promise((r) => setTimeout(() => r(null), 3000))]);
      await cdp.send('LayerTree.disable');
      await cdp.detach();
    } catch { /* no layer tree: the figure is left out */ }
    const d0 = await page.evaluate(() => window.rtls.draws || 0);
    const c0 = chromiumCpu(), w0 = Date.now();
    await page.waitForTimeout(CPU_S * 1000);
    const c1 = chromiumCpu(), w1 = Date.now();
    const d1 = await page.evaluate(() => window.rtls.draws || 0);
    const wall = (w1 - w0) / 1000, byProc = {};
    let total = 0;
    for (const [pid, v] of c1) { const d = v.ticks - (c0.get(pid)?.ticks ?? v.ticks); total += d; byProc[v.type] = (byProc[v.type] || 0) + d; }
    const hz = 100;  // USER_HZ
    const pctOf = (t) => ((100 * t) / hz / wall).toFixed(1);
    const counts = await page.evaluate(() => window.rtls.counts);
    log(`# browser CPU over ${wall.toFixed(1)} s live, nothing selected: ${pctOf(total)} % of one core (${Object.entries(byProc).map(([k, v]) => `${k} ${pctOf(v)} %`).join(', ')}); ${d1 - d0} draw passes (${((d1 - d0) / wall).toFixed(1)}/s); ${counts.live} tags live; ${layerCount ?? '?'} composited layers; load average ${os.loadavg()[0].toFixed(1)}`);
    return `${pctOf(total)} % of one core`;
  });

  // The views of docs/map.md: the supervisor's (nothing selected), and an AGV's history playing back; before
  // the paused-server check, after which the anchors read silent until their health is next fetched.
  if (docsDir) {
    await page.evaluate(() => window.rtls.selectTag(null));
    await page.click('#fit-site');
    await page.waitForTimeout(1500);
    await page.screenshot({ path: path.join(docsDir, 'map-supervisor.png') });
    await page.fill('#search', agv);
    await page.press('#search', 'Enter');
    await poll('a loaded history', async () => /^\d+ fixes/.test(await page.textContent('#hist-status')), 15000, 200);
    await page.click('[data-range="900"]');
    await poll('a loaded history', async () => /^\d+ fixes/.test(await page.textContent('#hist-status')), 15000, 200);
    await page.click('#fit-site');
    await page.selectOption('#play-speed', '10');  // slow enough to be still playing when the picture is taken
    await page.click('#play');
    await page.waitForTimeout(3000);
    await page.screenshot({ path: path.join(docsDir, 'map-playback.png') });
    await page.click('#play');
  }

  await check('anchors view: an anchor opens its detail panel, coloured by the health GET /api/v1/anchors gives (or says it has none)', async () => {
    // The anchor nearest the site's middle: clear of the legend and the map's controls.
    const mid = [(site.bounds.min[0] + site.bounds.max[0]) / 2, (site.bounds.min[1] + site.bounds.max[1]) / 2];
    const a = site.anchors.slice().sort((p, q) => Math.hypot(p.pos[0] - mid[0], p.pos[1] - mid[1]) - Math.hypot(q.pos[0] - mid[0], q.pos[1] - mid[1]))[0];
    await page.click('#fit-site');
    const r = await fetch(`${base}/api/v1/anchors`);
    const health = r.ok ? await r.json() : null;
    await page.click(`[data-anchor-id="${a.id}"]`);
    await page.waitForSelector('#anchor-sel:not([hidden])', { timeout: 5000 });
    assert((await page.textContent('#anchor-id')) === a.id, 'the panel shows another anchor');
    const pos = (await page.textContent('#anchor-details [data-field="Position"]')).split(',').map(parseFloat);
    assert(Math.hypot(pos[0] - a.pos[0], pos[1] - a.pos[1]) < 0.01, `position ${pos} vs ${a.pos}`);
    let note;
    if (health) {
      const want = health.find((h) => h.id === a.id)?.health?.state;
      await poll('the anchor coloured by its health', async () => (await page.getAttribute(`[data-anchor-id="${a.id}"]`, 'data-health')) === want, 15000, 250);
      note = `${a.id}: ${want} as the API says`;
    } else {
      assert(r.status === 404, `GET /api/v1/anchors answered ${r.status}`);
      const t = await page.textContent('#anchor-details');
      assert(/not served/.test(t), `details read "${t}"`);
      note = `${a.id}: the server has no GET /api/v1/anchors (404); the panel says so and shows the page's own figures`;
    }
    await page.click('#anchor-close');
    return note;
  });

  await check('anchor panel: the learnt range bias, its sigma, whether applied, what health judged and the bias history, as GET /api/v1/anchors says', async () => {
    const r = await fetch(`${base}/api/v1/anchors`);
    if (!r.ok) {
      assert(r.status === 404, `GET /api/v1/anchors answered ${r.status}`);
      return 'the server has no GET /api/v1/anchors (404): no calibration to show';
    }
    // The anchor the reference tags taught most, once its history has a few points (one every 2 s).
    const list = await poll('an anchor with a calibration history', async () => {
      const l = await getJson(base, '/api/v1/anchors');
      return l.some((x) => (x.calibration?.history?.length || 0) >= 4) ? l : null;
    }, 60000, 1000);
    const a = list.filter((x) => x.calibration).sort((p, q) => q.calibration.samples - p.calibration.samples)[0];
    await page.fill('#search', a.id);
    await page.press('#search', 'Enter');
    await page.waitForSelector('#anchor-sel:not([hidden])', { timeout: 5000 });
    assert((await page.textContent('#anchor-id')) === a.id, 'the panel shows another anchor');
    // The page refreshes the anchors every 10 s: wait for a refresh that has the history points.
    const shown = await poll('the calibration in the panel', async () => page.evaluate((id) => {
      const c = window.rtls.anchorHealth instanceof Map ? window.rtls.anchorHealth.get(id)?.calibration : null;
      const q = (f) => document.querySelector(`#anchor-details [data-field="${f}"]`)?.textContent || null;
      const svg = document.querySelector('#anchor-details svg.cal-history');
      if (!c || !svg || c.history.length < 4) return null;
      return { c, bias: q('Learnt bias'), applied: q('Applied'), samples: q('Samples'), judged: q('Judged on'),
        points: Number(svg.dataset.points), dots: svg.querySelectorAll('circle').length,
        health: window.rtls.anchorHealth.get(id).health };
    }, a.id), 30000, 500);
    const c = shown.c;
    assert(shown.bias === `${(c.bias * 100).toFixed(1)} ± ${(c.sigma * 100).toFixed(1)} cm`, `bias "${shown.bias}", data ${c.bias} +- ${c.sigma}`);
    assert(/^yes/.test(shown.applied) === c.applied, `applied "${shown.applied}", data ${c.applied}`);
    assert(shown.samples.startsWith(String(c.samples)), `samples "${shown.samples}", data ${c.samples}`);
    assert(shown.judged === (shown.health.judged === 'calibrated' ? 'calibrated ranges' : 'raw ranges'), `judged "${shown.judged}", data ${shown.health.judged}`);
    assert(shown.points === c.history.length && shown.dots === c.history.length, `${shown.dots} dots for ${c.history.length} history points`);
    // What the page holds is the server's: the same anchor's figures a moment later have at least as many samples,
    // and a history that starts the same.
    const now = (await getJson(base, '/api/v1/anchors')).find((x) => x.id === a.id).calibration;
    assert(now.samples >= c.samples && now.history[0].t === c.history[0].t, `the server has ${now.samples} samples from ${now.history[0].t}, the page ${c.samples} from ${c.history[0].t}`);
    if (docsDir) {
      await page.evaluate(() => { const b = window.rtls.site.bounds; window.rtls.map.fitBounds([[b.min[1], b.min[0]], [b.max[1], b.max[0]]], { animate: false }); });
      await page.waitForTimeout(400);  // the fit settles for the picture (not a readiness wait)
      await page.screenshot({ path: path.join(docsDir, 'map-anchors.png') });
    }
    await page.click('#anchor-close');
    return `${a.id}: learnt ${shown.bias}, applied ${c.applied}, ${c.samples} samples, judged ${shown.health.judged}, ${shown.dots} history points`;
  });

  await check('a paused server (SIGSTOP) turns the page stale within 5 s, the count falls to 0 live with every tag silent, and it recovers', async () => {
    await page.waitForSelector('#conn.conn-live', { timeout: 20000 });
    const age0 = await page.textContent('#fix-age');
    assert(/newest fix (< )?\d/.test(age0), `the pill shows "${age0}"`);
    const positioned = await page.evaluate(() => [...window.rtls.tags.values()].filter((e) => e.fix).length);
    srv.child.kill('SIGSTOP');
    const t0 = Date.now();
    let staleAfter;
    try {
      await page.waitForSelector('#conn.conn-stale', { timeout: 5000 });
      staleAfter = (Date.now() - t0) / 1000;
      const banner = await page.textContent('#feed-banner');
      assert(/No data from the server/.test(banner), `banner reads "${banner}"`);
      if (docsDir) await page.screenshot({ path: path.join(docsDir, 'map-stale.png') });
      // Past the 10 s a tag counts as live: nothing was heard, so nothing is live.
      await page.waitForTimeout(Math.max(0, 11000 - (Date.now() - t0)));
      const live = Number(await page.textContent('#count-tags')), silent = Number(await page.textContent('#count-silent'));
      assert(live === 0 && silent === positioned, `paused 11 s: ${live} live, ${silent} silent of ${positioned}`);
    } finally { srv.child.kill('SIGCONT'); }
    await page.waitForSelector('#conn.conn-live', { timeout: 20000 });
    await poll('tags live again', async () => Number(await page.textContent('#count-tags')) > 0, 15000, 250);
    return `stale after ${staleAfter.toFixed(1)} s; ${positioned} tags silent at 11 s; live again ${((Date.now() - t0) / 1000).toFixed(1)} s after the pause began`;
  });

  if (fixture) {
    await check('zone enter/exit events from the feed are listed', async () => {
      await page.waitForSelector('#event-list li', { timeout: 45000 });
      const t = await page.textContent('#event-list li');
      assert(/(entered|left) /.test(t), `event reads "${t}"`);
      return t.trim();
    });

    await check('a dropped feed is shown plainly and reconnects by itself', async () => {
      const r = await fetch(`${base}/fixture/ws-drop?for=3`, { method: 'POST' });
      assert(r.ok, 'fixture refused ws-drop');
      await page.waitForSelector('#conn.conn-down', { timeout: 10000 });
      await page.waitForSelector('#feed-banner:not([hidden])', { timeout: 5000 });
      const text = await page.textContent('#feed-banner');
      assert(/Live feed down/.test(text) && /Reconnecting in/.test(text), `banner reads "${text}"`);
      await page.waitForSelector('#conn.conn-live', { timeout: 30000 });
      assert(await page.isHidden('#feed-banner'), 'banner still shown after reconnecting');
      return text.replace(/\s+/g, ' ').slice(0, 80);
    });

    await check('with a read token: ?token= is sent as Bearer and on the WebSocket; the login form sets an HttpOnly cookie instead', async () => {
      const tsrv = await startServer(process.execPath, [path.join(here, 'fixture_server.mjs'), '--port', '0', '--ws-port', '0', '--token', 's3cret'], 'fixture-token');
      const p2 = await browserCtx.newPage();
      await p2.goto(`${tsrv.base}/`);
      // Without a token the page asks for one (its login form); a wrong one is refused there.
      await p2.waitForSelector('#login #login-token', { timeout: 10000 });
      await p2.fill('#login-token', 'wrong');
      await p2.click('#login-submit');
      await p2.waitForFunction(() => /not valid/.test(document.getElementById('login-error')?.textContent || ''), null, { timeout: 10000 });
      await p2.goto(`${tsrv.base}/?token=s3cret`);
      await p2.waitForSelector('body[data-ready="1"]', { timeout: 15000 });
      assert((await p2.$$('path.shelf[data-shelf-id]')).length === site.shelves.length, 'shelves missing with the token');
      await p2.waitForSelector('#conn.conn-live', { timeout: 15000 });
      await p2.close();
      // The login: the token typed in once, then an HttpOnly cookie carries it (no ?token= in the URL), on
      // the fetches and on the WebSocket.
      const p3 = await browserCtx.newPage();
      await p3.goto(`${tsrv.base}/`);
      await p3.waitForSelector('#login #login-token', { timeout: 10000 });
      await p3.fill('#login-token', 's3cret');
      await p3.click('#login-submit');
      await p3.waitForSelector('body[data-ready="1"]', { timeout: 15000 });
      await p3.waitForSelector('#conn.conn-live', { timeout: 15000 });
      assert(!/token/.test(p3.url()), `the URL after the login carries no token: ${p3.url()}`);
      const cookies = await browserCtx.cookies(tsrv.base);
      const c = cookies.find((k) => k.name === 'rtls_token');
      assert(c && c.httpOnly && c.sameSite === 'Strict', `login cookie: ${JSON.stringify(cookies)}`);
      assert(await p3.evaluate(() => !document.cookie.includes('rtls_token')), 'the page script can read the cookie');
      await p3.close();
      await browserCtx.clearCookies();
      tsrv.child.kill('SIGTERM');
    });
    // The token page's first load logs the 401 on purpose; not a page error of the main page.
  }

  await check('nothing was fetched from outside the server, and the page threw no error', async () => {
    assert(foreign.length === 0, `requests to other hosts: ${foreign.slice(0, 5).join(', ')}`);
    // Expected: the refused handshakes while the fixture drops the feed, the token page's first 401, and a
    // 503 "engine busy, retry" the page retries by itself.
    const errs = pageErrors.filter((e) => !/401 \(Unauthorized\)/.test(e) && !/WebSocket connection to .* failed/.test(e) &&
      !/status of 503/.test(e) && !/status of 404/.test(e));  // 404: GET /api/v1/anchors where a server has none
    assert(errs.length === 0, `page errors: ${errs.slice(0, 5).join(' | ')}`);
  });

  // The view for the README: the whole site, an AGV selected with its history loaded.
  await check('screenshot of the dashboard', async () => {
    await page.fill('#search', agv);
    await page.press('#search', 'Enter');
    await poll('a loaded history', async () => /^\d+ fixes/.test(await page.textContent('#hist-status')), 15000, 200);
    await page.click('#fit-site');
    await page.waitForTimeout(400);  // let the fit animation settle for the picture (not a readiness wait)
    const file = path.join(outDir, 'dashboard.png');
    await page.screenshot({ path: file });
    if (screenshotFile) { fs.mkdirSync(path.dirname(path.resolve(screenshotFile)), { recursive: true }); fs.copyFileSync(file, screenshotFile); }
    return screenshotFile ? `saved to ${screenshotFile}` : file;
  });

  exitCode = results.every((r) => r.ok) ? 0 : 1;
} catch (e) {
  log(`not ok - setup: ${e && e.stack ? e.stack : e}`);
  results.push({ name: 'setup', ok: false });
} finally {
  await cleanup();
  clearTimeout(hardStop);
}
const passed = results.filter((r) => r.ok).length, failed = results.length - passed;
log(`${passed} passed, ${failed} failed`);
process.exit(failed ? 1 : exitCode);
