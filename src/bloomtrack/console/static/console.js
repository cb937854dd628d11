// The bloomtrack operator console: map, plan editing, live telemetry, controls and replay.
// Talks to the console app only (same origin); every asset is served by the app.
"use strict";

const $ = (id) => document.getElementById(id);
const DEG = Math.PI / 180;
const M_PER_DEG_LAT = 111320;

const S = {                       // the page's state (window.bloomtrack, for tests)
  token: null, info: null, map: null, F: null,
  plan: { start: null, bearing_deg: 90, waypoints: [], area: [], delta_ref: null },
  planUndo: [], planBad: null, planLimits: {},   // earlier plans (for Undo); the refused point or leg; [limits]
  reviewK: null, reviewTimer: null, reviewLayer: null, // the record under review (null: the last), playback
  mode: null, planLayer: null,
  session: null, kind: null, records: [], alarms: [], ws: null, wsWanted: null, reconnects: 0,
  link: "connecting", lastContact: null, lastUpdate: null,   // the link to the console server (pingLink)
  track: null, vehicle: null, cursor: null, arrows: {}, plots: {}, dirty: false,
  main: [],                       // the records of vehicle 0 (all of them for one vehicle): track, plots, slider
  fleet: {},                      // a fleet's other vehicles: index -> {points, line, marker}
};
const FLEET_COLORS = ["#6b46c1", "#c05621", "#2c7a7b", "#b83280", "#2f855a", "#975a16"];
window.bloomtrack = S;

// ------------------------------------------------------------------------------------------------ access
function readToken() {
  const url = new URL(location.href);
  const t = url.searchParams.get("token");
  if (t) {
    sessionStorage.setItem("bloomtrack-token", t);
    url.searchParams.delete("token");
    history.replaceState(null, "", url.pathname + url.search + url.hash);  // not left in the address bar
  }
  S.token = sessionStorage.getItem("bloomtrack-token");
}

async function api(path, body) {
  const opts = { headers: { "Content-Type": "application/json" } };
  if (S.token) opts.headers["X-Bloomtrack-Token"] = S.token;
  if (body !== undefined) { opts.method = "POST"; opts.body = JSON.stringify(body); }
  let r;
  try { r = await fetch(path, opts); } catch (e) {   // the server is gone: said, never swallowed
    return { ok: false, status: 0, data: { error: "no connection to the console server: the request was not sent" } };
  }
  let data = {};
  try { data = await r.json(); } catch (e) { data = { error: `HTTP ${r.status}` }; }
  return { ok: r.ok, status: r.status, data };
}

function say(id, text, ok) {
  const el = $(id);
  el.textContent = text;
  el.className = "msg " + (ok ? "ok" : "err");
}

// ------------------------------------------------------------------------------------------------ map
function makeCrs(lat0) {
  // equirectangular at the map's latitude: a degree of longitude is cos(lat0) of a degree of latitude
  const k = Math.cos(lat0 * DEG);
  const projection = {
    project: (ll) => L.point(ll.lng * k, ll.lat),
    unproject: (p) => L.latLng(p.y, p.x / k),
    bounds: L.bounds([-180 * k, -90], [180 * k, 90]),
  };
  return L.extend({}, L.CRS.Simple, {
    projection, transformation: new L.Transformation(1, 0, -1, 0), infinite: false,
    distance: L.CRS.Earth.distance, R: L.CRS.Earth.R,   // metres, for the scale bar
  });
}

function niceStep(span) {
  for (const s of [0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5]) if (span / s <= 8) return s;
  return 10;
}

function graticule(bounds) {
  const [[s, w], [n, e]] = bounds;
  const g = L.layerGroup();
  const fmt = (v, pos, neg) => `${Math.abs(v).toFixed(3).replace(/\.?0+$/, "")}°${v >= 0 ? pos : neg}`;
  const dlon = niceStep(e - w), dlat = niceStep(n - s);
  for (let x = Math.ceil(w / dlon) * dlon; x <= e; x += dlon) {
    L.polyline([[s, x], [n, x]], { color: "#456", weight: 0.6, opacity: 0.6, dashArray: "3 4", interactive: false }).addTo(g);
    L.marker([s, x], { icon: L.divIcon({ className: "gridlabel", html: fmt(x, "E", "W"), iconAnchor: [-2, 14] }), interactive: false }).addTo(g);
  }
  for (let y = Math.ceil(s / dlat) * dlat; y <= n; y += dlat) {
    L.polyline([[y, w], [y, e]], { color: "#456", weight: 0.6, opacity: 0.6, dashArray: "3 4", interactive: false }).addTo(g);
    L.marker([y, w], { icon: L.divIcon({ className: "gridlabel", html: fmt(y, "N", "S"), iconAnchor: [-2, 12] }), interactive: false }).addTo(g);
  }
  return g;
}

function logTicks(vmin, vmax) {   // plain values (0.5, 1, 2, 5, 10 ...) on a log colour bar: [value, fraction]
  const ticks = [];
  for (let e = -3; e <= 3; e++) for (const m of [1, 2, 5]) {
    const v = m * 10 ** e;
    const f = Math.log(v / vmin) / Math.log(vmax / vmin);
    if (v >= vmin && v <= vmax && (!ticks.length || f - ticks[ticks.length - 1][1] > 0.12)) ticks.push([+v.toPrecision(3), f]);
  }
  return ticks;
}

function colorbar(scale) {
  const stops = scale.stops.map(([f, c]) => `${c} ${100 * f}%`).join(", ");
  $("colorbar").innerHTML =
    `<div>chlorophyll-a (${scale.units}, log)</div><div class="bar" style="background:linear-gradient(to right, ${stops})"></div>` +
    `<div class="ticks">${logTicks(scale.vmin, scale.vmax).map(([v, f]) => `<span style="left:${(100 * f).toFixed(1)}%">${v}</span>`).join("")}</div>` +
    `<div id="front-label"><span style="color:#e6194b">━</span> front δ<sub>ref</sub> = ${S.frontLevel ?? S.info.level}</div>`;
}

