// dentnav navigation station: WebSocket client, figures as DOM text, bullseye and depth gauge (SVG).
// The 3-D/ortho views live in views.js (WebGL2, three.js), loaded on its own so that the
// figures keep working if WebGL is unavailable.  Messages: navigation/station/schema.py.
"use strict";

const $ = (id) => document.getElementById(id);
const NS = "http://www.w3.org/2000/svg";
const COLOURS = { on_track: "#3ddc84", off_track: "#ffb020", tracking_lost: "#9e9e9e",
  past: "#ff4d4d", near: "#ffb020", target: "#3ddc84", approach: "#4fc3f7" };

const station = { hello: null, frame: null, frames: 0, reconnects: 0, views: null,
  times: [], connected: false, lastFrameAt: null, ws: null, commandId: 0, results: [] };
const NO_DATA_MS = 500; // no frame for this long: the figures are old, say so
window.dentnavStation = station;

// Per frame, only what changed is written: an unchanged text or attribute is left alone, so
// the page lays out and repaints only the figures that moved (software rendering, two pages).
function setText(e, text) {
  if (e.textContent !== text) e.textContent = text;
}

function setAttr(e, name, value) {
  const v = String(value);
  if (e.getAttribute(name) !== v) e.setAttribute(name, v);
}

function show(id, text) { setText($(id), text); }

function fmt(v, digits = 1) {
  return v === null || v === undefined ? "—" : Number(v).toFixed(digits);
}

