// cueball serve: the page. Plain JS over the JSON API (docs/serve.md); nothing is fetched
// from anywhere but this server. window.cueballApp exposes the state (the browser test reads it).
"use strict";

const COLORS = { cv: "#e07a5f", oracle: "#3d405b", fc: "#81b29a", oc: "#1d6fd1" };
const PALETTE = ["#1d6fd1", "#8e44ad", "#16a085", "#d35400"];
const FORCE_PER_PX = 400; // newtons per world px of drag

const S = {
  info: null, world: null, picture: null, rollout: null, frame: 0, playing: false,
  plan: null, target: null, targetBall: null, drag: null, released: null, firstPicture: null,
  image: null, busy: 0, suggested: [], epoch: 0, // epoch: bumped per world; late answers are dropped
};
window.cueballApp = S;

const $ = (id) => document.getElementById(id);
const canvas = $("table");
const ctx = canvas.getContext("2d");

async function api(path, body) {
  const opts = body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  };
  S.busy += 1;
  document.body.dataset.busy = "1";
  try {
    const res = await fetch(path, opts);
    const data = await res.json();
    if (!res.ok) throw new Error(data.error || res.statusText);
    return data;
  } finally {
    S.busy -= 1;
    if (!S.busy) document.body.dataset.busy = "";
  }
}

function status(text) { $("status").textContent = text; }

// world px <-> canvas px
function toCanvas(p) {
  const pic = S.picture;
  return [(p[0] - pic.origin[0]) / pic.pixel_size, (p[1] - pic.origin[1]) / pic.pixel_size];
}
function toWorld(x, y) {
  const pic = S.picture;
  return [pic.origin[0] + x * pic.pixel_size, pic.origin[1] + y * pic.pixel_size];
}
function ballCanvasXY(i) { // page coordinates of ball i's centre (for tests)
  const [x, y] = toCanvas(S.world.positions[i]);
  const r = canvas.getBoundingClientRect();
  return [r.left + x * r.width / canvas.width, r.top + y * r.height / canvas.height];
}
S.ballCanvasXY = ballCanvasXY;
S.worldToPage = (p) => { // page coordinates of a world point (for tests)
  const [x, y] = toCanvas(p);
  const r = canvas.getBoundingClientRect();
  return [r.left + x * r.width / canvas.width, r.top + y * r.height / canvas.height];
};
function eventXY(ev) {
  const r = canvas.getBoundingClientRect();
  return [(ev.clientX - r.left) * canvas.width / r.width, (ev.clientY - r.top) * canvas.height / r.height];
}

function rgb(c) { return `rgb(${c.map((v) => Math.round(v * 255)).join(",")})`; }
function colorOf(name) {
  const m = S.info.models.find((x) => x.name === name);
  if (!m) return "#999";
  if (COLORS[m.name]) return COLORS[m.name];
  const learned = S.info.models.filter((x) => x.learned).map((x) => x.name);
  return m.kind === "fc" ? COLORS.fc : PALETTE[learned.indexOf(name) % PALETTE.length];
}

function positionsAt(traj, t) { return traj[Math.min(t, traj.length - 1)]; }

function drawPath(traj, ball, upto, color, width, dash) {
  ctx.save();
  ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash || []);
  ctx.beginPath();
  let started = false;
  for (let t = 0; t <= Math.min(upto, traj.length - 1); t++) {
    const p = traj[t][ball];
    if (p[0] === null) break;
    const [x, y] = toCanvas(p);
    if (started) ctx.lineTo(x, y); else { ctx.moveTo(x, y); started = true; }
  }
  ctx.stroke();
  ctx.restore();
}

function drawBall(p, r, fill, stroke, dash) {
  if (p[0] === null) return;
  const [x, y] = toCanvas(p);
  ctx.save();
  ctx.beginPath();
  ctx.arc(x, y, r / S.picture.pixel_size, 0, 2 * Math.PI);
  if (fill) { ctx.fillStyle = fill; ctx.fill(); }
  if (stroke) { ctx.setLineDash(dash || []); ctx.lineWidth = 2.5; ctx.strokeStyle = stroke; ctx.stroke(); }
  ctx.restore();
}

