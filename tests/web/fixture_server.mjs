// A stand-in for rtls-server that speaks the v1 contract (CONTRACT.md sections 3 and 4) with canned,
// seeded data: serves web/, the REST reads, an export, and /ws/live on a second port through a small
// hand-written WebSocket upgrade (RFC 6455, text frames only). Used by the browser tests for
// determinism and for the page's own development; the same tests also run against the real server.
//
//   node tests/web/fixture_server.mjs [--port N] [--ws-port N] [--token T] [--site FILE]
//     [--agvs N] [--items N] [--item-every TICKS] (the last three for the built-in site)
// prints "http port N" and "ws port N" on stdout, like the server. Test hooks (fixture only):
//   POST /fixture/ws-drop?for=SECONDS  closes every live socket and refuses new ones for that long.
import http from 'node:http';
import crypto from 'node:crypto';
import fs from 'node:fs';
import path from 'node:path';
import url from 'node:url';
import { crbRmse } from '../../web/geometry.js';

const here = path.dirname(url.fileURLToPath(import.meta.url));
const webRoot = path.resolve(here, '../../web');
const args = process.argv.slice(2);
const opt = (name, def) => { const i = args.indexOf(name); return i >= 0 ? args[i + 1] : def; };
const httpPortArg = Number(opt('--port', 0));
const wsPortArg = Number(opt('--ws-port', 0));
const token = opt('--token', '');
const nAgv = Number(opt('--agvs', 4));       // more of each for load checks of the page
const nItems = Number(opt('--items', 24));
const itemEvery = Number(opt('--item-every', 10));  // an item reports every N ticks of 100 ms

// ---- a small seeded site -------------------------------------------------------------------------
let seed = 42;
const rand = () => { seed = (seed * 1664525 + 1013904223) >>> 0; return seed / 4294967296; };
const gauss = () => Math.sqrt(-2 * Math.log(rand() + 1e-12)) * Math.cos(2 * Math.PI * rand());

// The built-in site, or --site FILE (e.g. config/demo-warehouse.json) to see a real floor plan move.
const siteFile = opt('--site', '');
const site = siteFile ? JSON.parse(fs.readFileSync(siteFile, 'utf8')) : builtinSite();
function builtinSite() {
  const site = {
    name: 'fixture-warehouse', bounds: { min: [0, 0], max: [60, 40] }, tag_height: 1.0,
    anchors: [], shelves: [], aisles: [], zones: [], tags: [],
    radio: { mode: 'twr', range_sigma: 0.03, tdoa_sigma: 0.05 },
  };
  [[0, 0], [30, 0], [60, 0], [0, 20], [60, 20], [0, 40], [30, 40], [60, 40], [20, 20], [40, 20]].forEach((p, i) =>
    site.anchors.push({ id: `BS${i + 1}`, pos: [p[0], p[1], 6.0] }));
  for (let r = 0; r < 6; r++) {
    const y = 4 + r * 6;
    site.shelves.push({ id: `R${String(2 * r + 1).padStart(2, '0')}`, polygon: [[4, y], [27, y], [27, y + 1.2], [4, y + 1.2]], height: 4.5 });
    site.shelves.push({ id: `R${String(2 * r + 2).padStart(2, '0')}`, polygon: [[33, y], [56, y], [56, y + 1.2], [33, y + 1.2]], height: 4.5 });
    site.aisles.push({ id: `A${String(r + 1).padStart(2, '0')}`, polyline: [[3, y - 1.5], [57, y - 1.5]], width: 2.8 });
  }
  site.aisles.push({ id: 'A07', polyline: [[30, 1], [30, 39]], width: 3.5 });
  site.zones.push({ id: 'Z1', name: 'West racks', polygon: [[0, 0], [30, 0], [30, 40], [0, 40]] });
  site.zones.push({ id: 'Z2', name: 'East racks', polygon: [[30, 0], [60, 0], [60, 34], [30, 34]] });
  site.zones.push({ id: 'Z3', name: 'Dock', polygon: [[30, 34], [60, 34], [60, 40], [30, 40]] });
  for (let i = 1; i <= nAgv; i++) site.tags.push({ id: `agv-${i}`, kind: 'agv', height: 0.6 });
  site.tags.push({ id: 'person-1', kind: 'person', height: 1.2 });
  for (let i = 1; i <= nItems; i++) site.tags.push({ id: `pallet-${String(i).padStart(4, '0')}`, kind: 'item' });
  site.tags.push({ id: 'ref-1', kind: 'reference', pos: [15, 10.5, 1.0] });
  site.tags.push({ id: 'ref-2', kind: 'reference', pos: [45, 28.5, 1.0] });
  return site;
}
const zoneOf = (x, y) => {
  for (const z of site.zones) {
    const p = z.polygon;
    let inside = false;
    for (let i = 0, j = p.length - 1; i < p.length; j = i++) {
      if ((p[i][1] > y) !== (p[j][1] > y) && x < ((p[j][0] - p[i][0]) * (y - p[i][1])) / (p[j][1] - p[i][1]) + p[i][0]) inside = !inside;
    }
    if (inside) return z.id;
  }
  return null;
};

