// Colours the page uses, chosen to survive colour blindness (issue #20.9): the kinds from Okabe and Ito's
// palette, each with its own marker shape as well; good / bad with a text mark beside the colour; the
// heatmap on viridis (lightness rises monotonically, so it reads under any colour vision). The checks
// (contrast, deuteranopia) are pure and tested in tests/web/palette_test.mjs and in the browser test.
export const KIND_COLOR = {
  agv: '#E69F00',        // orange, square
  person: '#F2F2F2',     // white, circle
  item: '#56B4E9',       // sky blue, small square
  reference: '#00C08B',  // bluish green, diamond
  unknown: '#6E6E6E',    // dark grey, circle with a ring
};
export const ANCHOR_COLOR = { ok: '#F0E442', suspect: '#D55E00', silent: '#8593a6', unknown: '#F0E442' };
export const STATUS = { ok: '#56B4E9', marginal: '#F0E442', bad: '#FF8A3D' };

export function hexRgb(hex) {
  const h = hex.replace('#', '');
  const v = h.length === 3 ? h.split('').map((c) => c + c).join('') : h;
  return [0, 2, 4].map((i) => parseInt(v.slice(i, i + 2), 16));
}
const lin = (c) => { c /= 255; return c <= 0.04045 ? c / 12.92 : ((c + 0.055) / 1.055) ** 2.4; };
const gam = (c) => { c = Math.min(1, Math.max(0, c)); return 255 * (c <= 0.0031308 ? 12.92 * c : 1.055 * c ** (1 / 2.4) - 0.055); };

// WCAG 2 relative luminance and contrast ratio ((L1 + 0.05) / (L2 + 0.05), 1 .. 21).
export function luminance(rgb) { const [r, g, b] = rgb.map(lin); return 0.2126 * r + 0.7152 * g + 0.0722 * b; }
export function contrast(a, b) {
  const la = luminance(a), lb = luminance(b);
  return (Math.max(la, lb) + 0.05) / (Math.min(la, lb) + 0.05);
}

// Deuteranopia, severity 1, after Machado, Oliveira and Fernandes (2009), on linear RGB.
const DEUTAN = [[0.367322, 0.860646, -0.227968], [0.280085, 0.672501, 0.047413], [-0.011820, 0.042940, 0.968881]];
export function deuteranopia(rgb) {
  const l = rgb.map(lin);
  return DEUTAN.map((row) => gam(row[0] * l[0] + row[1] * l[1] + row[2] * l[2]));
}

// CIELAB (D65) and the CIE76 difference: about 2.3 is just noticeable; markers want well over 20.
export function lab(rgb) {
  const [r, g, b] = rgb.map(lin);
  const X = (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047, Y = 0.2126 * r + 0.7152 * g + 0.0722 * b, Z = (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883;
  const f = (t) => (t > 216 / 24389 ? Math.cbrt(t) : (24389 / 27 * t + 16) / 116);
  return [116 * f(Y) - 16, 500 * (f(X) - f(Y)), 200 * (f(Y) - f(Z))];
}
export function deltaE(a, b) { const p = lab(a), q = lab(b); return Math.hypot(p[0] - q[0], p[1] - q[1], p[2] - q[2]); }

// Viridis (matplotlib's, 9 stops): f in [0, 1] -> [r, g, b].
const VIRIDIS = [[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141], [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]];
export function viridis(f) {
  f = Math.min(1, Math.max(0, Number.isFinite(f) ? f : 0)) * (VIRIDIS.length - 1);
  const i = Math.min(VIRIDIS.length - 2, Math.floor(f)), u = f - i;
  return VIRIDIS[i].map((c, k) => Math.round(c + u * (VIRIDIS[i + 1][k] - c)));
}
export const HEAT_MAX = 0.15;  // m: the heatmap's top colour (and above)
// Heatmap colour of a predicted RMSE (m): viridis 0 .. HEAT_MAX (dark = good, bright yellow = bad); no
// bound (null: fewer anchors than a fix needs) is drawn in a neutral dark grey, named in the legend.
export function heatRgb(v) { return v == null || !Number.isFinite(v) ? [40, 40, 40] : viridis(v / HEAT_MAX); }
export const rgbCss = (c) => `rgb(${c.map((v) => Math.round(v)).join(',')})`;
