// The operator console: one ES module, no build step. It talks to the API only (the same routes as any client),
// draws the world in one SVG whose user units are the map's cells (y flipped: the SVG's y grows down, the map's
// north is up), and keeps what it shows in `state` (window.consoleState), which the browser test reads.

const $ = (id) => document.getElementById(id);
const NS = "http://www.w3.org/2000/svg";
const KEY = "drp-api-key";
// the service's heat colour map (OpenCV's inferno), 0 at the bottom of the bar
const INFERNO = ["#000004", "#1f0c48", "#550f6d", "#88226a", "#ba3655", "#e35933", "#f98e09", "#f6d746", "#fcffa4"];

const state = {
  ready: false, domain: null, world: null, costmap: null, etag: null, zones: [], selected: null,
  start: null, hideouts: [], plan: null, before: null, score: null, episode: null, trails: null,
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
  const data = type.includes("json") ? await r.json() : null;
  return { status: r.status, ok: r.ok, data, etag: r.headers.get("etag") };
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
  const wanted = new URLSearchParams(location.search).get("domain");
  if (wanted && state.worlds[wanted]) select.value = wanted;
  await selectDomain(select.value);
}

async function selectDomain(name) {
  const world = state.worlds[name];
  state.domain = name;
  state.world = world;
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
  $("terrain").setAttribute("href", `/v1/domains/${name}/map.png?size=1600`);
  drawWorld();
  clearPlan();
  await loadCostmaps(`${name}-default`);
}

function drawWorld() {
  const g = clear("obstacles");
  const w = state.world;
  for (const d of w.obstacles.circles) {
    el("circle", { cx: sx(d.center[0]), cy: sy(d.center[1]), r: d.radius, class: "obstacle" }, g);
  }
  for (const poly of w.obstacles.polygons) el("polygon", { points: points(poly), class: "obstacle" }, g);
  const s = mark();
  for (const c of w.cameras) {
    el("rect", { x: sx(c.position[0]) - s / 2, y: sy(c.position[1]) - s / 2, width: s, height: s,
      class: c.known ? "camera known" : "camera" }, g);
  }
  for (const [kind, list] of [["known", w.hideouts.known], ["unknown", w.hideouts.unknown]]) {
    for (const h of list) {
      el("circle", { cx: sx(h[0]), cy: sy(h[1]), r: w.hideouts.reach_radius, class: `world-hideout ${kind}` }, g);
    }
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
async function writeZones(describe, build) {
  let request = build(state.zones);
  for (let attempt = 0; attempt < 2; attempt++) {
    // a zone's delete is matched against the zone's own ETag, every other change against the costmap's
    const r = await api(request.method, request.path, request.body, { "If-Match": request.ifMatch || state.etag });
    if (r.ok) {
      showCostmap(r.data);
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
  drawPlan();
  const s = await api("POST", "/v1/paths/score", { domain: state.domain, costmap_id: state.costmap.id,
    waypoints: r.data.best.waypoints });
  state.score = s.ok ? s.data : null;
  showPlan();
  status(`plan ${r.data.plan_id.slice(0, 8)}: ${r.data.planner}, ${(r.data.candidates || []).length} candidates`);
}

function showPlan() {
  const p = state.plan;
  const s = state.score;
  const rows = [];
  const cell = (v) => (v === null || v === undefined ? "—" : typeof v === "number" ? v.toFixed(1) : v);
  rows.push(`<p><b>${p.planner}</b>${p.reason ? `: ${p.reason}` : ""}; hideout ${p.best.hideout_index}, seed `
    + `${p.seed}</p>`);
  // the expected detections and their band, where the hazard's calibration holds (null elsewhere: shown as —)
  const expected = (c) => (c.expected_detections === null || c.expected_detections === undefined ? "—"
    : `${c.expected_detections.toFixed(1)} (${c.expected_detections_interval[0].toFixed(1)}–`
      + `${c.expected_detections_interval[1].toFixed(1)})`);
  rows.push(`<p class="measure">${p.measure || ""}</p>`);
  rows.push("<table><tr><th></th><th>cost</th><th>length</th><th>expected detections</th></tr>");
  rows.push(`<tr><td>best (${p.best.planner})</td><td>${cell(p.best.cost)}</td><td>${cell(p.best.length)}</td>`
    + `<td>${expected(p.best)}</td></tr>`);
  if (state.before) {
    rows.push(`<tr><td>before (dashed)</td><td>${cell(state.before.cost)}</td><td>${cell(state.before.length)}`
      + `</td><td>${expected(state.before)}</td></tr>`);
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

async function listEpisodes() {
  const r = await api("GET", `/v1/episodes?domain=${encodeURIComponent(state.domain)}&limit=50`);
  if (!r.ok) return status(`could not list the episodes: ${explain(r)}`, true);
  const list = $("episode-list");
  list.innerHTML = "";
  for (const e of r.data.items) {
    list.add(new Option(`${e.episode_id.slice(0, 8)} ${e.view}, ${e.steps} steps${e.finished ? ", finished" : ""}`,
      e.episode_id));
  }
  $("watch").disabled = !r.data.items.length;
}

function drawTrail(waypoints, positions, pursuers = []) {
  const g = clear("episode");
  if (waypoints) el("polyline", { points: points(waypoints), class: "episode-path" }, g);
  if (positions.length) {
    el("polyline", { points: points(positions), class: "trail", id: "trail" }, g);
    const [x, y] = positions[positions.length - 1];
    el("circle", { cx: sx(x), cy: sy(y), r: mark() * 1.3, class: "evader" }, g);
  }
  for (const [x, y] of pursuers) el("circle", { cx: sx(x), cy: sy(y), r: mark() * 1.2, class: "pursuer" }, g);
}

async function watch(id) {
  stopWatching();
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
    status(`episode ${id.slice(0, 8)}: ${r.data.episode.steps} steps${r.data.episode.finished ? ", finished" : ""}`);
  };
  await poll();
  watching = setInterval(poll, 500);
  $("stop-watch").disabled = false;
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
  showReplay();
}

function replayed() {
  const [method, k] = $("trail-list").value.split("/");
  return state.trails.episodes[method][Number(k)];
}

function showReplay(step = null) {
  const e = replayed();
  const slider = $("replay-step");
  slider.max = e.evader.length - 1;
  slider.disabled = false;
  const t = step === null ? e.evader.length - 1 : step;
  slider.value = t;
  drawTrail(e.waypoints || null, e.evader.slice(0, t + 1), e.pursuers[t] || []);
  $("replay-label").textContent = `step ${t} of ${e.evader.length - 1}`;
  state.episode = { replay: true, seed: e.seed, step: t };
}

// ------------------------------------------------------------------ the mouse
let drag = null;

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
  $("coords").textContent = `x ${p[0].toFixed(0)}, y ${p[1].toFixed(0)} (cells)`;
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
  $("bar").style.background = `linear-gradient(to top, ${INFERNO.join(", ")})`;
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
    if (ev.key === "Delete" && state.selected && document.activeElement === svg) deleteZone(state.selected);
  });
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
  $("trail-list").addEventListener("change", () => showReplay());
  $("replay-step").addEventListener("input", (ev) => showReplay(Number(ev.target.value)));
}

bindPanel();
loadDomains().catch((err) => status(`the console could not start: ${err}`, true));
