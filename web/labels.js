// Label decluttering (issue #20.8): of labels whose boxes overlap, the higher-priority one stays. Greedy
// by priority, then by the order given. Pure, tested in tests/web/labels_test.mjs.
// boxes: [{x, y, w, h, prio}] in screen pixels -> a boolean per box, true = show.
export function declutter(boxes, margin = 1) {
  const idx = boxes.map((_, i) => i).sort((a, b) => (boxes[b].prio - boxes[a].prio) || a - b);
  const shown = new Array(boxes.length).fill(false), kept = [];
  for (const i of idx) {
    const b = boxes[i];
    if (!(b.w > 0 && b.h > 0)) continue;
    const hit = kept.some((k) => b.x < k.x + k.w + margin && k.x < b.x + b.w + margin && b.y < k.y + k.h + margin && k.y < b.y + b.h + margin);
    if (!hit) { shown[i] = true; kept.push(b); }
  }
  return shown;
}
export function overlaps(a, b) { return a.x < b.x + b.w && b.x < a.x + a.w && a.y < b.y + b.h && b.y < a.y + a.h; }
