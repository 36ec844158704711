// The REST client: every read of the page goes through api(), which sends the read token (?token= on the
// page's URL) as a Bearer header and turns a failed answer into an ApiError carrying the HTTP status.
export const params = new URLSearchParams(location.search);
export const token = params.get('token') || '';

export class ApiError extends Error {
  constructor(message, status) { super(message); this.status = status; }
}

// The read token as request headers, for the few reads that are not JSON (exports) and go past api().
export const authHeaders = () => (token ? { Authorization: `Bearer ${token}` } : {});

// `body` (a string of JSON): POSTed instead of a GET (reads that take a document, e.g. a candidate site).
export async function api(path, { timeoutMs = 0, body = null } = {}) {
  const headers = authHeaders();
  if (body != null) headers['Content-Type'] = 'application/json';
  const ctl = timeoutMs ? new AbortController() : null;
  const timer = ctl ? setTimeout(() => ctl.abort(), timeoutMs) : null;
  let r;
  const init = { headers, cache: 'no-store', signal: ctl?.signal, ...(body != null ? { method: 'POST', body } : {}) };
  try { r = await fetch(path, init); } finally { clearTimeout(timer); }
  if (!r.ok) {
    let why = `${r.status} ${r.statusText}`;
    try { const j = await r.json(); if (j.error) why = `${r.status}: ${j.error}`; } catch { /* not JSON */ }
    throw new ApiError(`${path}: ${why}`, r.status);
  }
  return r.json();
}