async function initMap() {
  const info = S.info;
  const [[s, w], [n, e]] = info.bounds;
  const map = L.map("map", { crs: makeCrs((s + n) / 2), zoomSnap: 0.25, zoomDelta: 0.5, attributionControl: false, minZoom: 4, maxZoom: 22 });
  S.map = map;
  map.fitBounds(info.bounds);
  const days = {};
  for (const d of info.days) {
    days[d === info.mission_day ? `${d} (mission day)` : d] = L.imageOverlay(`/api/layer/${d}.png`, info.bounds, { interactive: false });
  }
  days[`${info.mission_day} (mission day)`].addTo(map);
  // an offline chart (bloomtrack serve --base-map): under the data's layers, in a pane of its own
  const charts = {};
  if (info.base_map) {
    map.createPane("basemap").style.zIndex = 150;
    S.baseMap = L.imageOverlay("/api/basemap", info.base_map.bounds, { interactive: false, pane: "basemap" }).addTo(map);
    charts[`base map: ${info.base_map.name} (offline)`] = S.baseMap;
  }
  const front = await (await fetch("/api/front.geojson")).json();
  const frontLayer = L.geoJSON(front, { style: { color: "#e6194b", weight: 2.5 }, interactive: false }).addTo(map);
  S.frontLayer = frontLayer;
  const coast = await (await fetch("/api/coastline.geojson")).json();
  S.coastline = L.geoJSON(coast, { style: { color: "#2d3748", weight: 1.2 }, interactive: false }).addTo(map);
  const grid = graticule(info.bounds).addTo(map);
  S.track = L.polyline([], { color: "#111", weight: 2 }).addTo(map);
  // the vehicle: a triangle pointing along its heading (compass degrees, rotated in renderVehicle)
  S.vehicle = L.marker([0, 0], {
    interactive: false, keyboard: false,
    icon: L.divIcon({ className: "vehicle-marker", iconSize: [22, 22], iconAnchor: [11, 11],
      html: '<svg width="22" height="22" viewBox="-11 -11 22 22"><polygon points="0,-10 6,8 0,4 -6,8" fill="#111" stroke="#fff" stroke-width="1.5"/></svg>' }),
  });
  S.cursor = L.circleMarker([0, 0], { radius: 7, color: "#d69e2e", weight: 3, fill: false });
  // arrows with heads; the estimate drawn last (on top of the truth it is judged against)
  const arrows = L.layerGroup().addTo(map);
  for (const [k, { color, dash, weight }] of Object.entries(ARROW_STYLE)) {
    S.arrows[k] = L.polyline([], { color, weight, dashArray: dash, interactive: false, className: `arrow-${k}` }).addTo(arrows);
  }
  // the track coloured by what the vehicle measured against what the satellite said before (the prior)
  S.dev = { layer: L.layerGroup(), renderer: L.canvas(), upto: 0, runs: [], line: null };
  S.planLayer = L.layerGroup().addTo(map);
  S.reviewLayer = L.layerGroup().addTo(map);   // the plan a replayed log was flown with
  // the live bloom map: the previous days' mean conditioned on the session's samples (bloomtrack.bloommap)
  const blank = "data:image/png;base64,iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAQAAAC1HAwCAAAAC0lEQVR42mNkYAAAAAYAAjCB0C8AAAAASUVORK5CYII=";
  S.bloom = {
    mean: L.imageOverlay(blank, info.bounds, { interactive: false, opacity: 0.95 }),
    std: L.imageOverlay(blank, info.bounds, { interactive: false }),
    front: L.geoJSON(null, { style: { color: "#d69e2e", weight: 2.5, dashArray: "6 4" }, interactive: false }),
    loaded: { mean: 0, std: 0, front: 0 }, records: { mean: -1, std: -1, front: -1 }, error: null,
  };
  for (const k of ["mean", "std"]) S.bloom[k].on("load", () => { S.bloom.loaded[k] += 1; });
  L.control.layers(days, {
    ...charts,
    "front (δref)": frontLayer, "coastline (the data's land mask)": S.coastline, "lon/lat grid": grid, "track": S.track,
    "arrows: gradient estimate, true gradient, seek, follow (see the legend)": arrows,
    "bloom map: prior + samples (posterior mean)": S.bloom.mean,
    "bloom map: uncertainty (dark: known)": S.bloom.std,
    "bloom map: front of the posterior (gold, dashed)": S.bloom.front,
    "track: measured vs the previous days' satellite mean (blue: less, red: more)": S.dev.layer,
  }, { collapsed: true }).addTo(map);
  map.on("overlayadd", () => refreshBloom());
  L.control.scale({ imperial: false, maxWidth: 160 }).addTo(map);
  legend().addTo(map);
  cursorReadout().addTo(map);
  map.on("click", onMapClick);
  colorbar(info.scale);
}

const ARROW_STYLE = {
  truth: { color: "#d53f8c", dash: "6 4", weight: 3, label: "true gradient (the world's derivative; simulation only)" },
  seek: { color: "#dd6b20", dash: null, weight: 3, label: "seek term" },
  follow: { color: "#38a169", dash: null, weight: 3, label: "follow term" },
  est: { color: "#2b6cb0", dash: null, weight: 4, label: "gradient estimate" },
};

// what each line and mark on the map is
function legend() {
  const c = L.control({ position: "bottomright" });
  c.onAdd = () => {
    const d = L.DomUtil.create("details", "legend");
    d.id = "legend";
    d.open = false;   // folded: open, it covers a corner of the map (a click on its title opens it)
    const line = (color, dash, w, text) => `<div><svg width="26" height="8"><line x1="1" y1="4" x2="25" y2="4" stroke="${color}" stroke-width="${w}" ${dash ? `stroke-dasharray="${dash}"` : ""}/></svg> ${text}</div>`;
    d.innerHTML = "<summary>legend</summary>" + line("#111", null, 2, "track") + ["est", "truth", "seek", "follow"].map((k) => line(ARROW_STYLE[k].color, ARROW_STYLE[k].dash, ARROW_STYLE[k].weight, ARROW_STYLE[k].label)).join("")
      + line("#e6194b", null, 2.5, "front (δ<sub>ref</sub>)") + line("#2d3748", null, 1.2, "coastline (the data's land mask)") + line("#2b6cb0", "6 4", 2, "plan") + line("#805ad5", "2 5", 2, "the session's route (as flown)")
      + '<div><svg width="26" height="12" viewBox="-13 -6 26 12"><polygon points="7,0 -5,-4 -3,0 -5,4" fill="#111"/></svg> vehicle (heading)</div>'
      + `<div>track coloured (a layer): measured ÷ the previous days' mean <span class="devkey">${DEV_COLORS.map((c, i) => `<i style="background:${c}" title="${i === 0 ? "< ×0.5" : i === 6 ? "> ×2" : `10^${DEV_EDGES[i - 1]} to 10^${DEV_EDGES[i]}`}"></i>`).join("")}</span> ×0.5 … ×2</div>`;
    L.DomEvent.disableClickPropagation(d);
    return d;
  };
  return c;
}

// the pointer's latitude and longitude, and the range/bearing tool (Measure: two clicks)
function cursorReadout() {
  const c = L.control({ position: "topright" });   // under the layer switch: clear of the sea off the start
  c.onAdd = (map) => {
    const d = L.DomUtil.create("div", "readout");
    d.innerHTML = '<span id="cursor-coords">move the pointer over the map</span> <button id="measure" title="range and bearing between two clicks">Measure</button> <span id="measure-out"></span>';
    L.DomEvent.disableClickPropagation(d);
    map.on("mousemove", (e) => { $("cursor-coords").textContent = formatLatLon(e.latlng.lat, e.latlng.lng); });
    setTimeout(() => { $("measure").onclick = toggleMeasure; }, 0);
    return d;
  };
  return c;
}

function formatLatLon(lat, lon) {
  return `${Math.abs(lat).toFixed(5)}° ${lat >= 0 ? "N" : "S"}, ${Math.abs(lon).toFixed(5)}° ${lon >= 0 ? "E" : "W"}`;
}

