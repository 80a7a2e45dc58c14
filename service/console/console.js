// The operator console: one ES module, no build step. It talks to the API only (the same routes as any client),
// draws the world in one SVG whose user units are the map's cells (y flipped: the SVG's y grows down, the map's
// north is up), and keeps what it shows in `state` (window.consoleState), which the browser test reads.

const $ = (id) => document.getElementById(id);
const NS = "http://www.w3.org/2000/svg";
const KEY = "drp-api-key";
const LAST_WORLD = "drp-console-world"; // the world used last: the console opens on it
// each layer toggle and the map groups it shows or hides
const LAYERS = {
  terrain: ["terrain"], risk: ["heat"], obstacles: ["obstacles"], zones: ["zones"], cameras: ["cameras"],
  hideouts: ["world-hideouts"], candidates: ["candidates", "before"], trails: ["episode"],
};
// the service's heat colour map (OpenCV's inferno), 0 at the bottom of the bar
const INFERNO = ["#000004", "#1f0c48", "#550f6d", "#88226a", "#ba3655", "#e35933", "#f98e09", "#f6d746", "#fcffa4"];

const state = {
  ready: false, domain: null, world: null, costmap: null, etag: null, zones: [], selected: null,
  start: null, hideouts: [], plan: null, before: null, score: null, episode: null, trails: null,
  evaluation: null, replay: null, undo: [], layers: Object.fromEntries(Object.keys(LAYERS).map((k) => [k, true])),
  conflicts: 0, lastError: null,
};
window.consoleState = state;

const svg = $("map");
let width = 1, height = 1, view = { x: 0, y: 0, w: 1, h: 1 };

// ------------------------------------------------------------------ the API
function status(text, error = false) {
  const el = $("status");
  el.textContent = text;
  el.classList.toggle("error", error);
  if (error) state.lastError = text;
}