// ---- fixes ---------------------------------------------------------------------------------------
const history = new Map();  // tag -> [Fix] ordered by t
const latest = new Map();
const t0 = Date.now() / 1000;
const makeFix = (tag, t, x, y, z, s) => ({
  tag, t: Math.round(t * 1000) / 1000, x: +(x + s * gauss()).toFixed(4), y: +(y + s * gauss()).toFixed(4), z,
  cov: [s * s, 0.2 * s * s, 1.3 * s * s].map((v) => +v.toPrecision(4)), zone: zoneOf(x, y), anchors: 5 + Math.floor(rand() * 3),
  rejected: rand() < 0.2 ? ['BS' + (1 + Math.floor(rand() * 10))] : [], residual: +(0.01 + 0.02 * rand()).toFixed(4),
  source: 'ranges', filtered: true,
});
// Motion: moving tags go round a closed route at their own speed; the rest stand still.
const routes = new Map();  // id -> {pts, len: [segment lengths], total, speed, offset, z, sigma}
const resting = new Map(); // id -> {x, y, z, shelf, sigma, every}
const makeRoute = (pts, speed, offset, z, sigma) => {
  const len = pts.map((p, k) => { const q = pts[(k + 1) % pts.length]; return Math.hypot(q[0] - p[0], q[1] - p[1]); });
  return { pts, len, total: len.reduce((a, b) => a + b, 0) || 1, speed, offset, z, sigma };
};
const pingPong = (pl) => pl.concat(pl.slice(1, -1).reverse());
const along = (r, t) => {
  let d = ((((t * r.speed) + r.offset) % r.total) + r.total) % r.total;
  for (let k = 0; k < r.pts.length; k++) {
    const p = r.pts[k], q = r.pts[(k + 1) % r.pts.length];
    if (d <= r.len[k]) { const f = r.len[k] ? d / r.len[k] : 0; return [p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])]; }
    d -= r.len[k];
  }
  return r.pts[0];
};
{
  let agv = 0, person = 0, item = 0;
  const shelves = site.shelves || [], aisles = site.aisles || [];
  const [bx0, by0] = site.bounds.min, [bx1, by1] = site.bounds.max;
  for (const t of site.tags) {
    if (t.kind === 'agv' || t.kind === 'person') {
      const k = t.kind === 'agv' ? agv++ : person++;
      let pts;
      if (!siteFile && t.kind === 'agv') { const i = k % 5; pts = [[3, 2.5 + 6 * i], [57, 2.5 + 6 * i], [57, 8.5 + 6 * i], [3, 8.5 + 6 * i]]; }
      else if (!siteFile) pts = Array.from({ length: 36 }, (_, a) => [30 + 8 * Math.sin(a / 5.73), 20 + 12 * Math.cos(a / 5.73)]);
      else if (aisles.length) pts = pingPong(aisles[(t.kind === 'agv' ? k : 3 * k + 1) % aisles.length].polyline);
      else pts = [[bx0 + 2, by0 + 2], [bx1 - 2, by0 + 2], [bx1 - 2, by1 - 2], [bx0 + 2, by1 - 2]];
      routes.set(t.id, makeRoute(pts, t.kind === 'agv' ? 1.2 + 0.1 * (k % 5) : 0.8, 17 * k, t.height ?? 1.0, t.kind === 'agv' ? 0.03 : 0.05));
    } else if (t.kind === 'reference' && t.pos) {
      resting.set(t.id, { x: t.pos[0], y: t.pos[1], z: t.pos[2] ?? 1.0, shelf: null, sigma: 0.025, every: 10 });
    } else if (shelves.length) {
      // Items spread along the shelves: a point on the shelf's long axis, mid-depth.
      const sh = shelves[item % shelves.length], f = 0.05 + 0.9 * ((item * 0.37) % 1);
      const xs = sh.polygon.map((p) => p[0]), ys = sh.polygon.map((p) => p[1]);
      const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
      const [x, y] = x1 - x0 >= y1 - y0 ? [x0 + f * (x1 - x0), (y0 + y1) / 2] : [(x0 + x1) / 2, y0 + f * (y1 - y0)];
      resting.set(t.id, { x, y, z: 1.0, shelf: sh.id, sigma: 0.02, every: itemEvery });
      item++;
    } else {
      resting.set(t.id, { x: (bx0 + bx1) / 2, y: (by0 + by1) / 2, z: 1.0, shelf: null, sigma: 0.02, every: itemEvery });
    }
  }
}
let tick = 0;
const pending = [];
const zoneEvents = [];
const record = (f) => {
  const before = latest.get(f.tag);
  if (before && before.zone !== f.zone) {
    if (before.zone) zoneEvents.push({ type: 'zone', tag: f.tag, zone: before.zone, event: 'exit', t: f.t });
    if (f.zone) zoneEvents.push({ type: 'zone', tag: f.tag, zone: f.zone, event: 'enter', t: f.t });
  }
  if (!history.has(f.tag)) history.set(f.tag, []);
  const h = history.get(f.tag); h.push(f);
  if (h.length > 20000) h.splice(0, h.length - 20000);
  latest.set(f.tag, f); pending.push(f);
};
const step = (t) => {
  for (const [id, r] of routes) { const [x, y] = along(r, t - t0); record(makeFix(id, t, x, y, r.z, r.sigma)); }
  for (const [id, p] of resting) if (tick % p.every === 0) record(makeFix(id, t, p.x, p.y, p.z, p.sigma));
  tick++;
};
// Back-fill two minutes so that a history is there at once.
for (let t = t0 - 120; t < t0; t += 0.1) step(t);
pending.length = 0;
zoneEvents.length = 0;

