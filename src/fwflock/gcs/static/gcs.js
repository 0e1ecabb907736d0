// fwflock ground control station page: map, HUD, live charts and the operator's controls.
// Talks to the server over one WebSocket at /ws (protocol: docs/gcs.md). No build step.
"use strict";

const $ = (id) => document.getElementById(id);
const gcs = { hello: null, last: null, fps: 0, frames: 0, draws: 0, errors: [] };
window.gcs = gcs; // for the browser test and the curious

// --- connection --------------------------------------------------------------------------------
let ws = null;
function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${proto}://${location.host}/ws`);
  ws.onopen = () => setLink("connected", "#2e7d32");
  ws.onclose = (e) => { setLink(`closed (${e.code}${e.reason ? ": " + e.reason : ""})`, "#8e2b2b"); setTimeout(connect, 2000); };
  ws.onmessage = (e) => {
    const m = JSON.parse(e.data);
    if (m.type === "hello") onHello(m);
    else if (m.type === "state") onState(m);
    else if (m.type === "stick") onStick(m);
    else if (m.type === "error") showError(m.message);
  };
}
function setLink(text, color) { $("link").textContent = text; $("link").style.background = color; }
function send(msg) { if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(msg)); }
let errorTimer = null;
function showError(text) {
  gcs.errors.push(text);
  $("error").textContent = text; $("error").hidden = false;
  clearTimeout(errorTimer); errorTimer = setTimeout(() => { $("error").hidden = true; }, 4000);
}

// --- the operator's setpoints ------------------------------------------------------------------
const sp = { roll: 0, v: 15, touched: 0 };
function clamp(x, lo, hi) { return Math.min(hi, Math.max(lo, x)); }
function stepRoll(sign) {
  const h = gcs.hello; if (!h) return;
  sp.roll = clamp(Math.round((sp.roll + sign * h.roll_step_deg) * 1000) / 1000, -h.roll_bound_deg, h.roll_bound_deg);
  sp.touched = performance.now(); send({ type: "setpoint", roll_deg: sp.roll });
}
function stepSpeed(sign) {
  const h = gcs.hello; if (!h) return;
  sp.v = clamp(Math.round((sp.v + sign * h.speed_step) * 1000) / 1000, h.v_min, h.v_max);
  sp.touched = performance.now(); send({ type: "setpoint", airspeed: sp.v });
}
function level() { sp.roll = 0; sp.touched = performance.now(); send({ type: "level" }); }

const keys = {
  ArrowLeft: () => stepRoll(-1), ArrowRight: () => stepRoll(1),
  ArrowUp: () => stepSpeed(1), ArrowDown: () => stepSpeed(-1), " ": level,
  j: () => send({ type: "join" }), k: () => send({ type: "leave" }),
  p: () => send({ type: "pause", paused: !(gcs.last && gcs.last.paused) }), r: () => send({ type: "reset" }),
};
document.addEventListener("keydown", (e) => {
  if (e.target.tagName === "SELECT" || e.target.tagName === "INPUT") return;
  const f = keys[e.key]; if (f) { e.preventDefault(); f(); }
});
$("roll-left").onclick = () => stepRoll(-1); $("roll-right").onclick = () => stepRoll(1);
$("slower").onclick = () => stepSpeed(-1); $("faster").onclick = () => stepSpeed(1);
$("level").onclick = level;
$("join").onclick = () => send({ type: "join" }); $("leave").onclick = () => send({ type: "leave" });
$("pause").onclick = keys.p; $("reset").onclick = keys.r;
$("take").onclick = () => send({ type: "take_control" });
$("force").onclick = () => send({ type: "take_control", force: true });
$("release").onclick = () => send({ type: "release" });
// The holder's page says it is alive; a silent holder gets the failsafe after hello.stick_timeout.
setInterval(() => { if (gcs.hello && gcs.last && gcs.last.holder === gcs.hello.client) send({ type: "heartbeat" }); }, 1000);
$("time-factor").onchange = (e) => send({ type: "time_factor", value: Number(e.target.value) });
$("controller").onchange = (e) => send({ type: "controller", name: e.target.value });

// --- messages ----------------------------------------------------------------------------------
function onHello(h) {
  gcs.hello = h;
  $("warn-d").textContent = h.collision_distance;
  fillSelect($("time-factor"), h.time_factors.map((f) => [String(f), `${f}×`]));
  fillSelect($("controller"), h.controllers.map((c) => [c, c]));
  makeCharts(h);
  trails.clear();
  // On a MAVLink squad the companions fly the followers and the vehicles keep their own clock.
  for (const el of document.querySelectorAll(".sim-only")) el.hidden = h.backend === "mavlink";
}