async function api(method, path, body, headers = {}) {
  const h = { ...headers };
  if (body !== undefined) h["Content-Type"] = "application/json";
  const key = sessionStorage.getItem(KEY);
  if (key) h["X-API-Key"] = key;
  const r = await fetch(path, { method, headers: h, body: body === undefined ? undefined : JSON.stringify(body) });
  const type = r.headers.get("content-type") || "";
  let data = null;
  if (type.includes("json")) {
    const text = await r.text();
    data = JSON.parse(text);
    // a seed read as a JavaScript number is rounded past 2^53: keep the digits as sent, to show them
    const seed = text.match(/^\{(?:[^{}]|\{[^{}]*\})*?"seed":(\d+)/);
    if (seed && data && typeof data === "object") data.seed_text = seed[1];
  }
  return { status: r.status, ok: r.ok, data, etag: r.headers.get("etag"), location: r.headers.get("location") };
}

function explain(r) {
  const e = r.data && r.data.error;
  return e ? `${r.status} ${e.code}: ${e.message}` : `HTTP ${r.status}`;
}

// ------------------------------------------------------------------ drawing helpers
const sx = (x) => x;
const sy = (y) => height - y;

function el(name, attrs, parent) {
  const node = document.createElementNS(NS, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (parent) parent.appendChild(node);
  return node;
}

// the same for the panel's HTML (el makes SVG elements, which a list would not render)
function html(name, attrs, parent) {
  const node = document.createElement(name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (parent) parent.appendChild(node);
  return node;
}

function clear(id) {
  const g = $(id);
  while (g.firstChild) g.removeChild(g.firstChild);
  return g;
}

function points(path) {
  return path.map(([x, y]) => `${sx(x)},${sy(y)}`).join(" ");
}

function mark() {
  return Math.max(width, height) / 180; // marker size in cells, about 5 px on a fitted map
}

function setView(v) {
  view = v;
  svg.setAttribute("viewBox", `${v.x} ${v.y} ${v.w} ${v.h}`);
  drawScale();
}

// A bar of a round length in metres, about 100 px long, under the map's current zoom
function drawScale() {
  if (!state.world || !svg.clientWidth) return;
  const cellsPerPx = Math.max(view.w / svg.clientWidth, view.h / svg.clientHeight); // the viewBox is fitted
  const metresPerPx = cellsPerPx * state.world.cell_size_m;
  const want = metresPerPx * 100;
  const power = 10 ** Math.floor(Math.log10(want));
  const metres = [1, 2, 5, 10].map((k) => k * power).filter((m) => m <= want * 1.5).pop() || power;
  $("scale-bar").style.width = `${Math.round(metres / metresPerPx)}px`;
  const cells = metres / state.world.cell_size_m;
  $("scale-label").textContent = `${metres >= 1000 ? `${metres / 1000} km` : `${metres} m`} `
    + `(${cells >= 10 ? cells.toFixed(0) : cells.toFixed(1)} cells)`;
  state.scale = { metres, px: Math.round(metres / metresPerPx) };
}

function readout(p) {
  const m = state.world ? state.world.cell_size_m : 1;
  const km = (v) => (v * m >= 1000 ? `${((v * m) / 1000).toFixed(2)} km` : `${(v * m).toFixed(0)} m`);
  return `x ${p[0].toFixed(0)}, y ${p[1].toFixed(0)} cells · ${km(p[0])} east, ${km(p[1])} north`;
}

function worldPoint(ev) {
  const pt = svg.createSVGPoint();
  pt.x = ev.clientX;
  pt.y = ev.clientY;
  const p = pt.matrixTransform(svg.getScreenCTM().inverse());
  return [p.x, height - p.y];
}

// ------------------------------------------------------------------ the world
async function loadDomains() {
  const r = await api("GET", "/v1/domains");
  if (!r.ok) return status(`could not list the worlds: ${explain(r)}`, true);
  const select = $("domain");
  select.innerHTML = "";
  for (const d of r.data) select.add(new Option(`${d.name} (${d.extent.width} x ${d.extent.height})`, d.name));
  state.worlds = Object.fromEntries(r.data.map((d) => [d.name, d]));
  // the URL's world, else the one used last here, else a paper world, else the first
  const wanted = [new URLSearchParams(location.search).get("domain"), localStorage.getItem(LAST_WORLD),
    "prisoner_escape"].find((n) => n && state.worlds[n]);
  if (wanted) select.value = wanted;
  await selectDomain(select.value);
}

async function selectDomain(name) {
  const world = state.worlds[name];
  forgetWorld();
  state.domain = name;
  state.world = world;
  localStorage.setItem(LAST_WORLD, name);
  width = world.extent.width;
  height = world.extent.height;
  setView({ x: 0, y: 0, w: width, h: height });
  for (const id of ["terrain", "heat"]) {
    const img = $(id);
    img.setAttribute("x", 0);
    img.setAttribute("y", 0);
    img.setAttribute("width", width);
    img.setAttribute("height", height);
  }
  // hidden until the new world's terrain has loaded: never the old one stretched under the new overlays
  const terrain = $("terrain");
  terrain.style.visibility = "hidden";
  terrain.onload = () => { terrain.style.visibility = ""; };
  terrain.setAttribute("href", `/v1/domains/${name}/map.png?size=1600`);
  drawWorld();
  await loadCostmaps(`${name}-default`);
}

// Everything that belonged to the world being left: its plan, zones, episodes, replays, evaluation and undo
function forgetWorld() {
  stopWatching();
  stopPlaying();
  clearPlan();
  state.ready = false;
  state.costmap = null;
  state.etag = null;
  state.zones = [];
  state.selected = null;
  state.undo = [];
  state.episode = null;
  state.trails = null;
  state.replay = null;
  polygon = [];
  drag = null;
  for (const id of ["zones", "draft", "episode", "obstacles", "cameras", "world-hideouts"]) clear(id);
  $("heat").removeAttribute("href");
  for (const id of ["episode-list", "trail-list", "eval-episode-list"]) $(id).innerHTML = "";
  $("trails-file").value = "";
  $("watch").disabled = true;
  $("zone-id").textContent = "new";
  $("zone-save").disabled = true;
  $("zone-delete").disabled = true;
  $("replay-step").disabled = true;
  $("replay-step").value = 0;
  $("replay-label").textContent = "";
  $("play").disabled = true;
  $("undo").disabled = true;
}

function drawWorld() {
  const g = clear("obstacles");
  const w = state.world;
  for (const d of w.obstacles.circles) {
    el("circle", { cx: sx(d.center[0]), cy: sy(d.center[1]), r: d.radius, class: "obstacle" }, g);
  }
  for (const poly of w.obstacles.polygons) el("polygon", { points: points(poly), class: "obstacle" }, g);
  // a mountain: movers slide around it (Prisoner's); a raster of land (Narco's) is the terrain's to draw
  for (const d of w.obstacles.deflecting_circles || []) {
    el("circle", { cx: sx(d.center[0]), cy: sy(d.center[1]), r: d.radius, class: "obstacle mountain" }, g);
  }
  const s = mark();
  const cams = clear("cameras");
  for (const c of w.cameras) {
    el("rect", { x: sx(c.position[0]) - s / 2, y: sy(c.position[1]) - s / 2, width: s, height: s,
      class: c.known ? "camera known" : "camera" }, cams);
  }
  const hide = clear("world-hideouts");
  for (const [kind, list] of [["known", w.hideouts.known], ["unknown", w.hideouts.unknown]]) {
    for (const h of list) {
      el("circle", { cx: sx(h[0]), cy: sy(h[1]), r: w.hideouts.reach_radius, class: `world-hideout ${kind}` },
        hide);
    }
  }
}

function showLayers() {
  for (const [name, ids] of Object.entries(LAYERS)) {
    for (const id of ids) $(id).style.display = state.layers[name] ? "" : "none";
  }
}

// ------------------------------------------------------------------ costmaps and zones
async function loadCostmaps(choose) {
  const r = await api("GET", "/v1/costmaps");
  if (!r.ok) return status(`could not list the costmaps: ${explain(r)}`, true);
  const select = $("costmap");
  select.innerHTML = "";
  for (const c of r.data.filter((c) => c.domain === state.domain)) {
    select.add(new Option(`${c.id}${c.default ? " (default)" : ""}`, c.id));
  }
  select.value = choose;
  await loadCostmap(select.value);
}

async function loadCostmap(id) {
  if (state.costmap && state.costmap.id !== id) {
    state.undo = [];
    $("undo").disabled = true;
  }
  const r = await api("GET", `/v1/costmaps/${encodeURIComponent(id)}`);
  if (!r.ok) return status(`could not read costmap ${id}: ${explain(r)}`, true);
  showCostmap(r.data);
}

function showCostmap(info) {
  state.costmap = info;
  state.etag = info.etag;
  state.zones = info.zones.filter((z) => z.active);
  $("heat").setAttribute("href", `/v1/costmaps/${encodeURIComponent(info.id)}/heat.png?v=${info.version}`);
  if (state.selected && !state.zones.some((z) => z.id === state.selected)) selectZone(null);
  drawZones();
  status(`${info.id}: version ${info.version}, ${state.zones.length} live zones`);
  state.ready = true;
}

function drawZones(moving = null) {
  const g = clear("zones");
  for (const z0 of state.zones) {
    const z = moving && moving.id === z0.id ? moving : z0;
    const cls = `zone${z.impassable ? " impassable" : ""}${z.id === state.selected ? " selected" : ""}`;
    const shape = z.shape === "circle"
      ? el("circle", { cx: sx(z.center[0]), cy: sy(z.center[1]), r: z.radius, class: cls }, g)
      : el("polygon", { points: points(z.points), class: cls }, g);
    shape.dataset.zone = z.id;
    const [lx, ly] = z.shape === "circle" ? z.center
      : [z.points.reduce((a, p) => a + p[0], 0) / z.points.length, z.points.reduce((a, p) => a + p[1], 0)
         / z.points.length];
    const text = el("text", { x: sx(lx), y: sy(ly), class: "zone-label", "font-size": mark() * 2.6 }, g);
    text.textContent = `${z.label || z.id} (${z.impassable ? "impassable" : `cost ${z.cost}`})`;
  }
}

function zoneIn(z) {
  // what PUT .../zones takes back: the stored zone without the server's own `active` and `etag`
  const { active, etag, ...rest } = z; // eslint-disable-line no-unused-vars
  return rest;
}

function formZone() {
  const expires = $("zone-expires").value;
  return {
    cost: Number($("zone-cost").value), impassable: $("zone-impassable").checked,
    label: $("zone-label").value || null, expires_at: expires ? new Date(expires).toISOString() : null,
  };
}

function selectZone(id) {
  state.selected = id;
  const z = state.zones.find((q) => q.id === id);
  $("zone-id").textContent = z ? z.id : "new";
  $("zone-save").disabled = !z;
  $("zone-delete").disabled = !z;
  if (z) {
    $("zone-cost").value = z.cost;
    $("zone-impassable").checked = z.impassable;
    $("zone-label").value = z.label || "";
    $("zone-expires").value = z.expires_at ? z.expires_at.slice(0, 16) : "";
  }
  drawZones();
}

// A change of the zones, sent with If-Match. `build` makes the request from the zones it applies to; on a 412
// (someone else changed the costmap first) the console shows the new state and asks before applying the change
// to it.
async function writeZones(describe, build, undoing = false) {
  let request = build(state.zones);
  for (let attempt = 0; attempt < 2; attempt++) {
    const previous = state.zones.map(zoneIn); // what undo puts back
    // a zone's delete is matched against the zone's own ETag, every other change against the costmap's
    const r = await api(request.method, request.path, request.body, { "If-Match": request.ifMatch || state.etag });
    if (r.ok) {
      if (!undoing) state.undo.push({ zones: previous, describe, costmap: state.costmap.id });
      showCostmap(r.data);
      $("undo").disabled = !state.undo.length;
      return r.data;
    }
    if (r.status !== 412 || attempt > 0) return status(`${describe} failed: ${explain(r)}`, true);
    state.conflicts += 1;
    await loadCostmap(state.costmap.id);
    const apply = await ask(`Someone else changed ${state.costmap.id} first: it is now version `
      + `${state.costmap.version}, with ${state.zones.length} live zones (shown on the map). Apply your change `
      + `(${describe}) to this version?`);
    if (!apply) return status(`${describe}: not applied; showing version ${state.costmap.version}`);
    request = build(state.zones);
  }
  return null;
}

// Put the zones back as they were before the last edit made here (as a new version: If-Match applies)
async function undo() {
  const last = state.undo.pop();
  if (!last || !state.costmap || last.costmap !== state.costmap.id) {
    state.undo = [];
    $("undo").disabled = true;
    return;
  }
  const done = await writeZones(`undo: ${last.describe}`,
    () => ({ method: "PUT", path: zonesPath(), body: { zones: last.zones } }), true);
  if (!done) state.undo.push(last);
  else status(`undone: ${last.describe} (version ${state.costmap.version})`);
  $("undo").disabled = !state.undo.length;
}

function ask(text) {
  const dialog = $("conflict");
  $("conflict-text").textContent = text;
  return new Promise((resolve) => {
    const done = (answer) => () => {
      dialog.close();
      resolve(answer);
    };
    $("conflict-apply").onclick = done(true);
    $("conflict-discard").onclick = done(false);
    dialog.showModal();
  });
}

function zonesPath() {
  return `/v1/costmaps/${encodeURIComponent(state.costmap.id)}/zones`;
}

function addZone(shape) {
  const zone = { ...shape, ...formZone() };
  return writeZones(`add a ${shape.shape}`, () => ({ method: "POST", path: zonesPath(), body: zone }));
}

function replaceZone(id, change, describe) {
  return writeZones(describe, (zones) => {
    const list = zones.map(zoneIn);
    const k = list.findIndex((z) => z.id === id);
    if (k >= 0) list[k] = { ...list[k], ...change };
    return { method: "PUT", path: zonesPath(), body: { zones: list } };
  });
}

function deleteZone(id) {
  return writeZones(`delete ${id}`, (zones) => {
    const zone = zones.find((z) => z.id === id);
    if (/^\.+$/.test(id)) {
      // a dot-only id (stored before the service refused them) is no path segment a browser sends as it is:
      // put the list back without it instead
      return { method: "PUT", path: zonesPath(), body: { zones: zones.filter((z) => z.id !== id).map(zoneIn) } };
    }
    return { method: "DELETE", path: `${zonesPath()}/${encodeURIComponent(id)}`, ifMatch: zone && zone.etag };
  });
}

function moved(z, dx, dy) {
  return z.shape === "circle" ? { center: [z.center[0] + dx, z.center[1] + dy] }
    : { points: z.points.map(([x, y]) => [x + dx, y + dy]) };
}

// ------------------------------------------------------------------ plans
function drawMarkers() {
  const g = clear("markers");
  const s = mark();
  state.hideouts.forEach((h, k) => {
    el("circle", { cx: sx(h[0]), cy: sy(h[1]), r: s * 1.6, class: "hideout" }, g);
    const t = el("text", { x: sx(h[0]) + s * 2, y: sy(h[1]) - s * 2, class: "marker-label",
      "font-size": s * 3 }, g);
    t.textContent = String(k);
  });
  if (state.start) el("circle", { cx: sx(state.start[0]), cy: sy(state.start[1]), r: s * 1.4, class: "start" }, g);
  $("plan").disabled = !(state.start && state.hideouts.length);
}

function clearPlan() {
  state.start = null;
  state.hideouts = [];
  state.plan = null;
  state.before = null;
  state.score = null;
  for (const id of ["candidates", "best", "before", "markers"]) clear(id);
  $("plan-result").innerHTML = "";
  $("plan").disabled = true;
  clearEvaluation();
}

function samePath(a, b) {
  return a && b && a.length === b.length && a.every((p, k) => p[0] === b[k][0] && p[1] === b[k][1]);
}

function drawPlan() {
  const g = clear("candidates");
  for (const c of state.plan.candidates || []) {
    el("polyline", { points: points(c.waypoints), class: c.valid ? "candidate" : "candidate invalid" }, g);
  }
  const best = clear("best");
  el("polyline", { points: points(state.plan.best.waypoints), class: "best", id: "best-path" }, best);
  const before = clear("before");
  if (state.before) el("polyline", { points: points(state.before.waypoints), class: "before" }, before);
}

async function plan() {
  const body = {
    domain: state.domain, start: state.start, hideouts: state.hideouts, costmap_id: state.costmap.id,
    num_samples: Number($("samples").value), planner: $("planner").value, return_candidates: true,
  };
  status("planning...");
  const r = await api("POST", "/v1/plan", body);
  if (!r.ok) return status(`plan failed: ${explain(r)}`, true);
  state.before = state.plan ? state.plan.best : null;
  state.plan = r.data;
  clearEvaluation();
  $("evaluate").disabled = false;
  $("play-one").disabled = false;
  drawPlan();
  const s = await api("POST", "/v1/paths/score", { domain: state.domain, costmap_id: state.costmap.id,
    waypoints: r.data.best.waypoints });
  state.score = s.ok ? s.data : null;
  showPlan();
  status(`plan ${r.data.plan_id.slice(0, 8)}: ${r.data.planner}, ${(r.data.candidates || []).length} candidates`);
}

// Who drew the candidates, in words: the classical planner answers one route per hideout, not samples
function answered(p, asked) {
  const cands = p.candidates || [];
  const routes = cands.filter((c) => c.planner === "classical").length;
  const sampled = cands.length - routes;
  const parts = [];
  if (sampled) parts.push(`${sampled} sampled by the diffusion planner`);
  if (routes) parts.push(`${routes} classical route${routes > 1 ? "s" : ""} (one per hideout)`);
  let why = `${cands.length} candidates: ${parts.join(", ")}`;
  if (p.planner === "classical" && !sampled) {
    why += `. The classical planner answered: it draws one cheapest route per hideout, so ${asked} samples `
      + `asked for give ${cands.length}`;
  }
  return why;
}

function showPlan() {
  const p = state.plan;
  const s = state.score;
  const rows = [];
  const cell = (v) => (v === null || v === undefined ? "—" : typeof v === "number" ? v.toFixed(1) : v);
  rows.push(`<p><b>${p.planner}</b>${p.reason ? `: ${p.reason}` : ""}; hideout ${p.best.hideout_index}, seed `
    + `<span id="plan-seed">${p.seed_text || p.seed}</span></p>`);
  rows.push(`<p class="answered">${answered(p, Number($("samples").value))}</p>`);
  // the expected detections and their band, where the hazard's calibration holds (null elsewhere: shown as —)
  const expected = (c) => (c.expected_detections === null || c.expected_detections === undefined ? "—"
    : `${c.expected_detections.toFixed(1)} (${c.expected_detections_interval[0].toFixed(1)}–`
      + `${c.expected_detections_interval[1].toFixed(1)})`);
  rows.push(`<p class="measure">${p.measure || ""}</p>`);
  rows.push("<table><tr><th></th><th>cost</th><th>length</th><th>expected detections</th></tr>");
  rows.push(`<tr><td>best (${p.best.planner})</td><td>${cell(p.best.cost)}</td><td>${cell(p.best.length)}</td>`
    + `<td>${expected(p.best)}</td></tr>`);
  if (state.before) {
    const same = samePath(state.before.waypoints, p.best.waypoints) ? " — the same path as the new best" : "";
    rows.push(`<tr><td>before (dashed)${same}</td><td>${cell(state.before.cost)}</td>`
      + `<td>${cell(state.before.length)}</td><td>${expected(state.before)}</td></tr>`);
  }
  rows.push("</table>");
  // the best-ranked candidates, whoever drew them, by the one objective: cost and expected detections side by side
  const ranked = (p.candidates || []).filter((c) => c.valid).slice(0, 5);
  if (ranked.length > 1) {
    rows.push('<table class="candidates"><tr><th>rank</th><th>planner</th><th>cost</th><th>expected detections</th>'
      + "</tr>");
    ranked.forEach((c, k) => rows.push(`<tr><td>${k + 1}</td><td>${c.planner}</td><td>${cell(c.cost)}</td>`
      + `<td>${expected(c)}</td></tr>`));
    rows.push("</table>");
  }
  if (s) {
    const top = Math.max(...s.segment_costs, 1e-9);
    rows.push("<table><tr><th>segment</th><th>cost</th><th></th></tr>");
    s.segment_costs.forEach((c, k) => {
      rows.push(`<tr><td>${k}→${k + 1}</td><td>${c.toFixed(1)}</td><td><span class="bar-cell" style="width:`
        + `${Math.round((80 * c) / top)}px"></span></td></tr>`);
    });
    rows.push("</table>");
    rows.push(s.zones.length ? `<p>zones crossed: ${s.zones.map((z) => `${z.zone} (${z.length.toFixed(0)} cells)`)
      .join(", ")}</p>` : "<p>crosses no zone</p>");
    if (s.expected_detections !== null) rows.push(`<p>expected detections: ${s.expected_detections.toFixed(1)}</p>`);
  }
  $("plan-result").innerHTML = rows.join("");
}

// ------------------------------------------------------------------ episodes
let watching = null;

function episodeLabel(e) {
  return `${e.episode_id.slice(0, 8)} ${e.view}, ${e.steps} steps${e.finished ? ", finished" : ""}`;
}

async function listEpisodes() {
  const r = await api("GET", `/v1/episodes?domain=${encodeURIComponent(state.domain)}&limit=50`);
  if (!r.ok) return status(`could not list the episodes: ${explain(r)}`, true);
  const list = $("episode-list");
  const chosen = list.value;
  list.innerHTML = "";
  for (const e of r.data.items) list.add(new Option(episodeLabel(e), e.episode_id));
  if (chosen) list.value = chosen;
  $("watch").disabled = !r.data.items.length;
}

function drawTrail(waypoints, positions, pursuers = [], radii = [], detections = []) {
  const g = clear("episode");
  if (waypoints) el("polyline", { points: points(waypoints), class: "episode-path" }, g);
  if (positions.length) {
    el("polyline", { points: points(positions), class: "trail", id: "trail" }, g);
  }
  const s = mark();
  pursuers.forEach(([x, y], u) => {
    if (radii[u] > 0) el("circle", { cx: sx(x), cy: sy(y), r: radii[u], class: "radius" }, g);
    el("circle", { cx: sx(x), cy: sy(y), r: s * 1.2, class: "pursuer" }, g);
  });
  if (positions.length) {
    const [x, y] = positions[positions.length - 1];
    el("circle", { cx: sx(x), cy: sy(y), r: s * 1.3, class: "evader" }, g);
  }
  const c = s * 1.8; // the detections last, over the evader that stands on the latest one
  for (const [x, y] of detections) {
    el("path", { d: `M${sx(x) - c} ${sy(y) - c} L${sx(x) + c} ${sy(y) + c} M${sx(x) + c} ${sy(y) - c} `
      + `L${sx(x) - c} ${sy(y) + c}`, class: "detection" }, g);
  }
}

async function watch(id) {
  stopWatching();
  stopPlaying();
  const seen = [];
  const poll = async () => {
    const r = await api("GET", `/v1/episodes/${id}/trail?after=${seen.length - 1}`);
    if (!r.ok) {
      stopWatching();
      return status(`episode ${id.slice(0, 8)}: ${explain(r)}`, true);
    }
    seen.push(...r.data.positions);
    state.episode = { id, steps: r.data.episode.steps, positions: seen, finished: r.data.episode.finished };
    drawTrail(r.data.episode.waypoints, seen);
    // the list says what the episode is now, not what it was when listed
    const option = [...$("episode-list").options].find((o) => o.value === id);
    if (option) option.textContent = episodeLabel(r.data.episode);
    status(`episode ${id.slice(0, 8)}: ${r.data.episode.steps} steps${r.data.episode.finished ? ", finished" : ""}`);
    if (r.data.episode.finished) stopWatching();
  };
  await poll();
  if (state.episode && !state.episode.finished) watching = setInterval(poll, 500);
  $("stop-watch").disabled = !watching;
}

function stopWatching() {
  if (watching) clearInterval(watching);
  watching = null;
  $("stop-watch").disabled = true;
}

function loadTrails(text) {
  const data = JSON.parse(text);
  if (data.domain !== state.domain) {
    return status(`these trails are of ${data.domain}; choose that world first`, true);
  }
  state.trails = data;
  const list = $("trail-list");
  list.innerHTML = "";
  for (const [method, eps] of Object.entries(data.episodes)) {
    eps.forEach((e, k) => list.add(new Option(`${method}, seed ${e.seed}`, `${method}/${k}`)));
  }
  replayTrail();
}

function replayTrail() {
  const [method, k] = $("trail-list").value.split("/");
  const e = state.trails.episodes[method][Number(k)];
  startReplay({ source: "trails", seed: e.seed, ...e }, e.evader.length - 1);
}

// ------------------------------------------------------------------ the player: one replay, step by step
let playing = null;

function startReplay(trail, step = 0) {
  stopWatching();
  stopPlaying();
  state.replay = { trail, step: 0 };
  const slider = $("replay-step");
  slider.max = trail.evader.length - 1;
  slider.disabled = false;
  $("play").disabled = false;
  showStep(step);
}

function showStep(step) {
  const r = state.replay;
  const e = r.trail;
  const t = Math.max(0, Math.min(step, e.evader.length - 1));
  r.step = t;
  $("replay-step").value = t;
  const events = (e.detections_at || []).filter((d) => d.step <= t);
  drawTrail(e.waypoints || null, e.evader.slice(0, t + 1), e.pursuers[t] || [], (e.radii || [])[t] || [],
    events.map((d) => e.evader[d.step]));
  const seen = events.length ? `, ${events.length} detection${events.length > 1 ? "s" : ""} so far` : "";
  $("replay-label").textContent = `step ${t} of ${e.evader.length - 1}${seen}`;
  state.episode = { replay: true, seed: e.seed, step: t, detections: events.length };
}

function togglePlay() {
  if (playing) return stopPlaying();
  const r = state.replay;
  if (!r) return;
  if (r.step >= r.trail.evader.length - 1) showStep(0);
  playing = setInterval(() => {
    if (!state.replay || state.replay.step >= state.replay.trail.evader.length - 1) return stopPlaying();
    showStep(state.replay.step + 1);
  }, 40);
  $("play").textContent = "pause";
  state.playing = true;
}

function stopPlaying() {
  if (playing) clearInterval(playing);
  playing = null;
  $("play").textContent = "play";
  state.playing = false;
}

// ------------------------------------------------------------------ evaluations: the plan tried on the server
function clearEvaluation() {
  state.evaluation = null;
  $("eval-result").innerHTML = "";
  $("eval-episode-list").innerHTML = "";
  $("evaluate").disabled = !state.plan;
  $("play-one").disabled = !state.plan;
}

async function evaluate(episodes, firstSeed) {
  if (!state.plan) return null;
  const planId = state.plan.plan_id;
  const body = { episodes, first_seed: firstSeed, wait_s: 1 };
  status(`evaluating ${episodes} episodes...`);
  let r = await api("POST", `/v1/plans/${planId}/evaluations`, body);
  while (r.ok && r.data.status === "running") {
    $("eval-result").textContent = `played ${r.data.episodes_done} of ${r.data.episodes}...`;
    r = await api("GET", `/v1/evaluations/${r.data.evaluation_id}?wait_s=1`);
  }
  if (!state.plan || state.plan.plan_id !== planId) return null; // the plan changed meanwhile
  if (!r.ok) return status(`evaluation failed: ${explain(r)}`, true);
  if (r.data.status === "failed") return status(`evaluation failed: ${r.data.error}`, true);
  state.evaluation = r.data;
  showEvaluation();
  status(`evaluation ${r.data.evaluation_id.slice(0, 8)}: ${r.data.episodes} episodes`);
  return r.data;
}

function showEvaluation() {
  const ev = state.evaluation;
  const s = ev.summary;
  const pct = (v) => `${(100 * v).toFixed(0)} %`;
  const rows = [`<p>reached a hideout in <b>${pct(s.success_rate)}</b> (${pct(s.success_interval.low)}–`
    + `${pct(s.success_interval.high)}) of ${s.episodes} episodes; detected steps <b>`
    + `${s.detections.mean.toFixed(1)}</b> (${s.detections.interval.low.toFixed(1)}–`
    + `${s.detections.interval.high.toFixed(1)}), ${s.never_detected} never seen</p>`];
  if (s.expected_detections !== null && s.expected_detections !== undefined) {
    rows.push(`<p>the plan expected ${s.expected_detections.toFixed(1)} (band `
      + `${s.expected_detections_interval[0].toFixed(1)}–${s.expected_detections_interval[1].toFixed(1)})</p>`);
  } else {
    rows.push("<p>the plan made no prediction here (no calibrated hazard)</p>");
  }
  if (s.time_to_hideout.mean !== null) {
    rows.push(`<p>time to the hideout: ${s.time_to_hideout.p50.toFixed(0)} steps (median)</p>`);
  }
  rows.push(histogram(s));
  $("eval-result").innerHTML = rows.join("");
  const list = $("eval-episode-list");
  list.innerHTML = "";
  for (const e of ev.results) {
    list.add(new Option(`#${e.index} seed ${e.seed}: ${e.detections} detected, ${e.success ? "reached" : "not reached"}`,
      String(e.index)));
  }
}

// The episodes' detections as bars, with the plan's expectation and the evaluation's mean marked on the same axis
function histogram(s) {
  const W = 300, H = 90, pad = 18;
  const top = Math.ceil(Math.max(1, ...s.detections.histogram.map((h) => h.detections),
    s.expected_detections || 0, s.detections.mean));
  const bins = Math.min(20, top + 1);
  const per = (top + 1) / bins;
  const counts = new Array(bins).fill(0);
  for (const h of s.detections.histogram) counts[Math.min(bins - 1, Math.floor(h.detections / per))] += h.episodes;
  const most = Math.max(...counts);
  const x = (v) => pad + ((W - 2 * pad) * v) / (top + 1);
  const bars = counts.map((c, k) => `<rect class="bin" x="${x(k * per)}" width="${Math.max(1, x(per) - pad - 1)}" `
    + `y="${H - pad - ((H - 2 * pad) * c) / most}" height="${((H - 2 * pad) * c) / most}"><title>`
    + `${Math.ceil(k * per)}–${Math.ceil((k + 1) * per) - 1}: ${c} episodes</title></rect>`).join("");
  const line = (v, cls, label) => `<line class="${cls}" x1="${x(v)}" x2="${x(v)}" y1="${pad / 2}" y2="${H - pad}"/>`
    + `<text class="axis" x="${x(v)}" y="${pad / 2}">${label}</text>`;
  const expected = s.expected_detections !== null && s.expected_detections !== undefined
    ? line(s.expected_detections, "expected-line", "expected") : "";
  return `<svg id="eval-histogram" viewBox="0 0 ${W} ${H}" width="100%">${bars}`
    + `${line(s.detections.mean, "mean-line", "mean")}${expected}`
    + `<text class="axis" x="${pad}" y="${H - 4}">0</text><text class="axis" x="${W - pad}" y="${H - 4}">`
    + `${top} detected steps</text></svg>`;
}

async function replayEvaluated(index) {
  const ev = state.evaluation;
  if (!ev) return;
  const r = await api("GET", `/v1/evaluations/${ev.evaluation_id}/episodes/${index}`);
  if (!r.ok) return status(`could not replay episode ${index}: ${explain(r)}`, true);
  if (!state.evaluation || state.evaluation.evaluation_id !== ev.evaluation_id) return;
  startReplay({ source: "evaluation", ...r.data }, 0);
  status(`episode ${index} of evaluation ${ev.evaluation_id.slice(0, 8)}: seed ${r.data.seed}, `
    + `${r.data.detections} detected steps`);
}

async function playOne() {
  const seed = Number(crypto.getRandomValues(new BigUint64Array(1))[0] % BigInt(2 ** 53 - 2)) + 1;
  const ev = await evaluate(1, seed);
  if (ev) {
    $("eval-episode-list").value = "0";
    await replayEvaluated(0);
    togglePlay();
  }
}

// ------------------------------------------------------------------ the mouse
let drag = null;

// ------------------------------------------------------------------ fitting a world of one's own
async function fileBase64(file) {
  const bytes = new Uint8Array(await file.arrayBuffer());
  let text = "";
  for (let i = 0; i < bytes.length; i += 0x8000) text += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
  return btoa(text);
}

async function uploadWorld() {
  const files = [...$("fit-files").files];
  const toml = files.find((f) => f.name.endsWith(".toml"));
  const out = $("world-result");
  out.innerHTML = "";
  if (!toml) return status("choose the world file (.toml) and the rasters it names", true);
  const body = { world: await toml.text(), files: {} };
  for (const f of files) if (f !== toml) body.files[f.name] = await fileBase64(f);
  status(`checking ${toml.name} ...`);
  const r = await api("POST", "/v1/worlds", body);
  if (!r.ok) {
    state.upload = null;
    $("start-fit").disabled = true;
    const problems = (r.data && r.data.error && r.data.error.problems) || [];
    html("p", {}, out).textContent = problems.length ? `${toml.name} has ${problems.length} problem(s):` : explain(r);
    const list = html("ul", {}, out);
    for (const p of problems) html("li", {}, list).textContent = `${p.line ? `line ${p.line}: ` : ""}${p.key}: ${p.message}`;
    return status(`the world was refused: ${explain(r)}`, true);
  }
  state.upload = r.data;
  html("p", {}, out).textContent = `${r.data.name} ${r.status === 201 ? "stored" : "already stored"} (version `
    + `${r.data.version.slice(0, 12)}): ${r.data.summary[0]}`;
  const list = html("ul", {}, out);
  for (const line of r.data.summary.slice(1)) html("li", {}, list).textContent = line;
  for (const w of r.data.warnings) html("li", { class: "warning" }, list).textContent = `line ${w.line}: ${w.key}: ${w.message}`;
  $("start-fit").disabled = false;
  return status(`${r.data.name} checked and stored: fit it when ready`);
}

async function startFit() {
  if (!state.upload) return;
  let plan = {};
  const text = $("fit-plan").value.trim();
  if (text) {
    try { plan = JSON.parse(text); } catch (err) { return status(`stage sizes: not JSON (${err.message})`, true); }
  }
  const r = await api("POST", "/v1/fits", { world: state.upload.name, version: state.upload.version,
    budget_minutes: Number($("fit-budget").value), plan });
  if (!r.ok) return status(`the fit was not started: ${explain(r)}`, true);
  state.fit = r.data;
  $("cancel-fit").disabled = r.data.status !== "running";
  showFit();
  if (r.data.status === "running") watchFit(r.data.fit_id);
  else if (r.data.status === "done") await fitted(r.data);
}

function showFit() {
  const f = state.fit;
  const p = f.progress;
  const stages = f.stages.length;
  const within = p.total ? p.done / p.total : 0;
  $("fit-bar").value = f.status === "done" ? 1 : (p.stages_done.length + (p.stage ? within : 0)) / stages;
  const eta = p.eta_s === null ? "" : `, about ${Math.ceil(p.eta_s / 60)} min left`;
  const step = p.total ? ` (${p.step}: ${p.done} / ${p.total} ${p.unit || ""})` : "";
  $("fit-result").textContent = f.status === "running"
    ? `${f.world}: stage ${p.stage || "starting"}${step}, ${p.stages_done.length} of ${stages} done${eta}`
    : f.status === "done" ? `${f.world}: fitted, bundle ${f.bundle_version.slice(0, 12)} served`
      : `${f.world}: ${f.status}${f.error ? `: ${f.error}` : ""}`;
  $("fit-log").textContent = p.log_tail.join("\n");
}

function watchFit(id) {
  clearInterval(state.fitTimer);
  state.fitTimer = setInterval(async () => {
    const r = await api("GET", `/v1/fits/${id}`);
    if (!r.ok) {
      clearInterval(state.fitTimer);
      $("cancel-fit").disabled = true;
      return status(r.status === 404 ? "the fit was cancelled" : `the fit could not be read: ${explain(r)}`, r.status !== 404);
    }
    state.fit = r.data;
    showFit();
    if (r.data.status !== "running") {
      clearInterval(state.fitTimer);
      $("cancel-fit").disabled = true;
      if (r.data.status === "done") await fitted(r.data);
      else status(`the fit ${r.data.status}: ${r.data.error || ""}`, true);
    }
    return null;
  }, 2000);
}

async function fitted(fit) {
  status(`${fit.world} is fitted and served: opening it`);
  const url = new URL(location.href);
  url.searchParams.set("domain", fit.world);
  history.replaceState(null, "", url);
  await loadDomains();
}

async function cancelFit() {
  if (!state.fit) return;
  const r = await api("DELETE", `/v1/fits/${state.fit.fit_id}`);
  clearInterval(state.fitTimer);
  $("cancel-fit").disabled = true;
  if (!r.ok && r.status !== 404) return status(`could not cancel: ${explain(r)}`, true);
  $("fit-result").textContent = `${state.fit.world}: cancelled`;
  return status("the fit was cancelled");
}

function tool() {
  return document.querySelector("input[name=tool]:checked").value;
}

svg.addEventListener("wheel", (ev) => {
  ev.preventDefault();
  const [x, y] = worldPoint(ev);
  const f = ev.deltaY < 0 ? 1 / 1.25 : 1.25;
  const w = Math.min(view.w * f, width * 4);
  const h = (w / view.w) * view.h;
  const px = sx(x);
  const py = sy(y);
  setView({ x: px - ((px - view.x) * w) / view.w, y: py - ((py - view.y) * h) / view.h, w, h });
}, { passive: false });

svg.addEventListener("pointerdown", (ev) => {
  const p = worldPoint(ev);
  const t = tool();
  if (t === "pan") {
    const hit = ev.target.dataset && ev.target.dataset.zone;
    if (hit) {
      selectZone(hit);
      drag = { kind: "move", id: hit, from: p, dx: 0, dy: 0 };
    } else {
      drag = { kind: "pan", from: [ev.clientX, ev.clientY], view: { ...view } };
    }
    svg.setPointerCapture(ev.pointerId);
  } else if (t === "circle") {
    drag = { kind: "circle", center: p, radius: 0 };
    svg.setPointerCapture(ev.pointerId);
  }
});

svg.addEventListener("pointermove", (ev) => {
  const p = worldPoint(ev);
  $("coords").textContent = readout(p);
  if (!drag) return;
  if (drag.kind === "pan") {
    const scale = view.w / svg.clientWidth;
    setView({ ...drag.view, x: drag.view.x - (ev.clientX - drag.from[0]) * scale,
      y: drag.view.y - (ev.clientY - drag.from[1]) * scale });
  } else if (drag.kind === "circle") {
    drag.radius = Math.hypot(p[0] - drag.center[0], p[1] - drag.center[1]);
    const g = clear("draft");
    el("circle", { cx: sx(drag.center[0]), cy: sy(drag.center[1]), r: drag.radius, class: "zone draft" }, g);
  } else if (drag.kind === "move") {
    drag.dx = p[0] - drag.from[0];
    drag.dy = p[1] - drag.from[1];
    const z = state.zones.find((q) => q.id === drag.id);
    drawZones({ ...z, ...moved(z, drag.dx, drag.dy) });
  }
});

svg.addEventListener("pointerup", async () => {
  const d = drag;
  drag = null;
  if (!d) return;
  if (d.kind === "circle") {
    clear("draft");
    if (d.radius > mark()) await addZone({ shape: "circle", center: d.center, radius: d.radius });
  } else if (d.kind === "move" && Math.hypot(d.dx, d.dy) > mark() / 2) {
    const z = state.zones.find((q) => q.id === d.id);
    await replaceZone(d.id, moved(z, d.dx, d.dy), `move ${d.id}`);
  }
});

let polygon = [];

svg.addEventListener("click", (ev) => {
  const p = worldPoint(ev);
  const t = tool();
  if (t === "polygon") {
    polygon.push(p);
    const g = clear("draft");
    el("polyline", { points: points(polygon), class: "zone draft" }, g);
  } else if (t === "start") {
    state.start = p;
    drawMarkers();
  } else if (t === "hideout") {
    state.hideouts.push(p);
    drawMarkers();
  }
});

svg.addEventListener("dblclick", async () => {
  if (tool() !== "polygon") return;
  // a double click also clicked twice: drop the repeated last vertex
  const pts = polygon.filter((p, k) => k === 0 || Math.hypot(p[0] - polygon[k - 1][0], p[1] - polygon[k - 1][1])
    > mark() / 4);
  polygon = [];
  clear("draft");
  if (pts.length >= 3) await addZone({ shape: "polygon", points: pts });
});

// ------------------------------------------------------------------ the panel
function bindPanel() {
  $("bar").style.background = `linear-gradient(to right, ${INFERNO.join(", ")})`;
  const key = $("api-key");
  key.value = sessionStorage.getItem(KEY) || "";
  key.addEventListener("change", () => {
    if (key.value) sessionStorage.setItem(KEY, key.value);
    else sessionStorage.removeItem(KEY);
    status(key.value ? "API key kept for this browser session" : "API key cleared");
  });
  $("domain").addEventListener("change", (ev) => selectDomain(ev.target.value));
  $("costmap").addEventListener("change", (ev) => loadCostmap(ev.target.value));
  $("copy").addEventListener("click", async () => {
    const r = await api("POST", `/v1/costmaps/${encodeURIComponent(state.costmap.id)}/copy`);
    if (!r.ok) return status(`copy failed: ${explain(r)}`, true);
    await loadCostmaps(r.data.id);
  });
  for (const radio of document.querySelectorAll("input[name=tool]")) {
    radio.addEventListener("change", () => {
      svg.classList.toggle("pan", tool() === "pan");
      polygon = [];
      clear("draft");
    });
  }
  svg.classList.add("pan");
  $("zone-save").addEventListener("click", () => replaceZone(state.selected, formZone(), `edit ${state.selected}`));
  $("zone-delete").addEventListener("click", () => deleteZone(state.selected));
  document.addEventListener("keydown", (ev) => {
    const typing = ["INPUT", "TEXTAREA", "SELECT"].includes(document.activeElement.tagName)
      && document.activeElement.type !== "radio" && document.activeElement.type !== "checkbox";
    if (ev.key === "Escape") { // a drawing in progress is dropped
      polygon = [];
      if (drag && drag.kind === "circle") drag = null;
      clear("draft");
    } else if (ev.key === "Delete" && state.selected && !typing) {
      deleteZone(state.selected);
    } else if ((ev.ctrlKey || ev.metaKey) && ev.key === "z" && !typing) {
      ev.preventDefault();
      undo();
    }
  });
  $("undo").addEventListener("click", undo);
  for (const box of document.querySelectorAll("#layers input[data-layer]")) {
    box.addEventListener("change", () => {
      state.layers[box.dataset.layer] = box.checked;
      showLayers();
    });
  }
  window.addEventListener("resize", drawScale);
  $("known-hideouts").addEventListener("click", () => {
    state.hideouts = state.world.hideouts.known.map((h) => [...h]);
    drawMarkers();
  });
  $("clear-plan").addEventListener("click", clearPlan);
  $("plan").addEventListener("click", plan);
  $("refresh-episodes").addEventListener("click", listEpisodes);
  $("watch").addEventListener("click", () => $("episode-list").value && watch($("episode-list").value));
  $("stop-watch").addEventListener("click", stopWatching);
  $("trails-file").addEventListener("change", async (ev) => {
    const file = ev.target.files[0];
    if (file) loadTrails(await file.text());
  });
  $("trail-list").addEventListener("change", replayTrail);
  $("replay-step").addEventListener("input", (ev) => {
    stopPlaying();
    showStep(Number(ev.target.value));
  });
  $("play").addEventListener("click", togglePlay);
  $("evaluate").addEventListener("click", () => {
    const seed = $("eval-seed").value.trim();
    if (!/^\d+$/.test(seed) || Number(seed) > 2 ** 53 - 1) {
      return status("the first seed must be a whole number from 0 to 2^53 - 1", true);
    }
    return evaluate(Number($("eval-episodes").value), Number(seed));
  });
  $("play-one").addEventListener("click", playOne);
  $("fit-files").addEventListener("change", () => { $("upload-world").disabled = !$("fit-files").files.length; });
  $("upload-world").addEventListener("click", () => uploadWorld().catch((err) => status(`upload: ${err}`, true)));
  $("start-fit").addEventListener("click", () => startFit().catch((err) => status(`fit: ${err}`, true)));
  $("cancel-fit").addEventListener("click", cancelFit);
  $("eval-episode-list").addEventListener("change", (ev) => replayEvaluated(Number(ev.target.value)));
}

bindPanel();
loadDomains().catch((err) => status(`the console could not start: ${err}`, true));