const zoneStats = (z, k) => ({
  predicted: { rmse: 0.03 + 0.01 * k, cep95: 0.06 + 0.02 * k },
  measured: { n: 3000 - 500 * k, mean: 0.02 + 0.01 * k, rmse: 0.027 + 0.012 * k, cep50: 0.019 + 0.01 * k, cep95: 0.052 + 0.03 * k,
    within: { '0.08': 0.97 - 0.08 * k, '0.15': 1.0 - 0.02 * k } },
  live: { fixes_per_s: +(5 + 3 * k + rand()).toFixed(1), residual_rms: 0.03, outlier_share: 0.04 },
});

// ---- HTTP ----------------------------------------------------------------------------------------
const mime = { '.html': 'text/html', '.js': 'text/javascript', '.mjs': 'text/javascript', '.css': 'text/css',
  '.png': 'image/png', '.svg': 'image/svg+xml', '.json': 'application/json', '.map': 'application/json' };
const send = (res, code, body, type = 'application/json') => {
  res.writeHead(code, { 'Content-Type': type, 'Cache-Control': 'no-store' });
  res.end(typeof body === 'string' || Buffer.isBuffer(body) ? body : JSON.stringify(body));
};
const err = (res, code, msg, short) => send(res, code, { error: msg, code: short });
const kindOf = (id) => (site.tags.find((t) => t.id === id) || { kind: 'unknown' }).kind;
const rangeOf = (q, id) => {
  const from = q.has('from') ? Number(q.get('from')) : -Infinity, to = q.has('to') ? Number(q.get('to')) : Infinity;
  return (history.get(id) || []).filter((f) => f.t >= from && f.t <= to);
};
let wsDropUntil = 0;

