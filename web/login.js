// The page's login (issue #19): shown when the server answers 401 to the page's first read. The token typed here
// is POSTed to api/v1/login, which answers with an HttpOnly, SameSite=Strict cookie; the page then reloads without
// ?token= in its URL (browser history, proxy logs), and the cookie rides on every read and on /ws/live. A token in
// the URL (?token=) still works as before.
const JSON_POST = { method: 'POST', headers: { 'Content-Type': 'application/json' } };

export function showLogin(message) {
  if (document.getElementById('login')) return;
  const form = document.createElement('form');
  form.id = 'login';
  form.setAttribute('aria-label', 'Sign in');
  Object.assign(form.style, {
    position: 'fixed', top: '30%', left: '50%', transform: 'translateX(-50%)', zIndex: 2000, padding: '16px 20px',
    background: '#fff', color: '#222', borderRadius: '8px', boxShadow: '0 4px 24px rgba(0,0,0,.35)', minWidth: '280px',
  });
  form.innerHTML = '<h2 style="margin:0 0 8px;font-size:16px">Sign in</h2><p id="login-why" style="margin:0 0 8px"></p>'
    + '<label>Read token <input id="login-token" type="password" autocomplete="current-password" required></label> '
    + '<button id="login-submit" type="submit">Sign in</button><p id="login-error" role="alert" style="color:#b00"></p>';
  form.querySelector('#login-why').textContent = message || 'This server needs its read token.';
  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    const error = form.querySelector('#login-error');
    error.textContent = '';
    let r;
    try {
      r = await fetch('api/v1/login', { ...JSON_POST, body: JSON.stringify({ token: form.querySelector('#login-token').value }) });
    } catch (e) { error.textContent = String(e); return; }
    if (r.ok) {
      const url = new URL(location.href);
      url.searchParams.delete('token');
      location.replace(url.href);
      return;
    }
    let why = `${r.status} ${r.statusText}`;
    try { why = (await r.json()).error || why; } catch { /* not JSON */ }
    error.textContent = why;
  });
  document.body.appendChild(form);
  form.querySelector('#login-token').focus();
}

// Clears the login cookie and reloads (the form comes back if reads need the token).
export async function logout() {
  await fetch('api/v1/logout', { ...JSON_POST, body: '{}' });
  location.reload();
}
