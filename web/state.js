// The page's one mutable state, shared by the modules, and its fixed settings. window.rtls points at it
// for debugging from the console and for the browser tests.
export const TRAIL_SECONDS = 20;
export const TRAIL_MAX_POINTS = 120;
export const STALE_SECONDS = 10;            // a moving tag without a fix for this long is drawn faded
export const FEED_SILENCE_MS = 45000;       // the server pings every 30 s; silence past this means a dead link
export const ZONE_REFRESH_MS = 5000;
export const TRACK_PAGE = 2000;
export const TRACK_MAX_PAGES = 100;

export const state = {
  site: null, config: null, kinds: new Map(), tags: new Map(), zones: [], zoneColor: new Map(),
  selected: null, selectedInfo: null, history: null, play: { on: false, t: 0, last: 0 },
  dirty: new Set(), fixTimes: [], zoneFixTimes: new Map(), feed: 'connecting', ws: null, attempt: 0,
  highlight: null, selectionDirty: false,
  // liveness (liveness.js): receive times (performance.now()) of the last message, fix and health answer
  lastMsgMs: null, lastFixRx: null, lastProbeMs: null, counts: { live: 0, silent: 0 },
  hiddenKinds: new Set(), follow: false,
  zoneSeen: new Map(), anchorRejects: [], anchorFixes: [], anchorHealth: null, anchorMarkers: new Map(),
  heat: null, proposal: null,  // heatmap.js: the current prediction and a planner proposal's
};
window.rtls = state;

export const $ = (id) => document.getElementById(id);
export const ZONE_PALETTE = ['#3ea6ff', '#3ecf8e', '#f2b53a', '#c77dff', '#ff7a90', '#2fd4c0', '#ffa552', '#9fb4ff'];
export const MOVING = new Set(['agv', 'person', 'unknown']);