// range (great circle, the mean Earth radius) and initial bearing (compass degrees) from a to b, lat/lon degrees
function rangeBearing(a, b) {
  const R = 6371008.8, p1 = a.lat * DEG, p2 = b.lat * DEG, dl = (b.lng - a.lng) * DEG;
  const h = Math.sin((p2 - p1) / 2) ** 2 + Math.cos(p1) * Math.cos(p2) * Math.sin(dl / 2) ** 2;
  const range = 2 * R * Math.asin(Math.min(1, Math.sqrt(h)));
  const y = Math.sin(dl) * Math.cos(p2), x = Math.cos(p1) * Math.sin(p2) - Math.sin(p1) * Math.cos(p2) * Math.cos(dl);
  return [range, ((Math.atan2(y, x) / DEG) % 360 + 360) % 360];
}

function toggleMeasure() {
  S.measure = S.measure ? null : { points: [], layer: L.layerGroup().addTo(S.map) };
  $("measure").classList.toggle("active", !!S.measure);
  $("measure-out").textContent = S.measure ? "click the first point" : "";
  for (const l of S.measureDone || []) l.remove();
  S.measureDone = [];
}

function measureClick(latlng) {
  const m = S.measure;
  m.points.push(latlng);
  L.circleMarker(latlng, { radius: 4, color: "#000", weight: 2, className: "measure-point" }).addTo(m.layer);
  if (m.points.length < 2) { $("measure-out").textContent = "click the second point"; return; }
  const [a, b] = m.points;
  const [range, bearing] = rangeBearing(a, b);
  L.polyline([a, b], { color: "#000", weight: 2, dashArray: "3 3", className: "measure-line" }).addTo(m.layer);
  $("measure-out").textContent = `${range >= 1000 ? `${(range / 1000).toFixed(2)} km` : `${range.toFixed(0)} m`}, bearing ${bearing.toFixed(1)}°`;
  S.measureDone = [m.layer];
  S.measure = null;
  $("measure").classList.remove("active");
}

// ------------------------------------------------------------------------------------------------ plan
function planDoc() {
  const p = S.plan;
  // an area is sent once it is a polygon (3 vertices); while being drawn it is not yet one
  const plan = { bearing_deg: Number($("bearing").value), waypoints: p.waypoints, area: p.area.length >= 3 ? p.area : [] };
  if (p.start) plan.start = p.start;
  const d = $("plan-delta").value;
  if (d !== "") plan.delta_ref = Number(d);
  return { plan };
}

function setPlanFromDoc(doc) {
  const p = doc.plan;
  S.plan.start = p.start && p.start[0] !== null ? p.start : null;
  S.plan.waypoints = p.waypoints || [];
  S.plan.area = p.area || [];
  $("bearing").value = p.bearing_deg ?? 90;
  $("plan-delta").value = p.delta_ref ?? "";
  if (doc.limits) S.planLimits = doc.limits;
  drawPlan();
}

// every change to the plan goes through editPlan: it is kept for Undo, drawn and checked
function editPlan(change) {
  S.planUndo.push(JSON.stringify(S.plan));
  if (S.planUndo.length > 100) S.planUndo.shift();
  change(S.plan);
  drawPlan();
  validatePlan();
}

function undoPlan() {
  const last = S.planUndo.pop();
  if (last === undefined) { say("plan-msg", "nothing to undo", false); return; }
  Object.assign(S.plan, JSON.parse(last));
  drawPlan();
  validatePlan();
}

function addPoint(pt) {
  if (!S.mode) { say("plan-msg", "choose Start point, Waypoints or Area first", false); return; }
  editPlan((p) => {
    if (S.mode === "start") p.start = pt;
    else if (S.mode === "waypoints") p.waypoints.push(pt);
    else if (S.mode === "area") p.area.push(pt);
  });
}

function onMapClick(e) {
  if (S.measure) { measureClick(e.latlng); return; }
  if (!S.mode) return;
  addPoint([Number(e.latlng.lng.toFixed(6)), Number(e.latlng.lat.toFixed(6))]);
}

function addTypedPoint() {
  const parts = $("plan-coords").value.split(/[\s,;]+/).filter((v) => v !== "").map(Number);
  if (parts.length !== 2 || !parts.every(Number.isFinite) || Math.abs(parts[1]) > 90) {
    say("plan-msg", `typed coordinates: expected "lon, lat" in degrees, e.g. 21.05, 61.48; got "${$("plan-coords").value}"`, false);
    return;
  }
  addPoint(parts);
}

function dragMarker(lonlat, opts, onMove, onDelete) {
  const m = L.marker([lonlat[1], lonlat[0]], Object.assign({ draggable: true, autoPan: true }, opts));
  m.on("dragend", () => { const ll = m.getLatLng(); editPlan(() => onMove([Number(ll.lng.toFixed(6)), Number(ll.lat.toFixed(6))])); });
  if (onDelete) m.on("contextmenu", (e) => { L.DomEvent.preventDefault(e.originalEvent); editPlan(onDelete); });
  return m;
}

// a plan's route as the server checks it: the start (when set), then the waypoints
function routePoints(p = S.plan) {
  return (p.start && p.start[0] !== null ? [p.start] : []).concat(p.waypoints || []);
}

function drawPlan() {
  const g = S.planLayer;
  g.clearLayers();
  const p = S.plan;
  const route = routePoints();
  const bad = S.planBad;
  if (route.length > 1) L.polyline(route.map(([x, y]) => [y, x]), { color: "#2b6cb0", weight: 2, dashArray: "6 4", interactive: false }).addTo(g);
  if (bad && bad.kind === "leg" && route.length > 1) {
    const a = route[bad.index % route.length], b = route[(bad.index + 1) % route.length];
    L.polyline([[a[1], a[0]], [b[1], b[0]]], { color: "#c53030", weight: 5, className: "plan-bad-leg" }).bindTooltip(S.planBadText || "refused").addTo(g);
  }
  if (p.area.length > 1) L.polygon(p.area.map(([x, y]) => [y, x]), { color: "#805ad5", weight: 1.5, fillOpacity: 0.05, interactive: false }).addTo(g);
  drawLimits(g);
  const badPoint = (k) => bad && bad.kind === "point" && bad.index % Math.max(route.length, 1) === k;
  const icon = (html, k, size = 16) => L.divIcon({ className: "wplabel" + (badPoint(k) ? " bad" : ""), html, iconSize: [size, size] });
  const k0 = p.start ? 1 : 0;
  if (p.start) dragMarker(p.start, { title: "start", icon: icon("S", 0) }, (v) => { p.start = v; }).addTo(g);
  p.waypoints.forEach((w, i) => dragMarker(w, { title: `waypoint ${i}`, icon: icon(String(i), i + k0) }, (v) => { p.waypoints[i] = v; }, (q) => { q.waypoints.splice(i, 1); }).addTo(g));
  p.area.forEach((a, i) => dragMarker(a, { title: `area ${i}`, icon: L.divIcon({ className: "wplabel", html: "◆", iconSize: [12, 12] }) }, (v) => { p.area[i] = v; }, (q) => { q.area.splice(i, 1); }).addTo(g));
}

