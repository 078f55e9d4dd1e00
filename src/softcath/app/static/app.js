// softcath teleoperation page: connects to the server's WebSocket, draws the
// state it streams, and sends the operator's commands (stick, target, E-stop,
// reset) plus a heartbeat every 0.1 s — if the heartbeats stop for longer than
// the server's silence time, the server vents every muscle.

import { View3D } from "./view3d.js";
import { FrontView } from "./front.js";
import { StickPad, FULL } from "./stick.js";
import { Gauges } from "./gauges.js";
import { CameraView } from "./camera.js";

const $ = id => document.getElementById(id);
const fmt = (v, d = 2) => (v === null || v === undefined ? "–" : v.toFixed(d));
const SECTORS = ["S1 (R–G)", "S2 (G–B)", "S3 (B–R)"];

// Everything a test or a curious user may want to read, in one place.
const S = (window.softcath = {
  config: null, workspace: null, state: null, connected: false,
  fps: 0, streamHz: 0, rttMs: null, framesDrawn: 0, statesReceived: 0, frameGaps: 0,
  lastSent: null, errors: [], gamepad: null, view: null, front: null, inputDelaysMs: [],
  cameraFrame: null, cameraImages: 0, cameraTargetSent: null, clicksTaken: 0, clicksRefused: 0,
  // true once every view a click can aim at has stayed in its place for a moment
  settled: () => front.place.settled() && camera.place.settled(),
});

const view = (S.view = new View3D($("view3d")));
// A click on a view that was moving on the page (a banner had just pushed it) sets
// no target: the point under the pointer is not the point the operator aimed at.
function clickRefused(what) {
  S.clicksRefused += 1;
  flash(`The ${what} moved as you clicked (a message appeared above it): no target was set — click again`);
}
const front = (S.front = new FrontView($("front"), (x, y) => {
  if (S.config && S.config.mode === "replay") return;
  S.clicksTaken += 1;
  send({ type: "target", x_mm: Math.round(x * 100) / 100, y_mm: Math.round(y * 100) / 100 });
}, () => { if (!(S.config && S.config.mode === "replay")) clickRefused("front view"); }));
const gauges = new Gauges($("gauges"));
// A click on the camera image: a target where the endoscopist points (pixels; the
// server turns them into the front-view point at the model's tip height).
const camera = (S.camera = new CameraView($("camera"), (u, v) => {
  S.clicksTaken += 1;
  S.cameraTargetSent = [Math.round(u * 100) / 100, Math.round(v * 100) / 100];
  send({ type: "camera_target", u_px: S.cameraTargetSent[0], v_px: S.cameraTargetSent[1] });
}, () => clickRefused("camera image")));
const pad = new StickPad($("stick"), $("stick-knob"), $("stick-ghost"), (x, y, ts) => pushStick(x, y, ts));

// ------------------------------------------------------------------ connection
let ws = null;
let lastFrame = null;
const token = new URLSearchParams(location.search).get("token");

function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const q = token ? `?token=${encodeURIComponent(token)}` : "";
  ws = new WebSocket(`${proto}://${location.host}/ws${q}`);
  ws.onopen = () => { S.connected = true; lastFrame = null; refreshBanner(); };
  ws.onmessage = e => onMessage(JSON.parse(e.data));
  ws.onclose = () => {
    S.connected = false;
    refreshBanner();
    setTimeout(connect, 1000);
  };
  ws.onerror = () => {};
}

function send(msg) {
  if (ws && ws.readyState === WebSocket.OPEN) { ws.send(JSON.stringify(msg)); return true; }
  return false;
}

function onMessage(msg) {
  if (msg.type === "state") {
    if (lastFrame !== null && msg.frame > lastFrame + 1) S.frameGaps += msg.frame - lastFrame - 1;
    lastFrame = msg.frame;
    S.state = msg;
    S.statesReceived += 1;
    view.setState(msg);
    front.setState(msg);
    dirty = true;
  } else if (msg.type === "hello") {
    setup(msg.config, msg.workspace);
  } else if (msg.type === "pong") {
    if (msg.t_ms) S.rttMs = performance.now() - msg.t_ms;
  } else if (msg.type === "error") {
    S.errors.push(msg);
    if (S.errors.length > 50) S.errors.shift();
    flash(`${msg.command || "command"} refused: ${msg.detail}`);
  }
}