function draw() {
  if (!S.world || !S.image) return;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.drawImage(S.image, 0, 0);
  const w = S.world, t = S.frame;
  if (S.plan) {
    for (const path of S.plan.last_generation) drawPath(path.map((p) => [p]), 0, 1e9, "rgba(90,90,90,0.35)", 1);
  }
  if (S.target) {
    const [x, y] = toCanvas(S.target);
    ctx.save(); ctx.fillStyle = "#d62828"; ctx.font = "22px sans-serif"; ctx.textAlign = "center";
    ctx.textBaseline = "middle"; ctx.fillText("\u2605", x, y); ctx.restore();
  }
  const R = S.rollout;
  const truth = R ? positionsAt(R.truth, t) : w.positions;
  if (R) {
    for (let b = 0; b < w.radii.length; b++) drawPath(R.truth, b, t, rgb(w.ball_colors[b]), 2);
    for (const [name, traj] of Object.entries(R.imagined)) {
      for (let b = 0; b < w.radii.length; b++) drawPath(traj, b, t, colorOf(name), 2, [6, 4]);
    }
  }
  for (let b = 0; b < w.radii.length; b++) drawBall(truth[b], w.radii[b], rgb(w.ball_colors[b]));
  if (S.targetBall !== null) drawBall(w.positions[S.targetBall], w.radii[S.targetBall] + 6, null, "#d62828", [4, 3]);
  if (R) {
    for (const [name, traj] of Object.entries(R.imagined)) {
      const p = positionsAt(traj, t);
      for (let b = 0; b < w.radii.length; b++) drawBall(p[b], w.radii[b], null, colorOf(name), [5, 3]);
    }
  }
  if (S.drag && S.drag.to) {
    const [x0, y0] = toCanvas(w.positions[S.drag.ball]);
    ctx.save(); ctx.strokeStyle = "#d62828"; ctx.lineWidth = 3;
    ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(S.drag.to[0], S.drag.to[1]); ctx.stroke();
    ctx.fillStyle = "#d62828"; ctx.font = "13px sans-serif";
    ctx.fillText(`${Math.round(dragForce().mag / 1000)} kN`, S.drag.to[0] + 8, S.drag.to[1] - 8);
    ctx.restore();
  }
  if (S.firstPicture === null) {
    S.firstPicture = performance.now();
    api("/api/timing", { first_picture_ms: S.firstPicture }).catch(() => {});
  }
  drawPositions(); drawError();
}

function drawPositions() {
  const body = $("positions").querySelector("tbody");
  const R = S.rollout;
  if (!R) { body.innerHTML = "<tr><td>push a ball to see the rollouts</td></tr>"; return; }
  const rows = ["<tr><th>ball</th><th>truth (x, y)</th>" + Object.keys(R.imagined).map(
    (n) => `<th><span class="swatch" style="background:${colorOf(n)}"></span>${n} (x, y) / error</th>`).join("") + "</tr>"];
  const truth = positionsAt(R.truth, S.frame);
  for (let b = 0; b < truth.length; b++) {
    let row = `<tr><td>${b}</td><td class="truth">${fmt(truth[b])}</td>`;
    for (const traj of Object.values(R.imagined)) {
      const p = positionsAt(traj, S.frame)[b];
      const e = p[0] === null ? "-" : Math.hypot(p[0] - truth[b][0], p[1] - truth[b][1]).toFixed(1);
      row += `<td class="imagined">${fmt(p)} / ${e}</td>`;
    }
    rows.push(row + "</tr>");
  }
  body.innerHTML = rows.join("");
}
function fmt(p) { return p[0] === null ? "-" : `${p[0].toFixed(1)}, ${p[1].toFixed(1)}`; }