// the [limits] lon/lat bounds (the mission stops on crossing one): dashed red lines across the data's extent
function drawLimits(g) {
  const b = S.info && S.info.bounds;
  if (!b) return;
  const [[s, w], [n, e]] = b;
  const lines = {
    max_lat: (v) => [[v, w], [v, e]], min_lat: (v) => [[v, w], [v, e]],
    max_lon: (v) => [[s, v], [n, v]], min_lon: (v) => [[s, v], [n, v]],
  };
  for (const [key, line] of Object.entries(lines)) {
    const v = S.planLimits[key];
    if (v === undefined || v === null) continue;
    L.polyline(line(v), { color: "#c53030", weight: 1.5, dashArray: "8 4 2 4", className: `plan-limit plan-limit-${key}` })
      .bindTooltip(`limits.${key} = ${v}: the mission stops here`, { sticky: true }).addTo(g);
  }
}

async function validatePlan() {
  const r = await api("/api/plan/validate", planDoc());
  S.planBad = r.ok ? null : (r.data.bad || null);
  S.planBadText = r.ok ? null : r.data.error;
  if (r.ok && r.data.plan) S.planLimits = r.data.plan.limits || {};
  drawPlan();
  say("plan-msg", r.ok ? r.data.text : (r.data.error || `HTTP ${r.status}`), r.ok);
  const warnings = (r.ok && r.data.route && r.data.route.warnings) || [];
  $("plan-warnings").innerHTML = warnings.map((w) => `<li>⚠ ${escapeHtml(w)}</li>`).join("");
  return r.ok;
}

async function refreshLists() {
  const plans = (await api("/api/plans")).data.plans || [];
  $("plan-list").innerHTML = plans.map((p) => `<option>${escapeHtml(p)}</option>`).join("");
  const logs = (await api("/api/logs")).data.logs || [];
  $("log-list").innerHTML = logs.map((p) => `<option>${escapeHtml(p)}</option>`).join("");
}

function escapeHtml(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
}

// ------------------------------------------------------------------------------------------------ stream
function subscribe(name, kind) {
  if (S.ws) { S.wsWanted = null; S.ws.close(); }
  S.session = name; S.kind = kind; S.records = []; S.alarms = []; S.reconnects = 0; S.listed = false; S.frontStep = null;
  S.healthRaised = {};
  S.main = [];
  S.lastSampleT = null;
  for (const f of Object.values(S.fleet)) { f.line.remove(); f.marker.remove(); }
  S.fleet = {};
  S.track.setLatLngs([]);
  if (S.dev) { S.dev.layer.clearLayers(); S.dev.upto = 0; S.dev.runs = []; S.dev.line = null; }
  $("alarms").innerHTML = "";
  $("slider").disabled = true;
  leaveReview();
  S.reviewLayer.clearLayers();
  S.reviewPlan = null;
  connect();
}

function connect() {
  const name = S.session;
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${proto}://${location.host}/ws?session=${encodeURIComponent(name)}&since=${S.records.length}`);
  S.ws = ws; S.wsWanted = name;
  ws.onmessage = (ev) => {
    S.lastContact = S.lastUpdate = Date.now();
    if (S.link !== "connected") setLink("connected");   // the stream is back: no need to wait for the next ping
    if (S.ws === ws) onBatch(JSON.parse(ev.data));   // not a late batch of a stream already replaced
  };
  ws.onclose = () => {
    if (S.wsWanted === name && S.session === name) {   // dropped, not replaced: resume where we were
      S.reconnects += 1;
      if (S.link === "connected") setLink("reconnecting");
      setTimeout(() => { if (S.session === name) connect(); }, 500);
    }
  };
}

// ------------------------------------------------------------------------------------------------ link state
// The server is pinged every second (and every stream batch counts as contact): no contact for 1.5 s is
// "reconnecting", for 3 s "lost" (a red banner; commands are refused until it is back).  When it comes back,
// the session's real state is read again: a restarted server may no longer know the mission.
const LINK_RECONNECTING_S = 1.5, LINK_LOST_S = 3.0;

function setLink(state) {
  if (S.link === state) return;
  const was = S.link;
  S.link = state;
  if (state === "connected" && (was === "lost" || was === "reconnecting")) rereadSession();
  S.dirty = true;
  renderLink();
}

function renderLink() {
  const el = $("link");
  const age = S.lastContact ? (Date.now() - S.lastContact) / 1000 : null;
  const upd = S.lastUpdate ? (Date.now() - S.lastUpdate) / 1000 : null;
  let text, cls;
  if (S.link === "connected") {
    cls = "ok";
    text = "link: connected" + (upd !== null && S.session ? ` · last update ${upd.toFixed(1)} s ago` : "");
  } else if (S.link === "lost") {
    cls = "err";
    text = `LINK LOST: no contact with the console server for ${age === null ? "?" : age.toFixed(0)} s; ` +
      "the state shown is stale and commands are refused (still retrying)";
  } else {
    cls = "warn";
    text = S.link === "reconnecting" ? `link: reconnecting… (no contact for ${age === null ? "?" : age.toFixed(1)} s)` : "link: connecting…";
  }
  el.textContent = text;
  el.className = "link " + cls;
}

async function pingLink() {
  const ctl = new AbortController();
  const timer = setTimeout(() => ctl.abort(), 900);
  let answered = false;
  try {
    const r = await fetch("/api/sessions", { signal: ctl.signal, cache: "no-store" });
    if (r.ok) { S.lastContact = Date.now(); S.sessionsSeen = (await r.json()).sessions || []; answered = true; }
  } catch (e) { /* no contact: judged below */ }
  clearTimeout(timer);
  // only an answer makes the link connected again (its session list is the one the state is read again
  // from); without one, the link is as it was until the contact is 1.5 s old, then reconnecting, then lost
  const age = S.lastContact ? (Date.now() - S.lastContact) / 1000 : Infinity;
  setLink(answered ? "connected" : age > LINK_LOST_S ? "lost" : age > LINK_RECONNECTING_S ? "reconnecting" : S.link);
  renderLink();
}

function rereadSession() {
  if (!S.session) return;
  const s = (S.sessionsSeen || []).find((x) => x.name === S.session);
  if (!s) {   // a restarted server: the mission shown is not one it knows
    S.status = Object.assign({}, S.status || {}, { state: "unknown (the console server restarted)" });
    say("cmd-msg", "the console server no longer knows this mission: it was restarted", false);
  } else {
    S.status = Object.assign({}, S.status || {}, s);
  }
  S.dirty = true;
}

function linkDown() {
  return S.link === "lost" || S.link === "reconnecting";
}