function setup(config, workspace) {
  S.config = config;
  S.workspace = workspace;
  view.setDesign(config.design);
  front.setDesign(config.design);
  front.setWorkspace(workspace);
  gauges.setDesign(config.design);
  $("chip-backend").textContent = `back-end: ${config.backend}`;
  const cam = config.camera || null;
  $("camera-panel").hidden = !cam;
  document.querySelector("main.grid").classList.toggle("with-camera", !!cam);
  camera.setConfig(cam);
  if (cam) pollCamera();
  $("chip-mode").textContent = config.mode;
  const replay = config.mode === "replay";
  document.body.classList.toggle("replay-mode", replay);
  $("replay").hidden = !replay;
  refreshBanner();
}

// ------------------------------------------------------------------ commands
function pushStick(x, y, timeStamp) {
  if (S.config && S.config.mode === "replay") return;
  x = Math.max(-FULL, Math.min(FULL, Math.round(x)));
  y = Math.max(-FULL, Math.min(FULL, Math.round(y)));
  if (S.lastSent && S.lastSent[0] === x && S.lastSent[1] === y) return;
  S.lastSent = [x, y];
  // t_ms: when the input happened (ms since the epoch) — the server measures
  // from it to the moment the set-points reach the back-end.
  const now = performance.now();
  const ts = timeStamp > 0 && timeStamp <= now + 1 && now - timeStamp < 10000 ? timeStamp : now;
  const t = performance.timeOrigin + ts;
  // How long the input waited in the browser before this handler ran (ms).
  S.inputDelaysMs.push(now - ts);
  if (S.inputDelaysMs.length > 500) S.inputDelaysMs.shift();
  send({ type: "stick", x, y, t_ms: Math.round(t * 1000) / 1000 });
  $("readout-stick").textContent = `stick ${x}, ${y}`;
}
S.pushStick = pushStick;

async function post(path) {
  // The E-stop must get through even when the WebSocket is down — and when it does
  // not (401 token, 403 origin, 429, 500 back-end), the operator must see it.
  let r;
  try { r = await fetch(path, { method: "POST" }); } catch (e) {
    flash(`${path} did not reach the server: ${e}`, "bad");
    return false;
  }
  if (r.ok) return true;
  let detail = "";
  try { detail = (await r.json()).detail || ""; } catch (e) { detail = r.statusText; }
  flash(`${path} refused — HTTP ${r.status}${detail ? ": " + String(detail).slice(0, 160) : ""}`, "bad");
  return false;
}
S.post = post;

// The camera's image: fetched at the camera's image rate (the server keeps only the
// newest, so a slow page skips images and never queues them).
let cameraTimer = null;
async function pollCamera() {
  clearTimeout(cameraTimer);
  const cam = S.config && S.config.camera;
  if (!cam) return;
  const t0 = performance.now();
  try {
    const r = await fetch("/api/camera.jpg", { cache: "no-store" });
    if (r.ok) {
      const meta = JSON.parse(r.headers.get("X-Softcath-Camera") || "{}");
      const blob = await r.blob();
      if (meta.frame !== S.cameraFrame) {
        camera.setImage(await createImageBitmap(blob), meta);
        S.cameraFrame = meta.frame;
        S.cameraImages += 1;
      }
    }
  } catch (e) { /* the banner already says when the server is gone */ }
  cameraTimer = setTimeout(pollCamera, Math.max(10, 1000 / cam.image_hz - (performance.now() - t0)));
}

$("btn-loop").addEventListener("click", () => {
  const on = !(S.state && S.state.servo && S.state.servo.closed_loop);
  send({ type: "closed_loop", on });
});

$("btn-estop").addEventListener("click", () => { if (!send({ type: "estop" })) post("/api/estop"); });
$("btn-reset").addEventListener("click", () => {
  S.lastSent = null;
  pad.set(0, 0);
  if (!send({ type: "reset" })) post("/api/reset");
});