function el(name, attrs, parent, text) {
  const e = document.createElementNS(NS, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  if (parent) parent.appendChild(e);
  return e;
}

// --- bullseye -------------------------------------------------------------------------------
const BULL_MM = 3.0, BULL_PX = 95;
const bull = { tip: null, line: null, tipText: null, ellipse: null };

function buildBullseye(plan) {
  const svg = $("bullseye");
  svg.textContent = "";
  const s = BULL_PX / BULL_MM;
  for (const r of [0.5, 1, 2, 3]) {
    el("circle", { cx: 0, cy: 0, r: r * s, fill: "none", stroke: r === 0.5 ? "#3ddc84" : "#666",
      "stroke-width": r === 0.5 ? 2 : 1 }, svg);
    el("text", { x: r * s * 0.707 + 2, y: -r * s * 0.707 - 2 }, svg, `${r}`);
  }
  el("line", { x1: -BULL_PX, y1: 0, x2: BULL_PX, y2: 0, stroke: "#444" }, svg);
  el("line", { x1: 0, y1: -BULL_PX, x2: 0, y2: BULL_PX, stroke: "#444" }, svg);
  if (plan) {
    el("text", { x: BULL_PX + 2, y: 4, class: "orient" }, svg, plan.path_x_letter);
    el("text", { x: -BULL_PX - 10, y: 4, class: "orient" }, svg, plan.path_mx_letter);
    el("text", { x: -4, y: -BULL_PX - 3, class: "orient" }, svg, plan.path_y_letter);
    el("text", { x: -4, y: BULL_PX + 11, class: "orient" }, svg, plan.path_my_letter);
  }
  el("text", { x: -105, y: 105 }, svg, "mm");
  bull.ellipse = el("ellipse", { rx: 0, ry: 0, fill: "none", stroke: "#4fc3f7",
    "stroke-dasharray": "4 3", "stroke-width": 1.5, visibility: "hidden" }, svg);
  bull.line = el("circle", { r: 6, fill: "none", stroke: "#4fc3f7", "stroke-width": 2,
    visibility: "hidden" }, svg);
  bull.tip = el("circle", { r: 5, fill: "#3ddc84", stroke: "#000", visibility: "hidden" }, svg);
}

function place(dot, xy, colour) {
  if (!xy) { setAttr(dot, "visibility", "hidden"); return; }
  const s = BULL_PX / BULL_MM;
  const r = Math.hypot(xy[0], xy[1]);
  const k = r * s > BULL_PX ? BULL_PX / (r * s) : 1; // beyond the rings: on the edge
  setAttr(dot, "cx", xy[0] * s * k);
  setAttr(dot, "cy", -xy[1] * s * k);
  setAttr(dot, "visibility", "visible");
  if (colour) setAttr(dot, "fill", colour);
}

// the 95 % lateral ellipse about the tip (path x right, y up; SVG y down: the angle flips)
function placeEllipse(xy, u) {
  const e = bull.ellipse;
  if (!e) return;
  const s = BULL_PX / BULL_MM;
  if (!xy || !u || Math.hypot(xy[0], xy[1]) * s > BULL_PX) { setAttr(e, "visibility", "hidden"); return; }
  setAttr(e, "rx", u.ellipse_mm[0] * s);
  setAttr(e, "ry", u.ellipse_mm[1] * s);
  setAttr(e, "transform", `translate(${xy[0] * s},${-xy[1] * s}) rotate(${-u.ellipse_deg})`);
  setAttr(e, "visibility", "visible");
}

// --- depth gauge ----------------------------------------------------------------------------
const GAUGE = { top: 20, bottom: 310, x: 60, w: 24, dmin: -40, dmax: 14 };
const gauge = { tip: null, label: null, over: null };

function gy(d) {
  return GAUGE.top + (d - GAUGE.dmin) / (GAUGE.dmax - GAUGE.dmin) * (GAUGE.bottom - GAUGE.top);
}

function buildGauge(hello) {
  const svg = $("gauge");
  svg.textContent = "";
  const D = hello.scene ? hello.scene.plan.planned_depth_mm : 10;
  const zone = hello.thresholds.target_zone_mm, near = hello.thresholds.near_mm;
  GAUGE.dmax = Math.ceil(D + 4);
  const band = (a, b, colour, title) => {
    const r = el("rect", { x: GAUGE.x, y: gy(a), width: GAUGE.w, height: Math.max(1, gy(b) - gy(a)),
      fill: colour, opacity: 0.8 }, svg);
    el("title", {}, r, title);
  };
  band(GAUGE.dmin, D - near, "#234", "approach");
  band(D - near, D - zone, COLOURS.near, "near the stop");
  band(D - zone, D, COLOURS.target, "target zone");
  band(D, GAUGE.dmax, COLOURS.past, "past the planned depth");
  for (let d = Math.ceil(GAUGE.dmin / 5) * 5; d <= GAUGE.dmax; d += 5) {
    el("line", { x1: GAUGE.x - 5, y1: gy(d), x2: GAUGE.x, y2: gy(d), stroke: "#aaa" }, svg);
    el("text", { x: GAUGE.x - 8, y: gy(d) + 4, "text-anchor": "end" }, svg, `${d}`);
  }
  el("line", { x1: GAUGE.x - 8, y1: gy(0), x2: GAUGE.x + GAUGE.w + 8, y2: gy(0), stroke: "#fff",
    "stroke-width": 2 }, svg);
  el("text", { x: GAUGE.x + GAUGE.w + 10, y: gy(0) + 4 }, svg, "entry");
  el("line", { x1: GAUGE.x - 8, y1: gy(D), x2: GAUGE.x + GAUGE.w + 8, y2: gy(D), stroke: "#fff",
    "stroke-width": 2 }, svg);
  el("text", { x: GAUGE.x + GAUGE.w + 10, y: gy(D) + 4 }, svg, `stop ${D.toFixed(1)}`);
  el("text", { x: 2, y: 12 }, svg, "depth [mm], + into bone");
  gauge.tip = el("polygon", { points: "0,0 -12,-7 -12,7", fill: "#fff", stroke: "#000",
    visibility: "hidden" }, svg);
  gauge.over = el("text", { x: GAUGE.x + GAUGE.w + 10, y: GAUGE.top - 6, visibility: "hidden" },
    svg, "");
  gauge.label = el("text", { x: 2, y: 325 }, svg, "depth —");
}

function updateGauge(g, zone) {
  if (!gauge.tip) return;
  const d = g.depth_mm;
  if (d === null || d === undefined) {
    setAttr(gauge.tip, "visibility", "hidden");
    setAttr(gauge.over, "visibility", "hidden");
    setText(gauge.label, "depth —");
    return;
  }
  const clamped = Math.min(GAUGE.dmax, Math.max(GAUGE.dmin, d));
  setAttr(gauge.tip, "transform", `translate(${GAUGE.x - 1},${gy(clamped)})`);
  setAttr(gauge.tip, "fill", g.valid ? (COLOURS[zone] || "#fff") : COLOURS.tracking_lost);
  setAttr(gauge.tip, "visibility", "visible");
  if (d !== clamped) { // out of the scale: say so, never pin silently
    setText(gauge.over, d < GAUGE.dmin ? `↑ ${d.toFixed(1)}` : `↓ ${d.toFixed(1)}`);
    setAttr(gauge.over, "y", d < GAUGE.dmin ? GAUGE.top - 6 : GAUGE.bottom + 12);
    setAttr(gauge.over, "visibility", "visible");
  } else {
    setAttr(gauge.over, "visibility", "hidden");
  }
  setText(gauge.label, `depth ${d.toFixed(1)} · remaining ${fmt(g.remaining_mm)}`);
}

// --- markers --------------------------------------------------------------------------------
const markerRows = new Map(); // role → {row, name, status, age, stale}
function updateMarkers(markers) {
  const body = document.querySelector("#markers tbody");
  for (const m of markers) {
    let r = markerRows.get(m.role);
    if (!r || !r.row.isConnected) {
      const row = document.createElement("tr");
      row.dataset.role = m.role;
      row.innerHTML = '<td class="name"></td><td class="status"></td><td class="age"></td><td class="stale"></td>';
      body.appendChild(row);
      r = { row, name: row.querySelector(".name"), status: row.querySelector(".status"),
        age: row.querySelector(".age"), stale: row.querySelector(".stale") };
      markerRows.set(m.role, r);
    }
    setText(r.name, `${m.role} (${m.name})`);
    setText(r.status, m.status);
    setText(r.age, m.age_ms === null ? "never" : `${Math.round(m.age_ms)} ms`);
    setText(r.stale, m.stale ? "STALE" : "");
    if (r.row.classList.contains("stale") !== m.stale) r.row.classList.toggle("stale", m.stale);
  }
}

// --- robot (robot mode): the supervisor's state and the operator's commands ----------------
function updateRobot(r) {
  if (!r) return;
  const box = $("robot");
  show("robot-state", r.state);
  show("robot-cause", r.cause ? `(${r.cause})` : "");
  if (box.className !== `robot ${r.state}`) box.className = `robot ${r.state}`;
  const ack = r.ack_action ? `acknowledge: ${r.ack_action}` : "nothing to acknowledge";
  if ($("btn-ack").title !== ack) $("btn-ack").title = ack;
}

function sendCommand(name) {
  const ws = station.ws;
  if (!ws || ws.readyState !== WebSocket.OPEN) {
    $("robot-result").textContent = `${name}: not sent (no link)`;
    return;
  }
  station.commandId += 1;
  ws.send(JSON.stringify({ type: "command", id: station.commandId, command: name }));
  $("robot-result").textContent = `${name}: sent…`;
}

function onCommandResult(msg) {
  station.results.push(msg);
  const after = msg.robot ? ` → ${msg.robot.state}` : "";
  $("robot-result").textContent = `${msg.command}: ${msg.ok ? "ok" : "refused"}${after} · ${msg.message}`;
  updateRobot(msg.robot);
}

for (const [id, name] of [["btn-hold", "hold"], ["btn-estop", "estop"], ["btn-abort", "abort"],
  ["btn-ack", "ack"], ["btn-start", "start"]]) {
  const b = $(id);
  if (b) b.addEventListener("click", () => sendCommand(name));
}

// --- latency: camera exposure → painted (dentnav bench navigate) ---------------------------
// The first requestAnimationFrame after a frame's DOM update runs in the rendering step that
// paints it (the views' own rAF draw, registered earlier, has drawn it by then).  Its time on
// the wall clock, performance.timeOrigin + performance.now(), against the server's
// time.time() exposure stamp: one clock, this machine's.  [seq, latency ms, painted ms, rAF ts]
// station.received: [exposure ms, arrived ms] when the message's handler started (the
// benchmark's drop causes and arrival jitter).
station.painted = [];
station.received = [];
function notePainted(msg, arrived) {
  const seq = msg.seq, exposure = msg.exposure_unix_ms;
  if (station.received.length < 100000) station.received.push([exposure, arrived]);
  requestAnimationFrame((ts) => {
    const now = performance.timeOrigin + performance.now();
    if (station.painted.length < 100000) station.painted.push([seq, now - exposure, now, ts]);
  });
}

// --- messages -------------------------------------------------------------------------------
function onHello(msg) {
  station.hello = msg;
  buildBullseye(msg.scene ? msg.scene.plan : null);
  buildGauge(msg);
  $("robot").hidden = msg.mode !== "robot";
  if (station.views) station.views.setScene(msg);
}

const figures = document.querySelector(".figures");
function onFrame(msg) {
  const arrived = performance.timeOrigin + performance.now();
  station.frame = msg;
  station.frames += 1;
  const now = performance.now();
  station.lastFrameAt = now;
  if (figures.classList.contains("nodata")) figures.classList.remove("nodata");
  station.times.push(now);
  while (station.times.length && now - station.times[0] > 1000) station.times.shift();
  const g = msg.guidance;
  show("lateral", fmt(g.lateral_mm));
  show("angle", fmt(g.angle_deg));
  show("depth", fmt(g.depth_mm));
  show("remaining", fmt(g.remaining_mm));
  const u = g.valid ? msg.uncertainty : null; // the bounds of a pose shown as current
  const pm = (v) => (u ? `± ${fmt(v, 2)}` : "");
  show("lateral-pm", pm(u && u.lateral_95_mm));
  show("depth-pm", pm(u && u.depth_95_mm));
  show("remaining-pm", pm(u && u.depth_95_mm));
  show("unc", u ? `lateral ${fmt(u.lateral_95_mm, 2)} · depth ${fmt(u.depth_95_mm, 2)} mm` : "—");
  show("gstatus", g.status);
  show("gage", fmt(g.age_ms, 0));
  show("zone", msg.zone || "—");
  const b = $("banner");
  setText(b, msg.banner.text);
  if (b.className !== `banner ${msg.banner.state}`) b.className = `banner ${msg.banner.state}`;
  show("step", msg.step || "—");
  show("seq", String(msg.seq));
  show("loop-hz", fmt(msg.loop_hz));
  show("fps", String(Math.max(0, station.times.length - 1)));
  updateMarkers(msg.markers);
  place(bull.tip, g.tip_path_mm ? g.tip_path_mm.slice(0, 2) : null,
    g.valid ? COLOURS[msg.banner.state] : COLOURS.tracking_lost);
  place(bull.line, g.apex_xy_mm);
  placeEllipse(g.tip_path_mm ? g.tip_path_mm.slice(0, 2) : null, u);
  updateGauge(g, msg.zone);
  updateRobot(msg.robot);
  if (msg.exposure_unix_ms !== undefined && msg.exposure_unix_ms !== null) notePainted(msg, arrived);
  if (station.views) station.views.setFrame(msg);
}

function connect() {
  const token = new URLSearchParams(location.search).get("token");
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const url = `${proto}//${location.host}/ws` + (token ? `?token=${encodeURIComponent(token)}` : "");
  const ws = new WebSocket(url);
  station.ws = ws;
  ws.onopen = () => { station.connected = true; $("conn").textContent = "live"; };
  // (the watchdog below turns "live" into "no data" when frames stop coming)
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (station.onMessage && station.onMessage(msg, ws)) return; // procedure.js
    if (msg.type === "hello") onHello(msg);
    else if (msg.type === "command_result") onCommandResult(msg);
    else if (msg.type === "frame") {
      onFrame(msg);
      ws.send(JSON.stringify({ type: "ack", seq: msg.seq })); // flow control: next frame please
    }
  };
  ws.onclose = () => {
    station.connected = false;
    station.reconnects += 1;
    $("reconnects").textContent = String(station.reconnects);
    $("conn").textContent = "reconnecting";
    const b = $("banner");
    b.textContent = "NO LINK";
    b.className = "banner tracking_lost";
    const delay = Math.min(2000, 250 * 2 ** Math.min(3, station.reconnects - 1));
    setTimeout(connect, delay);
  };
  ws.onerror = () => { /* onclose follows */ };
}