function onBatch(msg) {
  if (msg.type !== "batch") { say("cmd-msg", msg.error || "stream error", false); return; }
  const now = Date.now() / 1000;
  msg.records.forEach((rec, i) => {
    if (msg.from + i !== S.records.length) return;
    S.records.push(rec);
    const v = rec[S.F.vehicle] || 0;
    if (v === 0) {
      S.main.push(rec);
      if (rec[S.F.chl_measured] !== null) S.lastSampleT = rec[S.F.t];   // the vehicle's last sample (live link)
      return;
    }
    if (!S.fleet[v]) {                // another vehicle of a fleet: its own track and marker
      const color = FLEET_COLORS[(v - 1) % FLEET_COLORS.length];
      S.fleet[v] = {
        points: [], line: L.polyline([], { color, weight: 2 }).addTo(S.map),
        marker: L.circleMarker([0, 0], { radius: 5, color: "#fff", weight: 2, fillColor: color, fillOpacity: 1 }),
      };
    }
    S.fleet[v].points.push([rec[S.F.lat], rec[S.F.lon]]);
  });
  if (msg.records.length && S.onReceive) S.onReceive(msg, now);
  if (S.main.length && S.reviewK === null) {   // under review, the front is the reviewed record's
    const last = S.main[S.main.length - 1];
    updateFront(last[S.F.t], last[S.F.delta_ref] ?? undefined);
  }
  for (const a of msg.alarms) addAlarm(a);
  S.status = msg.status;
  if (msg.status && msg.status.plan && JSON.stringify(msg.status.plan) !== S.reviewPlan) drawReviewPlan(msg.status.plan);
  S.dirty = true;
}

// ------------------------------------------------------------------------------------------------ review
// A finished mission or a replayed log is reviewed at one record: the map's arrows and cursor, the state
// table, the plots' cursors and the alarms (those until then) all show that record; Play moves it at a
// chosen pace; Back to live leaves the review.
// the session's route (a replayed log's, or the running mission's as flown: every viewer draws it)
function drawReviewPlan(doc) {
  S.reviewPlan = JSON.stringify(doc);
  const p = doc.plan, g = S.reviewLayer;
  g.clearLayers();
  const route = routePoints(p);
  if (route.length > 1) L.polyline(route.map(([x, y]) => [y, x]), { color: "#805ad5", weight: 2, dashArray: "2 5", className: "review-route" }).addTo(g);
  route.forEach(([x, y], i) => L.circleMarker([y, x], { radius: 4, color: "#805ad5", weight: 2, fillOpacity: 0.3, className: "review-point" }).bindTooltip(i === 0 && p.start ? "start (the session's route)" : `waypoint ${i - (p.start ? 1 : 0)} (the session's route)`).addTo(g));
  if ((p.area || []).length > 2) L.polygon(p.area.map(([x, y]) => [y, x]), { color: "#805ad5", weight: 1, fillOpacity: 0.03, dashArray: "2 5", interactive: false, className: "review-area" }).addTo(g);
}

function reviewAt(k) {
  const n = S.main.length;
  if (!n) return;
  S.reviewK = Math.max(0, Math.min(n - 1, k));
  $("slider").value = S.reviewK;
  S.dirty = true;
  render();
}

function leaveReview() {
  stopPlay();
  S.reviewK = null;
  const last = S.main[S.main.length - 1];
  if (last) updateFront(last[S.F.t], last[S.F.delta_ref] ?? undefined);
  if (S.cursor) S.cursor.remove();
  $("slider-label").textContent = "";
  for (const li of $("alarms").children) li.hidden = false;
  S.dirty = true;
}

function stopPlay() {
  clearInterval(S.reviewTimer);
  S.reviewTimer = null;
  $("replay-play").textContent = "Play";
}

function togglePlay() {
  if (S.reviewTimer) { stopPlay(); return; }
  const F = S.F;
  if (S.reviewK === null || S.reviewK >= S.main.length - 1) reviewAt(0);
  $("replay-play").textContent = "Pause";
  const tick_s = 0.1;
  S.reviewTimer = setInterval(() => {
    const recs = S.main, target = recs[S.reviewK][F.t] + Number($("replay-speed").value) * tick_s;
    let k = S.reviewK;
    while (k < recs.length - 1 && recs[k + 1][F.t] <= target) k += 1;
    reviewAt(k);
    if (k >= recs.length - 1) stopPlay();
  }, tick_s * 1000);
}

// the front drawn: the world's level set at the delta_ref being tracked (an operator's new delta_ref redraws
// it, and its label), and for a front that moves (info.front_step_s) at the mission's time, one fetch per step
async function updateFront(t, level) {
  const fs = S.info.front_step_s;
  if (!S.frontLayer) return;
  const step = fs ? Math.floor(t / fs) : null;
  const lvl = level ?? S.info.level;
  if (step === S.frontStep && lvl === (S.frontLevel ?? S.info.level)) return;
  S.frontStep = step; S.frontLevel = lvl;
  const q = new URLSearchParams({ level: lvl });
  if (fs) q.set("t", step * fs);
  const r = await fetch(`/api/front.geojson?${q}`);
  if (!r.ok || S.frontStep !== step || S.frontLevel !== lvl) return;
  const geo = await r.json();
  S.frontLayer.clearLayers();
  S.frontLayer.addData(geo);
  S.frontT = fs ? step * fs : null;
  colorbar(S.info.scale);
}

// an event's severity: a fault ends the mission or breaks a part of it, a warning needs the operator's eye,
// the rest is information; faults and warnings stay highlighted until acknowledged
const FAULTS = new Set(["stuck_sensor", "left_operating_area", "off_the_chart", "on_land", "too_near_land",
  "energy_spent", "no_position_fix", "too_far_from_start", "no_sample_timeout", "operator_abort", "error",
  "no_progress", "waypoint_ack_timeout", "link_failed", "left_the_data"]);
const WARNINGS = new Set(["nan_sample_skipped", "out_of_range_sample_skipped", "spike_sample_skipped", "no_sample",
  "gps_fix_rejected_dead_reckoning", "no_gps_fix_dead_reckoning", "front_lost", "vehicle_too_close",
  "waypoints_unacknowledged", "link_outage", "operator_refused", "health", "leave_loop"]);

function severity(a) {
  return FAULTS.has(a.code) ? "fault" : WARNINGS.has(a.code) ? "warning" : "info";
}

function addAlarm(a) {
  S.alarms.push(a);
  const sev = severity(a);
  const li = document.createElement("li");
  li.className = `sev-${sev}` + (a.final ? " final" : "") + (sev !== "info" ? " unacked" : "");
  li.dataset.severity = sev;
  li.dataset.t = a.t;
  li.textContent = `${Number(a.t).toFixed(0)} s  ${sev.toUpperCase()}  ${a.code}: ${a.text}`;
  if (sev !== "info") {
    const ack = document.createElement("button");
    ack.textContent = "ack";
    ack.className = "ack";
    ack.onclick = () => { li.classList.remove("unacked"); ack.remove(); };
    li.append(" ", ack);
  }
  const ul = $("alarms");
  ul.prepend(li);
  while (ul.children.length > 60) ul.removeChild(ul.lastChild);
}