function accuracyGrid(s) {
  const step = 0.5, [x0, y0] = s.bounds.min, [x1, y1] = s.bounds.max;
  const nx = Math.floor((x1 - x0) / step) + 1, ny = Math.floor((y1 - y0) / step) + 1, rmse = [], cep95 = [];
  let covered = 0, sum = 0;
  for (let j = 0; j < ny; j++) for (let i = 0; i < nx; i++) {
    const v = crbRmse(s, x0 + i * step, y0 + j * step);
    rmse.push(Number.isFinite(v) ? Math.round(v * 1e4) / 1e4 : null); cep95.push(Number.isFinite(v) ? Math.round(v * 1.73 * 1e4) / 1e4 : null);
    if (Number.isFinite(v)) { covered++; sum += v * 1.73; }
  }
  return { zone: null, origin: [x0, y0], step, nx, ny, height: s.tag_height ?? 1, model: 'toa', max_range: 50, max_links: 0,
    line_of_sight: false, cells: nx * ny, covered, mean_rmse: covered ? sum / 1.73 / covered : 0, mean_cep95: covered ? sum / covered : 0, rmse, cep95 };
}

const cookieToken = (req) => {
  const m = /(?:^|;\s*)rtls_token=([^;]*)/.exec(req.headers.cookie || '');
  return m ? decodeURIComponent(m[1]) : null;
};

// A zone's mean CEP95 over its 1 m cells (centre inside the polygon), as the server's POST grid answers it.
function zonePrediction(s, z) {
  const p = z.polygon, xs = p.map((v) => v[0]), ys = p.map((v) => v[1]);
  const inside = (x, y) => {
    let r = false;
    for (let i = 0, j = p.length - 1; i < p.length; j = i++) {
      if ((p[i][1] > y) !== (p[j][1] > y) && x < ((p[j][0] - p[i][0]) * (y - p[i][1])) / (p[j][1] - p[i][1]) + p[i][0]) r = !r;
    }
    return r;
  };
  let cells = 0, covered = 0, sum = 0, sumR = 0;
  for (let y = Math.min(...ys) + 0.5; y < Math.max(...ys); y += 1) for (let x = Math.min(...xs) + 0.5; x < Math.max(...xs); x += 1) {
    if (!inside(x, y)) continue;
    cells++;
    const v = crbRmse(s, x, y);
    if (Number.isFinite(v)) { covered++; sumR += v; sum += v * 1.73; }
  }
  return { cep95: covered ? sum / covered : 0, rmse: covered ? sumR / covered : 0, cells, covered };
}

