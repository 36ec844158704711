// The REST client: every read of the page goes through api(), which sends the read token (?token= on the
// page's URL) as a Bearer header and turns a failed answer into an ApiError carrying the HTTP status.
export const params = new URLSearchParams(location.search);
export const token = params.get('token') || '';

export class ApiError extends Error {
  constructor(message, status) { super(message); this.status = status; }
}

// The read token as request headers, for the few reads that are not JSON (exports) and go past api().
export const authHeaders = () => (token ? { Authorization: `Bearer ${token}` } : {});

export async function api(path, { timeoutMs = 0 } = {}) {
  const headers = authHeaders();
  const ctl = timeoutMs ? new AbortController() : null;
  const timer = ctl ? setTimeout(() => ctl.abort(), timeoutMs) : null;
  let r;
  try { r = await fetch(path, { headers, cache: 'no-store', signal: ctl?.signal }); } finally { clearTimeout(timer); }
  if (!r.ok) {
    let why = `${r.status} ${r.statusText}`;
    try { const j = await r.json(); if (j.error) why = `${r.status}: ${j.error}`; } catch { /* not JSON */ }
    throw new ApiError(`${path}: ${why}`, r.status);
  }
  return r.json();
}
