// Pure text formatting of the page's figures (no DOM, no Leaflet), so node can test it.
export const fmt = (v, d = 2) => (v == null || !Number.isFinite(v) ? '–' : v.toFixed(d));
export const cm = (m) => (m == null || !Number.isFinite(m) ? '–' : (m * 100).toFixed(1));
export const pct = (p) => (p == null || !Number.isFinite(p) ? '–' : `${(p * 100).toFixed(0)} %`);
export const clock = (t) => (t == null ? '–' : new Date(t * 1000).toLocaleTimeString([], { hour12: false }));
export const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));
// An age in seconds as the page shows it: "0.4 s", "12 s", "3 min".
export function age(s) {
  if (s == null || !Number.isFinite(s)) return '–';
  s = Math.max(0, s);
  if (s < 10) return `${s.toFixed(1)} s`;
  if (s < 120) return `${s.toFixed(0)} s`;
  return `${(s / 60).toFixed(0)} min`;
}
