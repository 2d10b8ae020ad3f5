// The G2P view: the leg, its joint angles, activations, belt travel and power, from the
// daemon's telemetry (server-sent events on /events) or from a recorded run (/run), and the
// session's attempt table and reward (/session). Angles in degrees, belt travel in mm
// (backward positive), power in W, times in s since the run's first tick.
"use strict";

const WINDOW_S = 10;          // live plots show the last WINDOW_S seconds
const TRAIL_S = 1;            // the ankle's path drawn behind the leg, s
const SESSION_POLL_MS = 1000; // how often a live view re-reads the session folder
const LIVE = "";              // the run picker's value for the telemetry stream
const COLOURS = { hip: "#1f4e79", knee: "#2e8b57", act: ["#c0392b", "#8e44ad", "#d68910"],
                  belt: "#34495e", power: "#7f8c8d", desired: "#aaaaaa" };

// What a test (or a curious person, in the console) can read: the messages received, the
// samples drawn, how many of them carried desired angles, and for each drawn sample its run's time `t_s` (s), the time from its
// publication (the telemetry's `ts`, the daemon's wall clock) to the end of the frame that
// drew it, ms, and that end (this page's Date.now(), the same machine's wall clock), ms.
const stats = { received: 0, drawn: 0, frames: 0, missed: 0, desired: 0, t_s: [],
                latencies_ms: [], drawn_at_ms: [] };
window.g2pView = { stats };

let config = null;
let live = emptyTrace("");   // the telemetry of the run in progress
let recorded = null;         // the run picked from the session, with its cursor
let pending = [];            // samples received and not drawn yet
let dirty = true;
let chosenRun = LIVE;
let session = null;

function emptyTrace(runId) {
  return { runId, state: "", nTicks: 0, tick: [], t: [], hip: [], knee: [], desHip: [],
           desKnee: [], belt: [], act: [[], [], []], power: [] };
}

function numberOrNaN(v) { return v === null || v === undefined ? NaN : v; }

// ---- telemetry -------------------------------------------------------------------------

function onSample(m) {
  stats.received += 1;
  stats.missed = m.missed;
  if (m.run_id !== live.runId) live = emptyTrace(m.run_id);
  live.state = m.state;
  live.nTicks = m.n_ticks;
  if (m.hip_deg !== undefined && m.tick !== live.tick[live.tick.length - 1]) {
    live.tick.push(m.tick); live.t.push(m.t_s);
    live.hip.push(m.hip_deg); live.knee.push(m.knee_deg);
    live.desHip.push(numberOrNaN(m.des_hip_deg)); live.desKnee.push(numberOrNaN(m.des_knee_deg));
    if (m.des_hip_deg !== undefined) stats.desired += 1;
    live.belt.push(m.treadmill_mm);
    for (let i = 0; i < 3; i++) live.act[i].push(m.activations[i]);
    live.power.push(m.power_w[0] + m.power_w[1] + m.power_w[2]);
    pending.push(m);
  }
  if (chosenRun === LIVE) dirty = true;
}

// ---- drawing ---------------------------------------------------------------------------

function frame() {
  if (dirty) {
    draw();
    dirty = false;
    stats.frames += 1;
    const now = Date.now();
    for (const m of pending) {
      stats.t_s.push(m.t_s);
      stats.latencies_ms.push(now - m.ts * 1000);
      stats.drawn_at_ms.push(now);
      stats.drawn += 1;
    }
    pending = [];
  }
  requestAnimationFrame(frame);
}

function draw() {
  const showingLive = chosenRun === LIVE;
  if (!showingLive && recorded === null) return;
  const trace = showingLive ? live : recorded.trace;
  const n = trace.t.length;
  const at = showingLive ? n - 1 : recorded.cursor;
  const tNow = at >= 0 ? trace.t[at] : 0;
  const span = showingLive ? [Math.max(0, tNow - WINDOW_S), Math.max(WINDOW_S, tNow)]
                           : [trace.t[0] || 0, trace.t[n - 1] || 1];
  const cursor = showingLive ? null : tNow;
  drawLeg(trace, at);
  plot("angles", trace.t, span, cursor, "joint angles, deg (dashed: desired)", [
    { name: "hip", v: trace.hip, colour: COLOURS.hip },
    { name: "knee", v: trace.knee, colour: COLOURS.knee },
    { name: "hip desired", v: trace.desHip, colour: COLOURS.hip, dash: [5, 4] },
    { name: "knee desired", v: trace.desKnee, colour: COLOURS.knee, dash: [5, 4] }]);
  plot("activations", trace.t, span, cursor, "activations", [
    { name: "m0", v: trace.act[0], colour: COLOURS.act[0] },
    { name: "m1", v: trace.act[1], colour: COLOURS.act[1] },
    { name: "m2", v: trace.act[2], colour: COLOURS.act[2] }], [0, 1]);
  plot("belt", trace.t, span, cursor, "belt travel, mm",
       [{ name: "belt", v: trace.belt, colour: COLOURS.belt }]);
  plot("power", trace.t, span, cursor, "power, W (three motors)",
       [{ name: "power", v: trace.power, colour: COLOURS.power }]);
  showWhere(trace, at, showingLive);
}