async function startViews() {
  try {
    const mod = await import("/static/views.js");
    station.views = mod.createViews($("views"), {
      top: $("ov-top"), front: $("ov-front"), lateral: $("ov-lateral"), "3d": $("ov-3d") },
      $("views-still"));
    $("webgl").textContent = `WebGL2: ok (three.js r${mod.REVISION})`;
    if (station.hello) station.views.setScene(station.hello);
  } catch (err) {
    $("webgl").textContent = `WebGL2: unavailable (${err && err.message ? err.message : err})`;
  }
}

// watchdog: a link that is open but silent (tracking loop stopped) must not look live
setInterval(() => {
  if (station.lastFrameAt === null || !station.connected) return;
  if (performance.now() - station.lastFrameAt > NO_DATA_MS) {
    const b = $("banner");
    b.textContent = "NO DATA";
    b.className = "banner tracking_lost";
    $("conn").textContent = "no data";
    document.querySelector(".figures").classList.add("nodata");
  } else if ($("conn").textContent === "no data") {
    $("conn").textContent = "live";
  }
}, 100);

connect();
// ?views=0: figures, target and gauge only (no WebGL; dentnav bench navigate --no-views)
if (new URLSearchParams(location.search).get("views") !== "0") startViews();
else $("webgl").textContent = "WebGL2: off (?views=0)";