function drawError() {
  const c = $("error"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const R = S.rollout;
  if (!R || !R.error_px) return;
  const series = Object.entries(R.error_px);
  const n = R.truth.length - 1;
  const top = Math.max(10, ...series.flatMap(([, e]) => e.filter((v) => v !== null)));
  const L = 36, B = 20, W = c.width - L - 6, H = c.height - B - 6;
  g.strokeStyle = "#999"; g.beginPath(); g.moveTo(L, 6); g.lineTo(L, 6 + H); g.lineTo(L + W, 6 + H); g.stroke();
  g.fillStyle = "#555"; g.font = "11px sans-serif";
  g.fillText(top.toFixed(0), 2, 14); g.fillText("0", 24, 6 + H); g.fillText(`frame ${n}`, L + W - 50, c.height - 4);
  for (const [name, e] of series) {
    g.strokeStyle = colorOf(name); g.lineWidth = 2; g.beginPath();
    e.forEach((v, t) => { if (v === null) return; const x = L + W * t / Math.max(1, n), y = 6 + H * (1 - v / top); t ? g.lineTo(x, y) : g.moveTo(x, y); });
    g.stroke();
    g.fillStyle = colorOf(name); g.fillText(name, L + 4, 16 + 12 * series.findIndex((s) => s[0] === name));
  }
  const x = L + W * S.frame / Math.max(1, n);
  g.strokeStyle = "#d62828"; g.lineWidth = 1; g.beginPath(); g.moveTo(x, 6); g.lineTo(x, 6 + H); g.stroke();
}

// -- glimpses -------------------------------------------------------------------------------
let glimpseTimer = null;
function requestGlimpses() {
  clearTimeout(glimpseTimer);
  glimpseTimer = setTimeout(loadGlimpses, 120);
}
async function loadGlimpses() {
  const R = S.rollout;
  const learned = R && Object.keys(R.imagined).find((n) => S.info.models.find((m) => m.name === n && m.learned));
  if (!learned) {
    $("glimpses").innerHTML = `<p class='hint'>${R ? "tick a learned model to see its glimpses" : "push a ball (or plan) to see the glimpses"}</p>`;
    return;
  }
  const traj = R.imagined[learned].slice(0, S.frame + 1);
  if (traj.some((f) => f.some((p) => p[0] === null))) return;
  const frame = S.frame, epoch = S.epoch;
  try {
    const g = await api("/api/glimpses", { world: R.world, model: learned, positions: traj });
    if (frame !== S.frame || epoch !== S.epoch || R !== S.rollout) return;
    $("glimpse-model").textContent = `${learned} (${g.kind.toUpperCase()})`;
    $("glimpses").innerHTML = g.balls.map((imgs, b) => `<div class="ball">ball ${b} ` +
      imgs.map((src, k) => `<img alt="ball ${b} frame ${frame - imgs.length + 1 + k}" src="${src}">`).join("") + "</div>").join("");
  } catch (err) { status(err.message); }
}

// -- player ---------------------------------------------------------------------------------
function setFrame(t) {
  S.frame = t;
  $("frame").value = t;
  $("frame-label").textContent = `frame ${t}`;
  draw();
  requestGlimpses();
}
function play() {
  if (!S.rollout) return;
  S.playing = true; $("play").textContent = "pause";
  if (S.frame >= S.rollout.truth.length - 1) setFrame(0);
  const tick = () => {
    if (!S.playing || !S.rollout) return;
    if (S.frame >= S.rollout.truth.length - 1) { S.playing = false; $("play").textContent = "play"; return; }
    setFrame(S.frame + 1);
    setTimeout(() => requestAnimationFrame(tick), 1000 / 30);
  };
  requestAnimationFrame(tick);
}
function meanError(traj, truth) { // per frame, the mean distance over balls (px)
  return truth.map((tr, t) => {
    const d = tr.map((q, b) => { const p = traj[t][b]; return p[0] === null ? null : Math.hypot(p[0] - q[0], p[1] - q[1]); });
    return d.includes(null) ? null : d.reduce((a, v) => a + v, 0) / d.length;
  });
}
function showRollout(rollout) {
  if (!rollout.error_px) {
    rollout.error_px = Object.fromEntries(Object.entries(rollout.imagined).map(([n, tr]) => [n, meanError(tr, rollout.truth)]));
  }
  S.rollout = rollout;
  $("frame").max = rollout.truth.length - 1;
  S.playing = false;
  setFrame(0);
  play();
}

// -- world ----------------------------------------------------------------------------------
async function loadWorld(seed) {
  const body = { family: $("family").value, balls: Number($("balls").value), seed };
  status("drawing a world...");
  S.playing = false; $("play").textContent = "play";
  const epoch = ++S.epoch;
  try {
    const rec = await api("/api/world", body);
    if (epoch !== S.epoch) return;
    S.world = rec.world; S.picture = rec.picture; S.rollout = null; S.plan = null;
    S.target = null; S.targetBall = null; S.suggested = rec.suggested;
    $("seed").value = rec.seed;
    $("push-ball").max = rec.balls - 1;
    if (Number($("push-ball").value) >= rec.balls) $("push-ball").value = 0;
    canvas.width = rec.picture.width; canvas.height = rec.picture.height;
    for (const box of document.querySelectorAll("#models input")) box.checked = rec.suggested.includes(box.value);
    const img = new Image();
    img.onload = () => { S.image = img; draw(); setFrame(0); status(`${rec.family}, ${rec.balls} ball(s), seed ${rec.seed}: drag from a ball to push it`); };
    img.src = rec.picture.png;
    $("plan-result").textContent = "";
  } catch (err) { status(err.message); }
}

function ballAt(x, y) {
  const p = toWorld(x, y);
  return S.world.positions.findIndex((q, i) => Math.hypot(q[0] - p[0], q[1] - p[1]) <= S.world.radii[i]);
}

function dragForce() {
  const b = S.world.positions[S.drag.ball], p = toWorld(...S.drag.to);
  const dx = p[0] - b[0], dy = p[1] - b[1], len = Math.hypot(dx, dy) || 1;
  const [lo, hi] = S.info.force_range;
  const mag = Math.min(hi, Math.max(lo, len * FORCE_PER_PX));
  return { force: [dx / len * mag, dy / len * mag], mag };
}

canvas.addEventListener("mousedown", (ev) => {
  if (!S.world) return;
  if (S.rollout) { // back to the world at rest: the balls are where they are hit-tested
    S.playing = false; $("play").textContent = "play"; S.rollout = null; setFrame(0);
  }
  const [x, y] = eventXY(ev);
  const b = ballAt(x, y);
  S.drag = b >= 0 ? { ball: b, from: [x, y], to: null } : null;
  if (b < 0) { // a target point
    S.target = toWorld(x, y); S.plan = null; draw();
  }
});
canvas.addEventListener("mousemove", (ev) => {
  if (!S.drag) return;
  const [x, y] = eventXY(ev);
  if (Math.hypot(x - S.drag.from[0], y - S.drag.from[1]) > 4) { S.drag.to = [x, y]; draw(); }
});
window.addEventListener("mouseup", async () => {
  const d = S.drag;
  S.drag = null;
  if (!d) return;
  if (!d.to) { // a click on a ball: the target ball (intercept) or object ball (pot)
    S.targetBall = d.ball === Number($("push-ball").value) ? null : d.ball; draw(); return;
  }
  S.drag = d; const { force } = dragForce(); S.drag = null;
  const models = [...document.querySelectorAll("#models input:checked")].map((x) => x.value);
  if (!models.length) { status("tick at least one predictor"); draw(); return; }
  S.released = performance.now(); S.plan = null;
  status("imagining...");
  const epoch = S.epoch;
  try {
    const r = await api("/api/imagine", { world: S.world, ball: d.ball, force, frames: Number($("frames").value), models });
    if (epoch !== S.epoch) return; // a new world was drawn meanwhile
    showRollout(r);
    const shown = performance.now() - S.released;
    status(`push ${Math.round(Math.hypot(...force))} N on ball ${d.ball}: ${r.frames} frames, shown ${shown.toFixed(0)} ms after release`);
    api("/api/timing", { push_shown_ms: shown }).catch(() => {});
  } catch (err) { status(err.message); draw(); }
});

$("plan").addEventListener("click", async () => {
  if (!S.world) return;
  const task = $("task").value, ball = Number($("push-ball").value);
  const body = { world: S.world, task, ball, model: $("planner").value };
  const needs = S.info.task_needs[task];
  if (needs.includes("target_ball")) {
    if (S.targetBall === null) { $("plan-result").textContent = "click another ball first"; return; }
    body.target_ball = S.targetBall;
  }
  if (needs.includes("target")) {
    if (!S.target) { $("plan-result").textContent = "click the table to set a target first"; return; }
    body.target = S.target;
  }
  $("plan-result").textContent = "planning...";
  const epoch = S.epoch;
  try {
    const p = await api("/api/plan", body);
    if (epoch !== S.epoch) return; // a new world was drawn meanwhile
    S.plan = p;
    const sc = p.score;
    const hits = p.thresholds.map((th) => `${sc["hit_" + th] ? "hit" : "miss"} at ${th} px`).join(", ");
    $("plan-result").textContent = `${task} planned with ${p.model} in ${p.seconds.toFixed(1)} s, push ${Math.round(p.magnitude)} N: ${p.outcome} (${hits})`;
    showRollout({ world: S.world, truth: p.truth, imagined: { [p.model]: p.chosen_imagined }, error_px: null });
  } catch (err) { $("plan-result").textContent = err.message; }
});

$("frame").addEventListener("input", (ev) => { S.playing = false; $("play").textContent = "play"; setFrame(Number(ev.target.value)); });
$("play").addEventListener("click", () => { if (S.playing) { S.playing = false; $("play").textContent = "play"; } else play(); });
$("new-world").addEventListener("click", () => loadWorld(Number($("seed").value)));
$("random-world").addEventListener("click", () => loadWorld(null));

async function start() {
  try {
    S.info = await api("/api/info");
  } catch (err) { status(err.message); return; }
  $("family").innerHTML = S.info.families.map((f) => `<option>${f}</option>`).join("");
  $("task").innerHTML = S.info.tasks.map((t) => `<option>${t}</option>`).join("");
  $("balls").max = S.info.limits.max_balls;
  $("frames").max = S.info.limits.max_frames;
  $("models").innerHTML = S.info.models.map((m) =>
    `<label><input type="checkbox" value="${m.name}"><span class="swatch" style="background:${colorOf(m.name)}"></span>${m.name}</label>`).join("");
  $("planner").innerHTML = S.info.models.map((m) => `<option>${m.name}</option>`).join("");
  const first = S.info.models.find((m) => m.learned);
  if (first) $("planner").value = first.name;
  if (S.info.results) $("results-link").hidden = false;
  await loadWorld(Number($("seed").value));
}
start();