function showWhere(trace, at, showingLive) {
  const status = document.getElementById("status");
  if (showingLive) {
    status.textContent = trace.runId
      ? `run ${trace.runId} ${trace.state}, tick ${(trace.tick[at] ?? 0) + 1}/${trace.nTicks}` +
        `, missed ${stats.missed}`
      : "live: waiting for a run";
    document.getElementById("where").textContent = "";
  } else {
    status.textContent = `recorded run ${recorded.runId}`;
    document.getElementById("where").textContent =
      `tick ${at + 1}/${trace.t.length}, t ${trace.t[at].toFixed(2)} s`;
  }
}

function drawLeg(trace, at) {
  const canvas = document.getElementById("leg");
  const g = canvas.getContext("2d");
  const w = canvas.width, h = canvas.height;
  const scene = session && session.kind && !["treadmill", "babble"].includes(session.kind)
    ? "air" : "treadmill";
  const hipHeight = config.hip_height_m[scene];
  const reach = config.thigh_m + config.shank_m;
  const scale = (h - 30) / (hipHeight + 0.08);   // px per m
  const ox = w / 2, oy = 20;                       // the hip, px
  const px = (x, y) => [ox + x * scale, oy - y * scale];
  g.clearRect(0, 0, w, h);
  // the belt, its marks moving with the logged travel (backward: to the left)
  const beltY = oy + hipHeight * scale;
  g.fillStyle = "#ddd";
  g.fillRect(0, beltY, w, 8);
  const travel = at >= 0 ? trace.belt[at] / 1000 : 0;
  g.fillStyle = "#888";
  for (let x = -reach * 2; x <= reach * 2; x += 0.05) {
    const shifted = ((x - travel) % (reach * 4) + reach * 6) % (reach * 4) - reach * 2;
    g.fillRect(ox + shifted * scale, beltY, 2, 8);
  }
  if (at < 0) return;
  // the ankle's path over the last second
  g.strokeStyle = "#c0392b";
  g.lineWidth = 1.5;
  g.beginPath();
  let first = true;
  for (let k = 0; k <= at; k++) {
    if (trace.t[k] < trace.t[at] - TRAIL_S) continue;
    const [, ankle] = joints(trace.hip[k], trace.knee[k]);
    const [x, y] = px(ankle[0], ankle[1]);
    if (first) { g.moveTo(x, y); first = false; } else g.lineTo(x, y);
  }
  g.stroke();
  if (Number.isFinite(trace.desHip[at]) && Number.isFinite(trace.desKnee[at])) {
    drawSegments(g, px, trace.desHip[at], trace.desKnee[at], "rgba(120,120,120,0.45)", 9);
  }
  drawSegments(g, px, trace.hip[at], trace.knee[at], COLOURS.hip, 7);
}

// The knee's and the ankle's positions, m, the hip at (0, 0): an angle of 0 straight down,
// positive anticlockwise, the knee's angle relative to the thigh (host_learner/animation/leg.py).
function joints(hipDeg, kneeDeg) {
  const q1 = hipDeg * Math.PI / 180, q12 = q1 + kneeDeg * Math.PI / 180;
  const knee = [config.thigh_m * Math.sin(q1), -config.thigh_m * Math.cos(q1)];
  return [knee, [knee[0] + config.shank_m * Math.sin(q12), knee[1] - config.shank_m * Math.cos(q12)]];
}

