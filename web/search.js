// Search that forgives case, spaces, separators and leading zeros: "AGV 3", "agv3" and "Agv-003" all find
// agv-03 (issue #20.6). Pure, tested in tests/web/search_test.mjs.

// Lower case, separators (space - _ . : /) removed, leading zeros of every number dropped ("0" stays).
export function normalize(s) {
  return String(s).toLowerCase().replace(/[\s\-_.:/]+/g, '').replace(/(^|[^0-9])0+(?=[0-9])/g, '$1');
}

// items: [{type: 'tag'|'item'|'shelf'|'zone'|'anchor', id, name?}]. Best first: exact match of id or name
// (after normalize), then prefix, then substring; ties by type order and id. At most `limit`.
export function search(items, query, limit = 8) {
  const q = normalize(query);
  if (!q) return [];
  const order = { tag: 0, item: 0, zone: 1, shelf: 2, anchor: 3 };
  const scored = [];
  for (const it of items) {
    let best = Infinity;
    for (const text of [it.id, it.name]) {
      if (!text) continue;
      const n = normalize(text);
      const s = n === q ? 0 : n.startsWith(q) ? 1 : n.includes(q) ? 2 : Infinity;
      best = Math.min(best, s);
    }
    if (best < Infinity) scored.push([best, order[it.type] ?? 9, it]);
  }
  scored.sort((a, b) => a[0] - b[0] || a[1] - b[1] || (a[2].id < b[2].id ? -1 : a[2].id > b[2].id ? 1 : 0));
  return scored.slice(0, limit).map((s) => s[2]);
}