setInterval(() => send({ type: "heartbeat" }), 100);
setInterval(() => send({ type: "ping", t_ms: performance.now() }), 1000);
document.addEventListener("visibilitychange", () => {
  if (document.hidden) pad.set(0, 0);  // a hidden page should not hold the tip deflected
});

// ------------------------------------------------------------------ keyboard
// Arrows move the stick at full scale per 0.5 s (Shift: a quarter of that); it
// stays where it is left. Space centres it, Esc vents.
const keys = new Set();
let kb = null;
window.addEventListener("keydown", e => {
  if (e.target && (e.target.tagName === "INPUT" || e.target.tagName === "SELECT")) return;
  if (e.key.startsWith("Arrow")) {
    if (!keys.size) kb = { v: (S.lastSent || [0, 0]).slice(), t: e.timeStamp };
    keys.add(e.key);
    e.preventDefault();
  } else if (e.key === " ") {
    pushStick(0, 0, e.timeStamp); pad.set(0, 0); e.preventDefault();
  } else if (e.key === "Escape") {
    if (!send({ type: "estop" })) post("/api/estop");
  }
});
window.addEventListener("keyup", e => keys.delete(e.key));
window.addEventListener("blur", () => keys.clear());

function keyboardTick(now, shift) {
  if (!keys.size || !kb) return;
  const dt = Math.max(0, Math.min(0.1, (now - kb.t) / 1000));
  kb.t = now;
  const rate = (shift ? 0.25 : 1) * 2 * FULL;
  const dx = (keys.has("ArrowRight") ? 1 : 0) - (keys.has("ArrowLeft") ? 1 : 0);
  const dy = (keys.has("ArrowUp") ? 1 : 0) - (keys.has("ArrowDown") ? 1 : 0);
  kb.v[0] = Math.max(-FULL, Math.min(FULL, kb.v[0] + dx * rate * dt));
  kb.v[1] = Math.max(-FULL, Math.min(FULL, kb.v[1] + dy * rate * dt));
  pad.set(Math.round(kb.v[0]), Math.round(kb.v[1]), now);  // the knob moves with the keys
}
let shiftDown = false;
window.addEventListener("keydown", e => { shiftDown = e.shiftKey; });
window.addEventListener("keyup", e => { shiftDown = e.shiftKey; });

// ------------------------------------------------------------------ gamepad
// Polled every frame (the Gamepad API has no events for axes). Left stick:
// axes 0/1 (up is negative there); a 10 % dead zone; button 1 (B) vents.
let gpLast = null, gpButton = false;
function gamepadTick() {
  const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()) : [];
  const gp = pads.find(p => p && p.connected !== false && p.axes && p.axes.length >= 2);
  S.gamepad = gp ? gp.id : null;
  $("readout-pad").textContent = `gamepad: ${gp ? gp.id : "none"}`;
  if (!gp) { gpLast = null; return; }
  let ax = gp.axes[0], ay = -gp.axes[1];
  if (Math.hypot(ax, ay) < 0.1) { ax = 0; ay = 0; }
  const v = [Math.round(ax * FULL), Math.round(ay * FULL)];
  if (!gpLast || v[0] !== gpLast[0] || v[1] !== gpLast[1]) {
    if (gpLast !== null || v[0] || v[1]) pad.set(v[0], v[1], gp.timestamp || performance.now());
    gpLast = v;
  }
  const b = gp.buttons && gp.buttons[1] && gp.buttons[1].pressed;
  if (b && !gpButton) send({ type: "estop" });
  gpButton = !!b;
}

// ------------------------------------------------------------------ replay bar
let seeking = false;
$("rp-play").addEventListener("click", () => {
  const playing = S.state && S.state.replay && S.state.replay.playing;
  send({ type: "replay", action: playing ? "pause" : "play" });
});
$("rp-seek").addEventListener("input", () => { seeking = true; });
$("rp-seek").addEventListener("change", e => {
  seeking = false;
  send({ type: "replay", action: "seek", time_s: parseFloat(e.target.value) });
});
$("rp-speed").addEventListener("change", e => send({ type: "replay", action: "speed", speed: parseFloat(e.target.value) }));