function drawSegments(g, px, hipDeg, kneeDeg, colour, width) {
  const [knee, ankle] = joints(hipDeg, kneeDeg);
  const points = [px(0, 0), px(knee[0], knee[1]), px(ankle[0], ankle[1])];
  g.strokeStyle = colour;
  g.lineWidth = width;
  g.lineCap = "round";
  g.beginPath();
  g.moveTo(...points[0]);
  g.lineTo(...points[1]);
  g.lineTo(...points[2]);
  g.stroke();
  g.fillStyle = colour;
  for (const [x, y] of points) { g.beginPath(); g.arc(x, y, width * 0.8, 0, 2 * Math.PI); g.fill(); }
}

// Lines of `series` over time `t` (s) between span[0] and span[1], y fitted to what is
// shown unless `fixed` gives the range; a vertical line at `cursor` (s) when it is a number.
function plot(id, t, span, cursor, title, series, fixed) {
  const canvas = document.getElementById(id);
  const g = canvas.getContext("2d");
  const w = canvas.width, h = canvas.height, left = 44, right = 8, top = 16, bottom = 14;
  g.clearRect(0, 0, w, h);
  let lo = Infinity, hi = -Infinity;
  if (fixed) [lo, hi] = fixed;
  else {
    for (const s of series) {
      for (let k = 0; k < t.length; k++) {
        const v = s.v[k];
        if (t[k] >= span[0] && Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
      }
    }
    if (!Number.isFinite(lo)) { lo = 0; hi = 1; }
    if (hi - lo < 1e-6) { lo -= 1; hi += 1; }
    const pad = (hi - lo) * 0.05;
    lo -= pad; hi += pad;
  }
  const x = (s) => left + (s - span[0]) / (span[1] - span[0]) * (w - left - right);
  const y = (v) => top + (hi - v) / (hi - lo) * (h - top - bottom);
  g.fillStyle = "#444";
  g.font = "11px system-ui, sans-serif";
  g.fillText(title, left, 11);
  let keyX = left + g.measureText(title).width + 16;
  for (const s of series) {
    if (s.dash) continue;  // a desired line shares its measured line's colour
    g.fillStyle = s.colour;
    g.fillText(s.name, keyX, 11);
    keyX += g.measureText(s.name).width + 10;
  }
  g.fillStyle = "#444";
  const digits = hi - lo < 10 ? 2 : 0;
  const label = (v) => (Number(v.toFixed(digits)) === 0 ? 0 : v).toFixed(digits);  // no "-0"
  g.fillText(label(hi), 2, top + 8);
  g.fillText(label(lo), 2, h - bottom);
  g.fillText(`${span[0].toFixed(1)} s`, left, h - 2);
  g.fillText(`${span[1].toFixed(1)} s`, w - right - 36, h - 2);
  g.strokeStyle = "#ddd";
  g.lineWidth = 1;
  g.strokeRect(left, top, w - left - right, h - top - bottom);
  for (const s of series) {
    g.strokeStyle = s.colour;
    g.lineWidth = 1.5;
    g.setLineDash(s.dash || []);
    g.beginPath();
    let drawing = false;
    for (let k = 0; k < t.length; k++) {
      const v = s.v[k];
      if (t[k] < span[0] || !Number.isFinite(v)) { drawing = false; continue; }
      if (drawing) g.lineTo(x(t[k]), y(v)); else { g.moveTo(x(t[k]), y(v)); drawing = true; }
    }
    g.stroke();
  }
  g.setLineDash([]);
  if (typeof cursor === "number") {
    g.strokeStyle = "#000";
    g.beginPath(); g.moveTo(x(cursor), top); g.lineTo(x(cursor), h - bottom); g.stroke();
  }
}

// ---- the session -----------------------------------------------------------------------

async function readSession() {
  const reply = await fetch("/session");
  const state = await reply.json();
  if (!reply.ok || state.waiting) {
    document.getElementById("session-name").textContent =
      state.waiting ? `waiting for ${state.waiting}` : state.error;
    return;
  }
  session = state;
  document.getElementById("session-name").textContent =
    `session ${state.name} (${state.kind}, rig ${state.rig})`;
  document.getElementById("reward").textContent = state.best_mm === null
    ? (state.rewards_mm.length ? "" : "no attempts yet")
    : `reward so far: best ${state.best_mm.toFixed(1)} mm over ${state.rewards_mm.length} attempts`;
  drawRewards(state.rewards_mm, state.best_mm);
  fillTable(state);
  fillPicker(state.runs);
}

function drawRewards(rewards, best) {
  const canvas = document.getElementById("rewards");
  const g = canvas.getContext("2d");
  const w = canvas.width, h = canvas.height;
  g.clearRect(0, 0, w, h);
  if (!rewards.length) return;
  const top = Math.max(best, ...rewards, 1e-9);
  const bar = (w - 10) / rewards.length;
  g.fillStyle = "#1f4e79";
  rewards.forEach((r, i) => {
    const bh = Math.max(0, r) / top * (h - 16);
    g.fillRect(5 + i * bar, h - 2 - bh, Math.max(1, bar - 2), bh);
  });
  g.fillStyle = "#444";
  g.font = "11px system-ui, sans-serif";
  g.fillText(`reward per attempt, mm (best ${best.toFixed(1)})`, 5, 11);
}

function fillTable(state) {
  const table = document.getElementById("attempts");
  table.tHead.innerHTML = "";
  const head = table.tHead.insertRow();
  for (const c of state.columns) head.appendChild(document.createElement("th")).textContent = c;
  const body = table.tBodies[0];
  body.innerHTML = "";
  for (const row of state.rows) {
    const tr = body.insertRow();
    const runId = runOfRow(state, row);
    tr.dataset.run = runId;
    if (runId === chosenRun) tr.className = "chosen";
    for (const cell of row) tr.insertCell().textContent = cell === null ? "-" : String(cell);
    tr.addEventListener("click", () => choose(runId));
  }
}

// The run_id a table row is about: an attempt's, or an air run's (its second column).
function runOfRow(state, row) {
  if (state.columns[0] === "attempt") {
    const run = state.runs.find((r) => r.label === `attempt ${row[0]}`);
    return run ? run.run_id : "";
  }
  return row[1];
}

function fillPicker(runs) {
  const picker = document.getElementById("run");
  const wanted = (config.live ? [LIVE] : []).concat(runs.map((r) => r.run_id));
  const have = Array.from(picker.options, (o) => o.value);
  if (wanted.join("\n") === have.join("\n")) return;
  picker.innerHTML = "";
  if (config.live) picker.add(new Option("live telemetry", LIVE));
  for (const r of runs) picker.add(new Option(`${r.label} (${r.run_id})`, r.run_id));
  picker.value = chosenRun;
}

async function choose(runId) {
  chosenRun = runId;
  recorded = null;
  document.getElementById("run").value = runId;
  for (const tr of document.getElementById("attempts").tBodies[0].rows) {
    tr.className = tr.dataset.run === runId ? "chosen" : "";
  }
  const scrub = document.getElementById("scrub");
  if (runId === LIVE) {
    scrub.disabled = true;
    dirty = true;
    return;
  }
  const reply = await fetch(`/run?id=${encodeURIComponent(runId)}`);
  const run = await reply.json();
  if (!reply.ok) { document.getElementById("where").textContent = run.error; return; }
  recorded = { runId, cursor: 0, trace: {
    runId, tick: run.t_s.map((_, k) => k), t: run.t_s, hip: run.hip_deg, knee: run.knee_deg,
    desHip: run.des_hip_deg.map(numberOrNaN), desKnee: run.des_knee_deg.map(numberOrNaN),
    belt: run.belt_mm, act: run.activations, power: run.power_w } };
  scrub.max = String(run.t_s.length - 1);
  scrub.value = "0";
  scrub.disabled = false;
  dirty = true;
}

// ---- start -----------------------------------------------------------------------------

async function start() {
  config = await (await fetch("/config")).json();
  document.getElementById("run").addEventListener("change", (e) => choose(e.target.value));
  document.getElementById("scrub").addEventListener("input", (e) => {
    recorded.cursor = Number(e.target.value);
    dirty = true;
  });
  if (config.live) {
    const events = new EventSource("/events");
    events.onmessage = (e) => onSample(JSON.parse(e.data));
    window.setInterval(() => {
      const now = Date.now(), recent = stats.drawn_at_ms.filter((t) => t > now - 1000).length;
      document.getElementById("rate").textContent = `${recent} samples/s`;
    }, 1000);
  }
  if (config.session) {
    await readSession();
    if (config.live) window.setInterval(readSession, SESSION_POLL_MS);
    else if (session && session.runs.length) {
      const firstAttempt = session.runs.find((r) => r.label.startsWith("attempt")) || session.runs[0];
      await choose(firstAttempt.run_id);
    }
  } else {
    document.querySelector("aside").hidden = true;  // telemetry only: no session to show
  }
  requestAnimationFrame(frame);
}

start();