// Options built as elements, never as HTML: the names come from the server.
function fillSelect(select, options) {
  select.replaceChildren(...options.map(([value, text]) => { const o = document.createElement("option"); o.value = value; o.textContent = text; return o; }));
}

// Every change of holder is announced to every page.
function onStick(m) {
  gcs.sticks = (gcs.sticks || 0) + 1;
  const h = gcs.hello; if (!h) return;
  if (m.previous === h.client && m.holder !== h.client) showError(`you no longer hold the stick: ${m.reason}`);
  else showNotice(m.reason);
}
let noticeTimer = null;
function showNotice(text) {
  $("notice").textContent = text; $("notice").hidden = false;
  clearTimeout(noticeTimer); noticeTimer = setTimeout(() => { $("notice").hidden = true; }, 5000);
}

const history = { t: [], rho: new Map(), gap: [], lastStep: -1 };
const HISTORY = 300; // decision steps kept in the charts
function onState(m) {
  const h = gcs.hello; if (!h) return;
  if (gcs.last && m.step < gcs.last.step) { trails.clear(); resetHistory(); } // a reset
  gcs.last = m; gcs.frames++;
  if (performance.now() - sp.touched > 1500) { sp.roll = m.command[0]; sp.v = m.command[1]; }
  const hold = m.holder === h.client;
  $("role").textContent = hold ? "you hold the stick" : m.holder === null ? "watching (nobody holds the stick)" : `watching (page ${m.holder} holds the stick)`;
  for (const el of document.querySelectorAll(".controls button, .controls select")) el.disabled = !hold && el.id !== "take" && el.id !== "force";
  $("take").hidden = hold; $("release").hidden = !hold; $("force").hidden = hold || m.holder === null;
  $("failsafe").hidden = m.failsafe === null; $("failsafe").textContent = m.failsafe ? `FAILSAFE: ${m.failsafe}` : "";
  const L = m.leader, deg = 180 / Math.PI;
  $("roll-sp").textContent = m.command[0].toFixed(1); $("roll").textContent = (L[3] * deg).toFixed(1);
  $("v-sp").textContent = m.command[1].toFixed(1); $("v").textContent = L[4].toFixed(1);
  $("squad").textContent = `${m.followers.length} followers, ${m.controller_name}${m.shield ? `, shield on (${m.shielded.length} now)` : ""}${m.links ? `, ${m.links}` : ""}`;
  $("time").textContent = `${m.t.toFixed(1)} s (step ${m.step})${m.paused ? ", paused" : ""}`;
  $("factor").textContent = `${m.time_factor}×`;
  $("time-factor").value = String(m.time_factor);
  $("controller").value = m.controller;
  $("pause").textContent = m.paused ? "resume" : "pause";
  $("gap").textContent = m.min_distance === null ? "–" : `${m.min_distance.toFixed(1)} m`;
  const b = m.budget;
  const lag = b.behind_s >= 1 ? `, ${b.behind_s.toFixed(1)} s behind` : "";
  const lost = b.dropped_s > 0 ? `, ${b.dropped_s.toFixed(1)} s dropped` : "";
  $("budget").textContent = `${b.step_ms_mean.toFixed(1)} ms of ${b.budget_ms.toFixed(0)} ms (max ${b.step_ms_max.toFixed(1)}), late ${b.late_steps}${lag}${lost}`;
  $("warning").hidden = !m.collision;
  trails.add(m);
  if (m.step !== history.lastStep) { history.lastStep = m.step; addHistory(m); }
}

// --- map ---------------------------------------------------------------------------------------
const canvas = $("map"), ctx = canvas.getContext("2d");
const cam = { x: 0, y: 0, scale: 1.2, drag: null }; // scale in px per m
const COLORS = ["#4fc3f7", "#ffb74d", "#81c784", "#e57373", "#ba68c8", "#fff176", "#4db6ac", "#f06292",
  "#9575cd", "#aed581", "#ff8a65", "#90a4ae", "#64b5f6", "#dce775", "#a1887f", "#4dd0e1", "#f48fb1", "#ffd54f",
  "#7986cb", "#c5e1a5"];