// ------------------------------------------------------------------ banner
let flashText = null, flashUntil = 0, flashCls = "warn";
function flash(text, cls = "warn") {
  flashText = text; flashCls = cls; flashUntil = performance.now() + (cls === "bad" ? 10000 : 4000);
  refreshBanner();
}

function refreshBanner() {
  const b = $("banner");
  const st = S.state;
  let text = null, cls = "";
  // A failed HTTP E-stop is the most urgent news: it goes above everything else.
  if (flashText && flashCls === "bad" && performance.now() < flashUntil) { text = flashText; cls = "bad"; }
  else if (!S.connected) text = "No connection to the softcath server — retrying…";
  else if (st && st.link === "lost" && st.step >= 0) text = "Link to the back-end LOST — set-points cannot reach the valves";
  else if (st && st.link === "lost") text = "Waiting for the control loop's first step…";
  else if (st && st.estop_pending) {
    // What the device reports, not what was sent: the vent is asked for, not yet confirmed.
    text = "E-STOP SENT — the device has not confirmed the vent yet (the server keeps asserting it)";
  } else if (st && st.estop) {
    text = st.vent_reason === "silence"
      ? `VENTED: no command from any page for ${S.config ? S.config.silence_s : "?"} s — press Reset to resume`
      : "E-STOP: every muscle vented — press Reset to resume";
  } else if (st && st.servo && st.servo.error) {
    text = `CAMERA STOPPED: ${st.servo.error} — the closed loop holds, then follows the model alone`;
  } else if (st && st.servo && st.servo.closed_loop && st.servo.tracking === "lost") {
    // What the controller does without the mark (docs/closed-loop.md): hold, then open loop.
    text = st.servo.mode === "open_loop_fallback"
      ? "TRACKING LOST — the camera does not see the tip mark: following the target on the model alone (open loop)"
      : "TRACKING LOST — the camera does not see the tip mark: holding the last pressures";
    cls = "warn";
  } else if (st && st.servo && st.servo.closed_loop && st.servo.camera_slow) {
    text = `CAMERA TOO SLOW for the closed loop (${st.servo.camera_hz.toFixed(0)} frames a second; ` +
      "it needs 20): holding the last pressures until the frames come on time";
    cls = "warn";
  } else if (st && st.recording && st.recording.state === "retrying") {
    text = `RECORDING STALLED: ${st.recording.error} — ${st.recording.rows_pending} steps waiting` +
      (st.recording.rows_dropped ? `, ${st.recording.rows_dropped} dropped` : "");
    cls = "warn";
  } else if (flashText && performance.now() < flashUntil) { text = flashText; cls = flashCls; }
  else if (S.config && S.config.mode === "replay" && S.config.replay) {
    const r = S.config.replay;
    text = `Replay of ${r.path}, session ${r.session_id} (recorded ${r.started_utc})`; cls = "info";
  }
  b.hidden = text === null;
  b.className = "banner " + cls;
  if (text !== null) b.textContent = text;
  if (!S.connected) {
    // Without the server nothing is known of the link: never leave a stale "ok" up.
    const link = $("chip-link");
    link.textContent = "link: unknown";
    link.className = "chip bad";
  }
  const wsChip = $("chip-ws");
  wsChip.textContent = S.connected ? "server: connected" : "server: disconnected";
  wsChip.className = "chip " + (S.connected ? "ok" : "bad");
}

// The recording is never lost without the page saying so: the chip names its state
// and counts every dropped step; a stalled writer also raises the banner.
function showRecording(r) {
  const chip = $("chip-rec");
  chip.hidden = !r;
  if (!r) return;
  const dropped = r.rows_dropped ? ` · ${r.rows_dropped} dropped` : "";
  chip.textContent = r.state === "retrying" ? `rec: RETRYING${dropped}` : `rec: ${r.state}${dropped}`;
  chip.className = "chip " + (r.state === "ok" ? "ok" : "bad");
  chip.title = r.error ? `session recording: ${r.error}` : `session recording: ${r.rows_written} steps written`;
}

