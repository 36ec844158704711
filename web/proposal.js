// A planner's proposal against the running site (pure, tested under node: tests/web/proposal_test.mjs):
// which anchors it adds, moves or removes, and the predicted accuracy before and after from the
// server's two grids (GET and POST /api/v1/accuracy/grid, docs/api-extensions.md).

// Anchors of `proposed` that `current` lacks (added), has elsewhere (moved, by more than 1 mm) or that
// `proposed` lacks (removed). Each site is the site file's JSON ({anchors: [{id, pos}]}).
export function anchorChanges(current, proposed) {
  const before = new Map((current.anchors || []).map((a) => [a.id, a.pos]));
  const after = new Map((proposed.anchors || []).map((a) => [a.id, a.pos]));
  const added = [], moved = [], removed = [];
  for (const [id, pos] of after) {
    const old = before.get(id);
    if (!old) { added.push({ id, pos }); continue; }
    const d = Math.hypot(pos[0] - old[0], pos[1] - old[1], (pos[2] || 0) - (old[2] || 0));
    if (d > 1e-3) moved.push({ id, pos, from: old, by: d });
  }
  for (const id of before.keys()) if (!after.has(id)) removed.push(id);
  return { added, moved, removed };
}

// The heatmap note's figures: mean CEP95 over the covered cells before and after, and the covered share.
export function compareGrids(before, after) {
  const share = (g) => (g.cells ? g.covered / g.cells : 0);
  return {
    before: before.mean_cep95, after: after.mean_cep95,
    change: before.mean_cep95 > 0 ? after.mean_cep95 / before.mean_cep95 - 1 : 0,
    coveredBefore: share(before), coveredAfter: share(after),
  };
}

// A file's text as a site: the parsed object, or an error naming what is wrong (the server checks the
// rest and names the field).
export function parseSiteText(text) {
  let site;
  try { site = JSON.parse(text); } catch (e) { return { error: `not JSON: ${e.message}` }; }
  if (!site || typeof site !== 'object' || Array.isArray(site)) return { error: 'not a site file (expected a JSON object)' };
  if (!Array.isArray(site.anchors)) return { error: 'not a site file (no anchors)' };
  return { site };
}

// The POST grid's per-zone figures (its `zones`: [{id, name, before: {cep95, covered, cells} | null,
// after}]) as the overlay lists them: each zone's predicted CEP95 before and after and the change,
// worst after first (the zones a proposal leaves worst are the ones to look at). [] without any.
export function zoneComparison(zones) {
  const out = (zones || []).map((z) => {
    const before = z.before && z.before.covered > 0 ? z.before.cep95 : null;
    const after = z.after && z.after.covered > 0 ? z.after.cep95 : null;
    return { id: z.id, name: z.name || '', before, after,
      change: before != null && after != null && before > 0 ? after / before - 1 : null };
  });
  return out.sort((a, b) => (b.after ?? Infinity) - (a.after ?? Infinity) || (a.id < b.id ? -1 : 1));
}