// the vehicle's health in the state table, and a warning alarm once when a threshold is crossed
function healthRows(last) {
  if (!last || S.F.energy_wh === undefined) return [];
  const F = S.F, h = S.info.health || {};
  const fmt = (v, d, u) => (v === null || v === undefined ? "—" : `${Number(v).toFixed(d)} ${u}`);
  const used = last[F.energy_wh], budget = h.energy_wh;
  const left = budget && used !== null ? budget - used : null;
  const heading = last[F.heading] === null ? null : ((90 - last[F.heading] / DEG) % 360 + 360) % 360;
  const fixAge = last[F.fix_age];
  if (budget && left !== null && left < 0.2 * budget) healthAlarm("energy", last, `energy left ${left.toFixed(0)} Wh (under 20 % of ${budget} Wh)`);
  if (h.max_fix_age_s && fixAge !== null && fixAge > 0.5 * h.max_fix_age_s) healthAlarm("fix", last, `no GPS fix for ${fixAge.toFixed(0)} s (the limit is ${h.max_fix_age_s} s)`);
  return [
    ["energy used", fmt(used, 1, "Wh")], ["energy left", budget ? fmt(left, 1, `Wh of ${budget}`) : "no budget set"],
    ["GPS fix age", fmt(fixAge, 0, "s")], ["heading", heading === null ? "—" : `${heading.toFixed(0)}°`],
    ["speed", `${fmt(last[F.speed], 2, "m/s")} (commanded ${fmt(last[F.speed_cmd], 2, "m/s")})`],
  ];
}

// a live link's counters (a bridge): messages in by topic, waypoints and gradients out, outages
function linkRows(link, last) {
  if (!link) return [];
  const inn = Object.entries(link.received).map(([k, n]) => `${k} ${n}`).join(", ");
  const rows = [["link in", inn], ["link out", `${link.waypoints_sent} waypoints, ${link.gradients_sent} gradients`],
    ["link outages", String(link.outages)]];
  // the vehicle's own health topics, where its profile has them (smarc2: smarc/depth, smarc/battery_percent)
  if (link.depth_m !== null && link.depth_m !== undefined) rows.unshift(["depth (vehicle)", `${link.depth_m.toFixed(1)} m`]);
  if (link.battery_percent !== null && link.battery_percent !== undefined) {
    rows.unshift(["battery (vehicle)", `${link.battery_percent.toFixed(0)} %`]);
    if (last && link.battery_percent < 20) healthAlarm("battery", last, `the vehicle's battery at ${link.battery_percent.toFixed(0)} %`);
  }
  return rows;
}

// the vehicle's link, when the console rides on a bridge: the bridge ticks on through a silence (records
// without a sample), so the link's state is the mission time since the vehicle's last sample
const VEHICLE_SILENT_S = 10;
function renderVehicleLink(st, last) {
  const el = $("vehicle-link");
  el.hidden = !(st.live && last);
  if (el.hidden) return;
  const gap = S.lastSampleT === null ? last[S.F.t] : last[S.F.t] - S.lastSampleT;
  const limit = (S.info.health || {}).max_sample_gap_s;
  if (st.state === "ended" || st.state === "finishing") { el.className = "link ok"; el.textContent = "vehicle link: the mission has ended"; return; }
  if (gap > VEHICLE_SILENT_S) {
    el.className = "link err";
    el.textContent = `VEHICLE SILENT: no sample for ${gap.toFixed(0)} s of mission time; the bridge ticks on` +
      (limit ? ` and aborts at ${limit} s (limits.max_sample_gap_s)` : "");
  } else {
    el.className = "link ok";
    el.textContent = `vehicle link: receiving · last sample at t = ${S.lastSampleT === null ? "—" : S.lastSampleT.toFixed(0)} s`;
  }
}

function healthAlarm(kind, last, text) {
  S.healthRaised = S.healthRaised || {};
  if (S.healthRaised[kind]) return;
  S.healthRaised[kind] = true;
  addAlarm({ t: last[S.F.t], code: "health", text });
}

// ------------------------------------------------------------------------------------------------ drawing
function arrowEnd(lat, lon, ux, uy, lengthM) {
  const n = Math.hypot(ux, uy);
  if (!(n > 0)) return null;
  return [lat + (lengthM * uy / n) / M_PER_DEG_LAT, lon + (lengthM * ux / n) / (M_PER_DEG_LAT * Math.cos(lat * DEG))];
}

function setArrow(key, lat, lon, ux, uy, lengthM) {
  const end = ux === null || uy === null ? null : arrowEnd(lat, lon, ux, uy, lengthM);
  if (!end) { S.arrows[key].setLatLngs([]); return; }
  // the head: two strokes a quarter of the length back from the tip, 25 degrees either side
  const n = Math.hypot(ux, uy), a = Math.atan2(uy / n, ux / n), head = 0.25 * lengthM;
  const side = (d) => arrowEnd(end[0], end[1], Math.cos(a + Math.PI + d), Math.sin(a + Math.PI + d), head);
  S.arrows[key].setLatLngs([[[lat, lon], end], [side(25 * DEG), end, side(-25 * DEG)]]);
}

// measured / prior on a log scale, in seven classes: blue where the water holds less chlorophyll than the
// previous days' satellite mean said, red where it holds more (the edges: factors 10^±0.03, ±0.1, ±0.3)
const DEV_EDGES = [-0.3, -0.1, -0.03, 0.03, 0.1, 0.3];
const DEV_COLORS = ["#2166ac", "#67a9cf", "#d1e5f0", "#bdbdbd", "#fddbc7", "#ef8a62", "#b2182b"];

function devClass(r) {
  const m = r[S.F.chl_measured], p = r[S.F.chl_prior];
  if (m === null || p === null || !(m > 0) || !(p > 0)) return null;
  const d = Math.log10(m / p);
  let k = 0;
  while (k < DEV_EDGES.length && d >= DEV_EDGES[k]) k += 1;
  return k;
}

// the new records onto the coloured track: a polyline per run of one class (a canvas, so runs are cheap)
function extendDevTrack() {
  const D = S.dev, F = S.F, recs = S.main;
  for (let k = D.upto; k < recs.length; k++) {
    const cls = devClass(recs[k]), pt = [recs[k][F.lat], recs[k][F.lon]];
    const run = D.runs[D.runs.length - 1];
    if (cls === null) { D.line = null; continue; }
    if (D.line && run.cls === cls) { D.line.addLatLng(pt); run.k1 = k; continue; }
    const start = D.line ? [D.line.getLatLngs().at(-1), pt] : [pt];   // joined to the run before
    D.line = L.polyline(start, { color: DEV_COLORS[cls], weight: 4, renderer: D.renderer, interactive: false }).addTo(D.layer);
    D.runs.push({ k0: k, k1: k, cls });
  }
  D.upto = recs.length;
}

// the vehicle marker at a record, turned to its heading (the log's is mathematical: radians from east)
function renderVehicle(r) {
  const F = S.F;
  S.vehicle.setLatLng([r[F.lat], r[F.lon]]).addTo(S.map);
  const el = S.vehicle.getElement();
  if (!el || r[F.heading] === null) return;
  const compass = ((90 - r[F.heading] / DEG) % 360 + 360) % 360;
  el.firstChild.style.transform = `rotate(${compass.toFixed(1)}deg)`;
  el.dataset.heading = compass.toFixed(1);
}