// The closed loop: the toggle says what a click does, the line under the image what
// the loop is doing and where the camera sees the tip.
function showServo(sv, measured) {
  if (!sv) return;
  const btn = $("btn-loop");
  btn.textContent = sv.closed_loop ? "Open the loop" : "Close the loop";
  btn.classList.toggle("on", sv.closed_loop);
  const where = measured && measured[0] !== null ? `${fmt(measured[0])}, ${fmt(measured[1])} mm` : "not seen";
  $("readout-camera").textContent =
    `${sv.closed_loop ? "closed loop" : "open loop"} (${sv.mode.replace(/_/g, " ")}) · tracking ${sv.tracking}` +
    ` · ${sv.camera_hz.toFixed(0)} fps · tip ${where}`;
}

// ------------------------------------------------------------------ drawing
let dirty = false;
let fpsCount = 0, stCount = 0, fpsT0 = performance.now(), stAt0 = 0;

function updateNumbers(st) {
  $("num-target").textContent = st.target_mm[0] === null ? "–" : `${fmt(st.target_mm[0])}, ${fmt(st.target_mm[1])} mm`;
  $("num-reached").textContent = st.reached_mm[0] === null ? "–" :
    `${fmt(st.reached_mm[0])}, ${fmt(st.reached_mm[1])} mm${st.clamped ? " (moved onto the workspace edge)" : ""}`;
  const tip = st.tip_mm;
  const tipText = tip[0] === null ? "–" : `${fmt(tip[0])}, ${fmt(tip[1])}, ${fmt(tip[2])} mm`;
  $("num-tip").textContent = tipText;
  const pr = st.predicted_tip_mm;
  $("num-pred").textContent = !pr || pr[0] === null ? "–" : `${fmt(pr[0])}, ${fmt(pr[1])}, ${fmt(pr[2])} mm`;
  $("readout-tip").textContent = tip[0] === null ? "tip — mm" :
    `tip  x ${fmt(tip[0])}  y ${fmt(tip[1])}  z ${fmt(tip[2])} mm`;
  $("num-sector").textContent = st.sector === null ? "–" : (SECTORS[st.sector] || String(st.sector));
  $("num-flags").textContent = st.flags.length ? st.flags.join(", ") : "none";
  gauges.update(st.pressures_kpa, st.measured_kpa);
  if (st.stick) pad.showServer(st.stick[0], st.stick[1]); else pad.showServer(0, 0);
  const link = $("chip-link");
  link.textContent = `link: ${st.link}`;
  link.className = "chip " + (st.link === "ok" ? "ok" : "bad");
  showRecording(st.recording);
  showServo(st.servo, st.measured_tip_mm);
  $("btn-estop").classList.toggle("engaged", !!st.estop || !!st.estop_pending);
  refreshBanner();
  if (st.replay) {
    const r = st.replay;
    const seek = $("rp-seek");
    seek.max = String(r.duration_s);
    if (!seeking) seek.value = String(r.time_s);
    $("rp-time").textContent = `${r.time_s.toFixed(1)} / ${r.duration_s.toFixed(1)} s`;
    $("rp-play").textContent = r.playing ? "Pause" : "Play";
  }
}

function frame(now) {
  gamepadTick();
  keyboardTick(now, shiftDown);
  view.draw();
  front.draw();
  if (S.config && S.config.camera) camera.draw(S.state && S.state.servo);
  if (dirty && S.state) { updateNumbers(S.state); dirty = false; }
  S.framesDrawn += 1;
  fpsCount += 1;
  if (now - fpsT0 >= 1000) {
    S.fps = (fpsCount * 1000) / (now - fpsT0);
    S.streamHz = ((S.statesReceived - stAt0) * 1000) / (now - fpsT0);
    fpsCount = 0; fpsT0 = now; stAt0 = S.statesReceived;
    $("chip-perf").textContent = `${S.fps.toFixed(0)} fps · ${S.streamHz.toFixed(0)} Hz` +
      (S.rttMs === null ? "" : ` · rtt ${S.rttMs.toFixed(1)} ms`);
    refreshBanner();
  }
  requestAnimationFrame(frame);
}

connect();
requestAnimationFrame(frame);