const server = http.createServer((req, res) => {
  const u = new URL(req.url, 'http://x');
  const p = u.pathname, q = u.searchParams;
  // The page's login (as rtls-server's POST /api/v1/login): the token in, an HttpOnly cookie out.
  if (p === '/api/v1/login' && req.method === 'POST') {
    let body = '';
    req.on('data', (d) => { body += d; });
    req.on('end', () => {
      let t = null;
      try { t = JSON.parse(body).token; } catch { /* not JSON */ }
      if (!token) return send(res, 200, { login: 'open' });
      if (t !== token) return err(res, 401, 'Authorization: the token is not valid', 'unauthorized');
      res.setHeader('Set-Cookie', `rtls_token=${encodeURIComponent(t)}; Path=/; HttpOnly; SameSite=Strict`);
      return send(res, 200, { login: 'cookie' });
    });
    return;
  }
  if (p.startsWith('/api/') && token) {
    const auth = req.headers.authorization || '';
    if (auth !== `Bearer ${token}` && cookieToken(req) !== token) return err(res, 401, 'missing or wrong read token', 'unauthorized');
  }
  if (p === '/healthz') return send(res, 200, { ok: true });
  if (p === '/fixture/ws-drop' && req.method === 'POST') {
    wsDropUntil = Date.now() + 1000 * Number(q.get('for') || 3);
    for (const c of wsClients) c.destroy();
    wsClients.clear();
    return send(res, 200, { dropped: true });
  }
  if (p === '/api/v1/config') return send(res, 200, { http_port: server.address().port, ws_port: wsServer.address().port, version: 'fixture', solver: 'fixture' });
  if (p === '/api/v1/site') return send(res, 200, site);
  if (p === '/api/v1/zones') return send(res, 200, site.zones.map((z, k) => ({ ...z, stats: zoneStats(z, k) })));
  // The predicted-accuracy grid (docs/api-extensions.md); the fixture's bound is the plain CRB of every
  // anchor within 50 m (no racks), which is all the page needs to draw and read out.
  // POST: the same for a candidate site in the body (a planner's proposal).
  if (p === '/api/v1/accuracy/grid' && req.method === 'POST') {
    let body = '';
    req.on('data', (d) => { body += d; });
    req.on('end', () => {
      let candidate;
      try { candidate = JSON.parse(body); } catch { return err(res, 400, 'site: invalid JSON', 'invalid_site'); }
      if (!candidate || !Array.isArray(candidate.anchors) || !candidate.bounds) return err(res, 400, 'anchors: missing', 'invalid_site');
      // Without ?zone: each of the candidate's zones before (the fixture's site) and after (docs/api-extensions.md).
      const zones = (candidate.zones || []).map((z) => {
        const was = site.zones.find((c) => c.id === z.id);
        return { id: z.id, name: z.name || '', before: was ? zonePrediction(site, was) : null, after: zonePrediction(candidate, z) };
      });
      return send(res, 200, { ...accuracyGrid(candidate), zones });
    });
    return;
  }
  if (p === '/api/v1/accuracy/grid') return send(res, 200, accuracyGrid(site));
  if (p === '/api/v1/positions') return send(res, 200, [...latest.values()]);
  if (p === '/api/v1/tags') return send(res, 200, site.tags.map((t) => ({ id: t.id, kind: t.kind, last: latest.get(t.id) || null })));
  let m = p.match(/^\/api\/v1\/tags\/([A-Za-z0-9._:-]+)$/);
  if (m) {
    const id = m[1];
    if (!history.has(id)) return err(res, 404, `no tag ${id}`, 'not_found');
    const out = { id, kind: kindOf(id), last: latest.get(id) };
    const p = resting.get(id);
    if (out.kind === 'item' && p) out.item = { pos: [p.x, p.y, p.z], sigma: 0.012, since: t0 - 120, shelf: p.shelf, zone: zoneOf(p.x, p.y) };
    return send(res, 200, out);
  }
  m = p.match(/^\/api\/v1\/tags\/([A-Za-z0-9._:-]+)\/track$/);
  if (m) {
    const id = m[1];
    if (!history.has(id)) return err(res, 404, `no tag ${id}`, 'not_found');
    const limit = Math.min(Number(q.get('limit') || 1000), 10000);
    const pts = rangeOf(q, id);
    const page = pts.slice(0, limit);
    return send(res, 200, { tag: id, points: page, next: pts.length > limit ? pts[limit].t : null });
  }
  if (p === '/api/v1/export') {
    const tags = (q.get('tags') || '').split(',').filter(Boolean).sort();
    const fmt = q.get('format') || 'ndjson';
    const rows = tags.flatMap((id) => rangeOf(q, id));
    if (fmt === 'csv') {
      const head = 'tag,t,x,y,z,cov_xx,cov_xy,cov_yy,zone,anchors,residual,source,filtered';
      const body = rows.map((f) => [f.tag, f.t, f.x, f.y, f.z, ...f.cov, f.zone || '', f.anchors, f.residual, f.source, f.filtered].join(','));
      res.writeHead(200, { 'Content-Type': 'text/csv', 'Content-Disposition': `attachment; filename="track.csv"` });
      return res.end([head, ...body].join('\n') + '\n');
    }
    if (fmt === 'geojson') {
      const fc = { type: 'FeatureCollection', features: rows.map(({ x, y, z, ...rest }) => ({ type: 'Feature', geometry: { type: 'Point', coordinates: [x, y, z] }, properties: rest })) };
      res.writeHead(200, { 'Content-Type': 'application/geo+json', 'Content-Disposition': `attachment; filename="track.geojson"` });
      return res.end(JSON.stringify(fc));
    }
    if (fmt === 'ndjson') {
      res.writeHead(200, { 'Content-Type': 'application/x-ndjson', 'Content-Disposition': `attachment; filename="track.ndjson"` });
      return res.end(rows.map((f) => JSON.stringify(f)).join('\n') + '\n');
    }
    return err(res, 400, 'format must be csv, geojson or ndjson', 'bad_format');
  }
  if (p.startsWith('/api/')) return err(res, 404, `no route ${p}`, 'not_found');
  // Static files from web/ (index.html at /).
  const rel = decodeURIComponent(p === '/' ? '/index.html' : p);
  const file = path.resolve(webRoot, '.' + rel);
  if (!file.startsWith(webRoot)) return err(res, 403, 'outside the document root', 'forbidden');
  fs.readFile(file, (e, data) => {
    if (e) return err(res, 404, `no file ${rel}`, 'not_found');
    send(res, 200, data, mime[path.extname(file)] || 'application/octet-stream');
  });
});