function showAt(k, moveVehicle) {
  const F = S.F, r = S.main[k];
  if (!r) return;
  const lat = r[F.lat], lon = r[F.lon];
  const b = S.map.getBounds();
  const len = 0.06 * S.map.distance(b.getSouthWest(), L.latLng(b.getSouth(), b.getEast()));
  setArrow("est", lat, lon, r[F.grad_est_x], r[F.grad_est_y], len);
  setArrow("truth", lat, lon, r[F.grad_true_x], r[F.grad_true_y], len);
  setArrow("seek", lat, lon, r[F.seek_x], r[F.seek_y], len * 0.8);
  setArrow("follow", lat, lon, r[F.follow_x], r[F.follow_y], len * 0.8);
  if (moveVehicle) { renderVehicle(r); }
  else { S.cursor.setLatLng([lat, lon]).addTo(S.map); }
}

function gradError(r) {
  const F = S.F;
  const ex = r[F.grad_est_x], ey = r[F.grad_est_y], tx = r[F.grad_true_x], ty = r[F.grad_true_y];
  if (ex === null || tx === null || ey === null || ty === null) return null;
  return Math.abs(Math.atan2(ex * ty - ey * tx, ex * tx + ey * ty));
}

function render() {
  if (!S.dirty || !S.map) return;
  S.dirty = false;
  const F = S.F, recs = S.main;
  S.track.setLatLngs(recs.map((r) => [r[F.lat], r[F.lon]]));
  if (S.F.chl_prior !== undefined) extendDevTrack();
  for (const f of Object.values(S.fleet)) {
    f.line.setLatLngs(f.points);
    if (f.points.length) f.marker.setLatLng(f.points[f.points.length - 1]).addTo(S.map);
  }
  const reviewing = S.reviewK !== null && S.reviewK < recs.length;
  const k = reviewing ? S.reviewK : recs.length - 1;
  if (recs.length) showAt(recs.length - 1, true);
  if (reviewing) {
    showAt(k, false);
    const x = recs[k][F.t];
    for (const u of Object.values(S.plots)) u.setCursor({ left: u.valToPos(x, "x"), top: 10 });
    $("slider-label").textContent = `t = ${x.toFixed(0)} s (record ${k} of ${recs.length})`;
    updateFront(x, recs[k][F.delta_ref] ?? undefined);   // the front at that record's time and delta_ref
    for (const li of $("alarms").children) li.hidden = Number(li.dataset.t) > x;
  }
  const t = recs.map((r) => r[F.t]);
  S.plots.chl.setData([t, recs.map((r) => r[F.chl_measured]), recs.map((r) => r[F.chl_filtered]), recs.map((r) => r[F.delta_ref])]);
  S.plots.grad.setData([t, recs.map(gradError)]);
  S.plots.branch.setData([t, recs.map((r) => r[F.branch])]);
  const st = S.status || {};
  const last = recs[k];
  const rows = [
    ["session", st.name], ["vehicle", st.kind === "replay" ? "replay of a log" : st.live ? "live (bridge)"
      : st.vehicles > 1 ? `simulated fleet of ${st.vehicles} (plots: vehicle 0)` : "simulated"],
    ["state", linkDown() ? `${st.state} (as last heard: the link is ${S.link})`
      : st.state === "finishing" ? "finishing: the vehicle has stopped, the log's report and maps are being written" : st.state], ["end", st.end_reason || ""], ["speed-up", st.live ? "the vehicle's pace" : st.speedup ? `×${st.speedup}` : "—"],
    ["mission time", last ? `${last[F.t].toFixed(0)} s` : "—"],
    ["phase", last ? S.info.codes.phases[last[F.phase]] : "—"], ["branch", last ? S.info.codes.branches[last[F.branch]] : "—"],
    ["chlorophyll", last && last[F.chl_measured] !== null ? `${last[F.chl_measured].toFixed(3)} mg m-3` : "—"],
    ["δref", last && last[F.delta_ref] !== null ? last[F.delta_ref] : "—"],
    ...healthRows(last),
    ...linkRows(st.link, last),
  ];
  if (S.info.control) renderCommands(st);
  renderVehicleLink(st, last);
  $("state").innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td>${escapeHtml(v ?? "")}</td></tr>`).join("");
  const over = st.state === "ended" || st.state === "failed" || st.kind === "replay";
  $("slider").disabled = !(over && recs.length);
  $("slider").max = Math.max(recs.length - 1, 0);
  $("replay-play").disabled = $("slider").disabled;
  $("replay-live").disabled = S.reviewK === null;
  if (over && st.kind === "mission" && S.session) {
    const base = `/api/sessions/${encodeURIComponent(S.session)}/download`;
    $("downloads").innerHTML = (st.live ? ["trajectory.nc"] : ["trajectory.nc", "metrics.json", "report.md"]).map((f) => `<a href="${base}/${f}" download>${f}</a>`).join(" · ")
      + ` · <a href="/api/sessions/${encodeURIComponent(S.session)}/bloom/bloom_map.nc" download>bloom_map.nc</a>`;
  } else if (!over) { $("downloads").innerHTML = ""; }
}

// ------------------------------------------------------------------------------------------------ bloom map
async function refreshBloom() {
  if (!S.session || !S.map || !S.bloom) return;
  const base = `/api/sessions/${encodeURIComponent(S.session)}/bloom`;
  const n = S.records.length;
  for (const k of ["mean", "std"]) {
    if (S.map.hasLayer(S.bloom[k]) && S.bloom.records[k] !== n) {
      S.bloom.records[k] = n;
      S.bloom[k].setUrl(`${base}/${k}.png?n=${n}`);
    }
  }
  if (S.map.hasLayer(S.bloom.front) && S.bloom.records.front !== n) {
    S.bloom.records.front = n;
    const r = await api(`${base}/front.geojson?n=${n}`);
    if (r.ok) { S.bloom.front.clearLayers(); S.bloom.front.addData(r.data); S.bloom.loaded.front += 1; S.bloom.error = null; }
    else { S.bloom.error = r.data.error; }
  }
}

function makePlots() {
  const w = (id) => Math.max($(id).clientWidth, 200);
  const h = window.innerHeight < 850 ? 125 : 170;   // a laptop's 768 px: the plots and their legends above the fold
  const common = (id, title) => ({ title, width: w(id), height: h, scales: { x: { time: false } }, legend: { show: true }, cursor: { drag: { x: false, y: false } } });
  S.plots.chl = new uPlot(Object.assign(common("plot-chl", "chlorophyll (mg m-3) vs δref"), {
    series: [{ label: "t (s)" }, { label: "measured", stroke: "#a0aec0" }, { label: "filtered", stroke: "#2f855a", width: 1.5 }, { label: "δref", stroke: "#e6194b", dash: [6, 4] }],
  }), [[], [], [], []], $("plot-chl"));
  S.plots.grad = new uPlot(Object.assign(common("plot-grad", "gradient error (rad) vs the world's derivative"), {
    series: [{ label: "t (s)" }, { label: "|est − true|", stroke: "#2b6cb0" }],
  }), [[], []], $("plot-grad"));
  const branches = S.info.codes.branches;
  S.plots.branch = new uPlot(Object.assign(common("plot-branch", "behaviour-tree branch"), {
    legend: { show: false },   // one series, named by the title; its value is the y axis' label
    series: [{ label: "t (s)" }, { label: "branch", stroke: "#805ad5", paths: uPlot.paths.stepped({ align: 1 }), value: (u, v) => (v === null ? "—" : branches[v]) }],
    axes: [{}, { size: 80, splits: () => branches.map((_, i) => i), values: (u, vals) => vals.map((v) => branches[v] || "") }],
    scales: { x: { time: false }, y: { range: [-0.5, branches.length - 0.5] } },
  }), [[], []], $("plot-branch"));
  for (const u of Object.values(S.plots)) {   // a title cut to one line keeps its whole text as a tooltip
    const t = u.root.querySelector(".u-title");
    if (t) t.title = t.textContent;
  }
}

// ------------------------------------------------------------------------------------------------ controls
async function command(kind, value) {
  if (!S.session) { say("cmd-msg", "no mission", false); return; }
  if (linkDown()) { say("cmd-msg", `${kind} refused: the link to the console server is ${S.link}`, false); return; }
  const r = await api(`/api/sessions/${encodeURIComponent(S.session)}/command`, { kind, value });
  say("cmd-msg", r.data.text || r.data.error || `HTTP ${r.status}`, r.ok);
}

function disarmAbort() {
  clearTimeout(S.abortTimer);
  S.abortArmed = false;
  $("abort").textContent = "Abort";
  $("abort").classList.remove("armed");
}

function wire() {
  for (const id of ["mode-start", "mode-waypoints", "mode-area"]) {
    $(id).onclick = () => {
      const m = $(id).dataset.mode;
      S.mode = S.mode === m ? null : m;
      for (const b of ["mode-start", "mode-waypoints", "mode-area"]) $(b).classList.toggle("active", $(b).dataset.mode === S.mode);
    };
  }
  $("plan-clear").onclick = () => editPlan((p) => { p.waypoints = []; p.area = []; });
  $("plan-undo").onclick = undoPlan;
  $("plan-add").onclick = addTypedPoint;
  $("plan-coords").onkeydown = (e) => { if (e.key === "Enter") addTypedPoint(); };
  $("plan-validate").onclick = validatePlan;
  $("bearing").onchange = validatePlan;
  $("plan-delta").onchange = validatePlan;
  $("plan-save").onclick = async () => {
    const r = await api("/api/plans", { name: $("plan-name").value, plan: planDoc() });
    say("plan-msg", r.data.text || r.data.error, r.ok);
    refreshLists();
  };
  $("plan-load").onclick = async () => {
    const name = $("plan-list").value;
    if (!name) return;
    const r = await api(`/api/plans/${encodeURIComponent(name)}`);
    if (r.ok) { editPlan(() => setPlanFromDoc(r.data.plan)); } else say("plan-msg", r.data.error, false);
  };
  $("start").onclick = async () => {
    if (linkDown()) { say("cmd-msg", `start refused: the link to the console server is ${S.link}`, false); return; }
    const r = await api("/api/mission/start", { plan: planDoc(), speedup: Number($("speedup").value) });
    if (!r.ok) { say("cmd-msg", r.data.error || `HTTP ${r.status}`, false); return; }
    say("cmd-msg", `started ${r.data.session}`, true);
    subscribe(r.data.session, "mission");
  };
  $("pause").onclick = () => command("pause");
  $("resume").onclick = () => command("resume");
  $("abort").onclick = () => {   // confirmed: the first click arms it for 5 s, the second sends it
    if (!S.abortArmed) {
      S.abortArmed = true;
      $("abort").textContent = "Confirm abort";
      $("abort").classList.add("armed");
      say("cmd-msg", "abort: click Confirm abort within 5 s to surface and end the mission", false);
      S.abortTimer = setTimeout(disarmAbort, 5000);
      return;
    }
    disarmAbort();
    command("abort");
  };
  $("set-speedup").onclick = () => command("speedup", Number($("speedup").value));
  $("set-delta").onclick = () => command("set_delta_ref", Number($("delta").value));
  $("set-gains").onclick = () => {
    const v = {};
    if ($("alpha-seek").value !== "") v.alpha_seek = Number($("alpha-seek").value);
    if ($("alpha-follow").value !== "") v.alpha_follow = Number($("alpha-follow").value);
    command("set_gains", v);
  };
  $("replay-open").onclick = async () => {
    const log = $("log-list").value;
    if (!log) { say("cmd-msg", "no finished log to replay yet", false); return; }
    const r = await api("/api/replay", { log });
    if (!r.ok) { say("cmd-msg", r.data.error, false); return; }
    say("cmd-msg", `replay of ${log}`, true);
    subscribe(r.data.session, "replay");
  };
  $("slider").oninput = () => { stopPlay(); reviewAt(Number($("slider").value)); };
  $("replay-play").onclick = togglePlay;
  $("replay-live").onclick = async () => {
    leaveReview();
    const sessions = (await api("/api/sessions")).data.sessions || [];
    const live = sessions.find((s) => s.kind === "mission" && (s.state === "running" || s.state === "paused"));
    if (live && live.name !== S.session) subscribe(live.name, "mission");
  };
}

// the mission's commands, where this page may give them: each only while it can apply (Pause while running,
// Resume while paused, the rest while either); none for a replay, a finishing or an ended mission
function renderCommands(st) {
  const on = st.kind === "mission" && (st.state === "running" || st.state === "paused");
  $("pause").disabled = !(on && st.state === "running");
  $("resume").disabled = !(on && st.state === "paused");
  for (const id of ["abort", "set-delta", "set-gains"]) $(id).disabled = !on;
  $("set-speedup").disabled = !on || !!st.live;  // a live vehicle sets its own pace
}

function applyAccess() {
  const control = S.info.control;
  for (const b of document.querySelectorAll("button.control")) b.disabled = !control;
  if (control) renderCommands(S.status || {});
  say("access", control ? "control: this page may command the mission" : "watch only: open the URL with the access token to control", control);
}

async function main() {
  readToken();
  const r = await api("/api/info");
  S.info = r.data;
  S.F = Object.fromEntries(S.info.fields.map((f, i) => [f, i]));
  $("day").textContent = S.info.mission_day;
  await initMap();
  makePlots();
  S.map.invalidateSize();   // the plots took their height below the map: fit the map to what is left
  S.map.fitBounds(S.info.bounds);
  wire();
  setPlanFromDoc(S.info.plan);
  $("delta").value = S.info.level;
  applyAccess();
  await refreshLists();
  if (S.info.plan.plan.start) validatePlan();
  const sessions = (await api("/api/sessions")).data.sessions || [];
  const live = sessions.find((s) => s.kind === "mission" && (s.state === "running" || s.state === "paused"));
  if (live) subscribe(live.name, "mission");   // a viewer arriving mid-mission sees it at once
  setInterval(render, 200);
  setInterval(() => { if (S.status && S.status.state === "ended" && !S.listed) { S.listed = true; refreshLists(); } }, 1000);
  S.lastContact = Date.now();
  setLink("connected");
  setInterval(pingLink, 1000);
  setInterval(renderLink, 500);
  setInterval(refreshBloom, 3000);   // the bloom map layers shown follow the samples
  S.ready = true;
}

main().catch((e) => { console.error(e); say("access", `console failed to start: ${e}`, false); });