const TRAIL_S = 30; // seconds of simulated flight behind each UAV
const trails = {
  byId: new Map(), lead: [],
  clear() { this.byId.clear(); this.lead = []; },
  add(m) {
    const keep = (tr) => { while (tr.length && tr[0][2] < m.t - TRAIL_S) tr.shift(); };
    this.lead.push([m.leader[0], m.leader[1], m.t]); keep(this.lead);
    const seen = new Set();
    for (const f of m.followers) {
      seen.add(f[0]);
      if (!this.byId.has(f[0])) this.byId.set(f[0], []);
      const tr = this.byId.get(f[0]); tr.push([f[1], f[2], m.t]); keep(tr);
    }
    for (const id of [...this.byId.keys()]) if (!seen.has(id)) this.byId.delete(id);
  },
};
function toScreen(x, y) { return [canvas.width / 2 + (x - cam.x) * cam.scale, canvas.height / 2 - (y - cam.y) * cam.scale]; }
function resize() {
  const r = canvas.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
  canvas.width = Math.max(1, Math.round(r.width * dpr)); canvas.height = Math.max(1, Math.round(r.height * dpr));
}
window.addEventListener("resize", resize);
canvas.addEventListener("wheel", (e) => { e.preventDefault(); zoom(e.deltaY < 0 ? 1.15 : 1 / 1.15); }, { passive: false });
canvas.addEventListener("mousedown", (e) => { cam.drag = [e.clientX, e.clientY, cam.x, cam.y]; });
window.addEventListener("mouseup", () => { cam.drag = null; });
window.addEventListener("mousemove", (e) => {
  if (!cam.drag) return;
  $("follow").checked = false; // dragging pans the map and stops following the leader
  const dpr = window.devicePixelRatio || 1;
  cam.x = cam.drag[2] - (e.clientX - cam.drag[0]) * dpr / cam.scale;
  cam.y = cam.drag[3] + (e.clientY - cam.drag[1]) * dpr / cam.scale;
});
function zoom(f) { cam.scale = clamp(cam.scale * f, 0.05, 20); }
$("zoom-in").onclick = () => zoom(1.25); $("zoom-out").onclick = () => zoom(0.8);

function glyph(x, y, psi, color, size) {
  const [sx, sy] = toScreen(x, y);
  ctx.save(); ctx.translate(sx, sy); ctx.rotate(-psi); // world y is up, screen y is down
  ctx.beginPath(); ctx.moveTo(size, 0); ctx.lineTo(-size * 0.7, size * 0.6); ctx.lineTo(-size * 0.35, 0);
  ctx.lineTo(-size * 0.7, -size * 0.6); ctx.closePath();
  ctx.fillStyle = color; ctx.fill(); ctx.restore();
}
function polyline(pts, color) {
  if (pts.length < 2) return;
  ctx.beginPath();
  pts.forEach(([x, y], i) => { const [sx, sy] = toScreen(x, y); if (i) ctx.lineTo(sx, sy); else ctx.moveTo(sx, sy); });
  ctx.strokeStyle = color; ctx.lineWidth = 1.2; ctx.stroke();
}
function scaleBar() {
  const target = canvas.width / 6 / cam.scale; // metres for ~1/6 of the width
  const p = Math.pow(10, Math.floor(Math.log10(target)));
  const m = [1, 2, 5, 10].map((k) => k * p).filter((v) => v <= target).pop() || p;
  const px = m * cam.scale, x0 = 16, y0 = canvas.height - 18;
  ctx.strokeStyle = "#dde3ea"; ctx.lineWidth = 2; ctx.beginPath();
  ctx.moveTo(x0, y0 - 5); ctx.lineTo(x0, y0); ctx.lineTo(x0 + px, y0); ctx.lineTo(x0 + px, y0 - 5); ctx.stroke();
  ctx.fillStyle = "#dde3ea"; ctx.font = `${12 * (window.devicePixelRatio || 1)}px system-ui`;
  ctx.fillText(`${m} m`, x0 + px + 6, y0);
}
let fpsCount = 0, fpsAt = performance.now();
function draw() {
  requestAnimationFrame(draw);
  if (canvas.width !== Math.round(canvas.getBoundingClientRect().width * (window.devicePixelRatio || 1))) resize();
  ctx.fillStyle = "#0b1015"; ctx.fillRect(0, 0, canvas.width, canvas.height);
  const m = gcs.last, h = gcs.hello;
  if (m && h) {
    const L = m.leader;
    if ($("follow").checked) { cam.x = L[0]; cam.y = L[1]; }
    const [lx, ly] = toScreen(L[0], L[1]);
    ctx.beginPath(); // the [d1, d2] annulus around the leader
    ctx.arc(lx, ly, h.d2 * cam.scale, 0, 2 * Math.PI); ctx.arc(lx, ly, h.d1 * cam.scale, 0, 2 * Math.PI, true);
    ctx.fillStyle = "rgba(76, 175, 80, 0.16)"; ctx.fill("evenodd");
    ctx.strokeStyle = "rgba(76, 175, 80, 0.6)"; ctx.lineWidth = 1; ctx.stroke();
    polyline(trails.lead, "rgba(255,255,255,0.5)");
    for (const [id, tr] of trails.byId) polyline(tr, COLORS[id % COLORS.length] + "88");
    const size = 9 * (window.devicePixelRatio || 1);
    for (const f of m.followers) {
      glyph(f[1], f[2], f[3], COLORS[f[0] % COLORS.length], size);
      if (m.shielded.includes(f[0])) { // the shield flew this follower in the last step
        const [sx, sy] = toScreen(f[1], f[2]);
        ctx.beginPath(); ctx.arc(sx, sy, size * 1.6, 0, 2 * Math.PI); ctx.strokeStyle = "#ff5252"; ctx.lineWidth = 2; ctx.stroke();
      }
    }
    glyph(L[0], L[1], L[2], "#ffffff", size * 1.3);
    scaleBar();
    gcs.draws++;
  }
  fpsCount++;
  const now = performance.now();
  if (now - fpsAt >= 1000) { gcs.fps = (fpsCount * 1000) / (now - fpsAt); fpsCount = 0; fpsAt = now; }
}