// ---- WebSocket /ws/live on its own port ----------------------------------------------------------
const wsClients = new Set();
const frame = (text) => {
  const payload = Buffer.from(text);
  const n = payload.length;
  const head = n < 126 ? Buffer.from([0x81, n]) : n < 65536 ? Buffer.from([0x81, 126, n >> 8, n & 255]) : Buffer.alloc(10);
  if (n >= 65536) { head[0] = 0x81; head[1] = 127; head.writeBigUInt64BE(BigInt(n), 2); }
  return Buffer.concat([head, payload]);
};
const wsServer = http.createServer((req, res) => err(res, 426, 'WebSocket upgrade expected', 'upgrade_required'));
wsServer.on('upgrade', (req, socket) => {
  const u = new URL(req.url, 'http://x');
  const reject = (code, text) => { socket.end(`HTTP/1.1 ${code} ${text}\r\nContent-Length: 0\r\n\r\n`); };
  if (u.pathname !== '/ws/live') return reject(404, 'Not Found');
  if (token && u.searchParams.get('token') !== token && cookieToken(req) !== token) return reject(401, 'Unauthorized');
  if (Date.now() < wsDropUntil) return reject(503, 'Service Unavailable');
  const key = req.headers['sec-websocket-key'];
  const accept = crypto.createHash('sha1').update(key + '258EAFA5-E914-47DA-95CA-C5AB0DC85B11').digest('base64');
  socket.write(`HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: ${accept}\r\n\r\n`);
  socket.setNoDelay(true);
  wsClients.add(socket);
  socket.on('data', (buf) => { if ((buf[0] & 0x0f) === 0x8) socket.end(Buffer.from([0x88, 0])); });  // close
  socket.on('close', () => wsClients.delete(socket));
  socket.on('error', () => wsClients.delete(socket));
  socket.write(frame(JSON.stringify({ type: 'snapshot', fixes: [...latest.values()] })));
});

setInterval(() => {
  step(Date.now() / 1000);
  const msg = frame(JSON.stringify({ type: 'fixes', fixes: pending.splice(0) }));
  const events = zoneEvents.splice(0).map((e) => frame(JSON.stringify(e)));
  for (const c of wsClients) { c.write(msg); for (const e of events) c.write(e); }
}, 100);
setInterval(() => { for (const c of wsClients) c.write(frame('{"type":"ping"}')); }, 30000);

server.listen(httpPortArg, '127.0.0.1', () => {
  wsServer.listen(wsPortArg, '127.0.0.1', () => {
    console.log(`http port ${server.address().port}`);
    console.log(`ws port ${wsServer.address().port}`);
  });
});
const stop = () => { for (const c of wsClients) c.destroy(); process.exit(0); };
process.on('SIGTERM', stop);
process.on('SIGINT', stop);