// --- charts (uPlot) ----------------------------------------------------------------------------
let rhoChart = null, gapChart = null;
function chartWidth(id) { return Math.max(200, $(id).getBoundingClientRect().width); }
function makeCharts(h) {
  if (rhoChart) rhoChart.destroy();
  if (gapChart) gapChart.destroy();
  resetHistory();
  const fol = [...Array(h.max_followers).keys()].map((i) => ({ label: `f${i}`, stroke: COLORS[i % COLORS.length], width: 1.2, spanGaps: false, points: { show: false } }));
  rhoChart = new uPlot({
    title: "ρ: distance to the leader [m]", width: chartWidth("chart-rho"), height: 180,
    scales: { x: { time: false } }, legend: { show: false },
    axes: [{ label: "time [s]" }, { label: "ρ [m]" }],
    series: [{}, { label: "d1", stroke: "#4caf50", dash: [4, 4], points: { show: false } }, { label: "d2", stroke: "#4caf50", dash: [4, 4], points: { show: false } }, ...fol],
    bands: [{ series: [2, 1], fill: "rgba(76,175,80,0.15)" }],
  }, [[], [], [], ...fol.map(() => [])], $("chart-rho"));
  gapChart = new uPlot({
    title: "closest pair of followers [m]", width: chartWidth("chart-gap"), height: 180,
    scales: { x: { time: false } }, legend: { show: false },
    axes: [{ label: "time [s]" }, { label: "distance [m]" }],
    series: [{}, { label: "closest pair", stroke: "#1565c0", width: 1.5, points: { show: false } }, { label: `${h.collision_distance} m`, stroke: "#c62828", dash: [4, 4], points: { show: false } }],
  }, [[], [], []], $("chart-gap"));
}
function resetHistory() { history.t = []; history.rho = new Map(); history.gap = []; history.lastStep = -1; }
function addHistory(m) {
  const h = gcs.hello; if (!rhoChart) return;
  history.t.push(m.t);
  const now = new Map(m.followers.map((f, i) => [f[0], m.rho[i]]));
  for (let i = 0; i < h.max_followers; i++) {
    if (!history.rho.has(i)) history.rho.set(i, new Array(history.t.length - 1).fill(null));
    history.rho.get(i).push(now.has(i) ? now.get(i) : null);
  }
  history.gap.push(m.min_distance);
  if (history.t.length > HISTORY) { history.t.shift(); history.gap.shift(); for (const a of history.rho.values()) a.shift(); }
  const n = history.t.length;
  rhoChart.setData([history.t, new Array(n).fill(h.d1), new Array(n).fill(h.d2), ...[...Array(h.max_followers).keys()].map((i) => history.rho.get(i))]);
  gapChart.setData([history.t, history.gap, new Array(n).fill(h.collision_distance)]);
}
window.addEventListener("resize", () => {
  if (rhoChart) rhoChart.setSize({ width: chartWidth("chart-rho"), height: 180 });
  if (gapChart) gapChart.setSize({ width: chartWidth("chart-gap"), height: 180 });
});

resize();
connect();
requestAnimationFrame(draw);
