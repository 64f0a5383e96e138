// gaitforge browser viewer: draws what the bridge (viewer/web.py) sends over /ws.
// Messages are described in viewer/web_protocol.py. World frame: the field's, metres, z up.
import * as THREE from 'three';
import { OrbitControls } from './vendor/three/OrbitControls.js';

// Field dimensions the monitor header does not carry (SimSpark's soccer defaults), metres.
const PENALTY_LENGTH_M = 1.8;
const PENALTY_EXTRA_WIDTH_M = 3.9; // penalty area width = this + GoalWidth
const LINE_WIDTH_M = 0.06;
const APRON_M = 2.5; // grass drawn beyond the touch and goal lines
const FOLLOW_HEIGHT_M = 0.3;
const SKY_HORIZON = 0xcfdde6; // the sky's lowest colour, also the fog's: the ground fades into it

const $ = (id) => document.getElementById(id);

// ------------------------------------------------------------------ state visible to tests

const state = {
  connected: false,        // websocket to the bridge open AND (live) the bridge connected to the server
  bridgeConnected: false,  // websocket to the bridge open
  source: null,            // "live" | "log"
  name: null,
  detail: 'connecting',
  sceneId: 0,
  parts: 0,
  robotCount: 0,
  robots: [],              // [{index, side, unum, type, torso: [x, y, z], yaw_deg}]
  ball: null,
  gameTime: null,
  playMode: null,
  half: null,
  teamLeft: null, teamRight: null, scoreLeft: 0, scoreRight: 0,
  replay: null,            // {t_s, duration_s, index, frames, playing, speed}
  framesReceived: 0,
  framesRendered: 0,
  lastError: null,
  cameraMode: 'overview',
  held: false,             // hold(): frames are kept back, the view stands still
};

// ------------------------------------------------------------------ three.js setup

const canvas = $('view');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
renderer.shadowMap.enabled = true;
renderer.shadowMap.type = THREE.PCFShadowMap;

const scene = new THREE.Scene();
scene.background = skyTexture();
scene.fog = new THREE.Fog(SKY_HORIZON, 30, 110);

const camera = new THREE.PerspectiveCamera(42, 1, 0.05, 400);
camera.up.set(0, 0, 1);
camera.position.set(0, -21, 13);
const controls = new OrbitControls(camera, canvas);
controls.target.set(0, 0, 0);
controls.maxPolarAngle = Math.PI * 0.495; // stay above the grass
controls.minDistance = 0.6;
controls.maxDistance = 90;
controls.update();

scene.add(new THREE.HemisphereLight(0xdfeeff, 0x3a5a2a, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 2.2);
sun.castShadow = true;
sun.shadow.mapSize.set(2048, 2048);
sun.shadow.camera.left = sun.shadow.camera.bottom = -9;
sun.shadow.camera.right = sun.shadow.camera.top = 9;
sun.shadow.camera.near = 1;
sun.shadow.camera.far = 60;
sun.shadow.bias = -0.0004;
sun.shadow.radius = 2;
scene.add(sun, sun.target);
const SUN_OFFSET = new THREE.Vector3(-8, -10, 22);

let fieldGroup = null;
let fieldKey = '';
let partMeshes = [];     // index = part index of the scene message
let robotMeshes = [];    // robot index -> meshes (for picking)
const geometries = new Map();
const materials = new Map();
let dirty = true;

function skyTexture() {
  const c = document.createElement('canvas');
  c.width = 2; c.height = 256;
  const g = c.getContext('2d');
  const grad = g.createLinearGradient(0, 0, 0, 256);
  grad.addColorStop(0, '#5b8fcc');
  grad.addColorStop(0.6, '#a9c8e2');
  grad.addColorStop(1, '#cfdde6');
  g.fillStyle = grad;
  g.fillRect(0, 0, 2, 256);
  const t = new THREE.CanvasTexture(c);
  t.colorSpace = THREE.SRGBColorSpace;
  return t;
}

// ------------------------------------------------------------------ the field

function flat(w, h, x, y, z, material) {
  const m = new THREE.Mesh(new THREE.PlaneGeometry(w, h), material);
  m.position.set(x, y, z);
  m.receiveShadow = true;
  return m;
}

function buildField(f) {
  const L = f.FieldLength ?? 30, W = f.FieldWidth ?? 20;
  const GW = f.GoalWidth ?? 2.1, GD = f.GoalDepth ?? 0.6, GH = f.GoalHeight ?? 0.8;
  const R = f.FreeKickDistance ?? 2;
  const PL = PENALTY_LENGTH_M, PW = PENALTY_EXTRA_WIDTH_M + GW;
  const group = new THREE.Group();
  const grassA = new THREE.MeshStandardMaterial({ color: 0x3f9a3c, roughness: 0.95 });
  const grassB = new THREE.MeshStandardMaterial({ color: 0x48a844, roughness: 0.95 });
  const apron = new THREE.MeshStandardMaterial({ color: 0x357f33, roughness: 1 });
  const white = new THREE.MeshStandardMaterial({ color: 0xf4f4f0, roughness: 0.7 });
  const land = new THREE.MeshStandardMaterial({ color: 0x3b7d36, roughness: 1 });
  group.add(flat(300, 300, 0, 0, -0.004, land)); // the ground around the pitch, fading into the fog
  group.add(flat(L + 2 * APRON_M + 2 * GD, W + 2 * APRON_M, 0, 0, -0.002, apron));
  const stripes = 12;
  for (let i = 0; i < stripes; i++) {
    const w = L / stripes;
    group.add(flat(w, W, -L / 2 + w * (i + 0.5), 0, 0, i % 2 ? grassA : grassB));
  }
  const lw = LINE_WIDTH_M, z = 0.003;
  const hLine = (x0, x1, y) => group.add(flat(Math.abs(x1 - x0) + lw, lw, (x0 + x1) / 2, y, z, white));
  const vLine = (x, y0, y1) => group.add(flat(lw, Math.abs(y1 - y0) + lw, x, (y0 + y1) / 2, z, white));
  hLine(-L / 2, L / 2, W / 2); hLine(-L / 2, L / 2, -W / 2);    // touch lines
  vLine(-L / 2, -W / 2, W / 2); vLine(L / 2, -W / 2, W / 2);    // goal lines
  vLine(0, -W / 2, W / 2);                                      // halfway line
  for (const s of [-1, 1]) {                                    // penalty areas
    const xl = s * L / 2, xp = s * (L / 2 - PL);
    vLine(xp, -PW / 2, PW / 2);
    hLine(xp, xl, PW / 2); hLine(xp, xl, -PW / 2);
  }
  const ring = new THREE.Mesh(new THREE.RingGeometry(R - lw / 2, R + lw / 2, 96), white);
  ring.position.z = z;
  group.add(ring);
  const spot = new THREE.Mesh(new THREE.CircleGeometry(0.09, 24), white);
  spot.position.z = z;
  group.add(spot);
  for (const s of [-1, 1]) group.add(buildGoal(s, L, GW, GD, GH));
  return group;
}

function buildGoal(side, L, GW, GD, GH) {
  const g = new THREE.Group();
  const post = new THREE.MeshStandardMaterial({ color: 0xffffff, roughness: 0.4 });
  const net = new THREE.MeshStandardMaterial({ color: 0xffffff, transparent: true, opacity: 0.22,
                                               side: THREE.DoubleSide, depthWrite: false });
  const r = 0.02, x0 = side * L / 2, x1 = side * (L / 2 + GD);
  const bar = (len, axis, x, y, zc) => {
    const m = new THREE.Mesh(new THREE.CylinderGeometry(r, r, len, 12), post);
    if (axis === 'z') m.rotation.x = Math.PI / 2;
    if (axis === 'x') m.rotation.z = Math.PI / 2;
    m.position.set(x, y, zc);
    m.castShadow = true;
    g.add(m);
  };
  for (const y of [-GW / 2, GW / 2]) {
    bar(GH, 'z', x0, y, GH / 2);
    bar(GH, 'z', x1, y, GH / 2);
    bar(GD, 'x', (x0 + x1) / 2, y, GH);
  }
  bar(GW, 'y', x0, 0, GH);
  bar(GW, 'y', x1, 0, GH);
  const back = new THREE.Mesh(new THREE.PlaneGeometry(GW, GH), net);
  back.rotation.set(Math.PI / 2, Math.PI / 2, 0);
  back.position.set(x1, 0, GH / 2);
  const top = new THREE.Mesh(new THREE.PlaneGeometry(GD, GW), net);
  top.position.set((x0 + x1) / 2, 0, GH);
  g.add(back, top);
  for (const y of [-GW / 2, GW / 2]) {
    const sideNet = new THREE.Mesh(new THREE.PlaneGeometry(GD, GH), net);
    sideNet.rotation.x = Math.PI / 2;
    sideNet.position.set((x0 + x1) / 2, y, GH / 2);
    g.add(sideNet);
  }
  return g;
}

// ------------------------------------------------------------------ robots and ball

function geometryFor(shape, size) {
  const key = shape + ':' + size.join(',');
  let geo = geometries.get(key);
  if (geo) return geo;
  const [a, b, c] = size;
  if (shape === 'box') geo = new THREE.BoxGeometry(a, b, c);
  else if (shape === 'sphere') geo = new THREE.SphereGeometry(a, 24, 16);
  else if (shape === 'capsule') geo = new THREE.CapsuleGeometry(a, c, 6, 16).rotateX(Math.PI / 2);
  else if (shape === 'cylinder') geo = new THREE.CylinderGeometry(a, b, c, 20).rotateX(Math.PI / 2);
  else return null;
  geometries.set(key, geo);
  return geo;
}

function materialFor(rgba) {
  const key = rgba.join(',');
  let mat = materials.get(key);
  if (mat) return mat;
  const color = new THREE.Color().setRGB(rgba[0], rgba[1], rgba[2], THREE.SRGBColorSpace);
  mat = new THREE.MeshStandardMaterial({ color, roughness: 0.55, metalness: 0.05 });
  if (rgba[3] < 1) Object.assign(mat, { transparent: true, opacity: rgba[3], depthWrite: false });
  materials.set(key, mat);
  return mat;
}

function applyScene(msg) {
  const key = JSON.stringify(msg.field);
  if (key !== fieldKey) {
    if (fieldGroup) scene.remove(fieldGroup);
    fieldGroup = buildField(msg.field);
    scene.add(fieldGroup);
    fieldKey = key;
  }
  for (const m of partMeshes) if (m) scene.remove(m);
  partMeshes = [];
  robotMeshes = [];
  for (const part of msg.parts) {
    const geo = geometryFor(part.shape, part.size);
    if (!geo) { partMeshes.push(null); continue; }
    const mesh = new THREE.Mesh(geo, materialFor(part.rgba));
    mesh.matrixAutoUpdate = false;
    mesh.castShadow = !part.transparent;
    mesh.visible = false; // until a frame poses it
    mesh.userData.robot = part.robot;
    if (part.robot !== null) (robotMeshes[part.robot] ??= []).push(mesh);
    scene.add(mesh);
    partMeshes.push(mesh);
  }
  state.sceneId = msg.scene;
  state.parts = msg.parts.length;
  dirty = true;
}

let held = null; // while the view is held: the newest frame, applied on release
function applyFrame(msg) {
  if (msg.scene !== state.sceneId) return; // its scene has not arrived yet
  if (state.held) { held = msg; return; }
  const m = msg.m;
  for (let k = 0; k < partMeshes.length; k++) {
    const mesh = partMeshes[k];
    if (!mesh) continue;
    const o = 12 * k;
    // m holds columns 0..3 of the top three rows; Matrix4.set takes rows.
    mesh.matrix.set(m[o], m[o + 3], m[o + 6], m[o + 9],
                    m[o + 1], m[o + 4], m[o + 7], m[o + 10],
                    m[o + 2], m[o + 5], m[o + 8], m[o + 11],
                    0, 0, 0, 1);
    mesh.matrixWorldNeedsUpdate = true;
    mesh.visible = true;
  }
  const g = msg.game;
  Object.assign(state, {
    robots: msg.robots, robotCount: msg.robots.length, ball: msg.ball, gameTime: g.time_s, playMode: g.play_mode,
    half: g.half, teamLeft: g.team_left, teamRight: g.team_right, scoreLeft: g.score_left, scoreRight: g.score_right,
    replay: msg.replay ?? null,
  });
  state.framesReceived++;
  updateHud();
  updateCameraChoices();
  track();
  dirty = true;
}

// ------------------------------------------------------------------ HUD

function formatClock(t) {
  if (t === null || t === undefined) return '-';
  const min = Math.floor(t / 60);
  return `${min}:${(t - 60 * min).toFixed(1).padStart(4, '0')}`;
}

function robotName(r) {
  const side = r.side === 'left' ? 'L' : r.side === 'right' ? 'R' : '?';
  return `${side}${r.unum ?? ''}`;
}

function updateHud() {
  $('team-left').textContent = state.teamLeft ?? '—';
  $('team-right').textContent = state.teamRight ?? '—';
  $('score-left').textContent = state.scoreLeft;
  $('score-right').textContent = state.scoreRight;
  $('play-mode').textContent = state.playMode ?? '-';
  $('game-time').textContent = formatClock(state.gameTime);
  $('half').textContent = state.half ? `half ${state.half}` : '';
  const r = state.replay;
  if (r) {
    $('play-pause').innerHTML = r.playing ? '&#10074;&#10074;' : '&#9654;';
    if (!seeking) {
      $('seek').max = r.duration_s;
      $('seek').value = r.t_s;
    }
    $('replay-time').textContent = `${r.t_s.toFixed(1)} / ${r.duration_s.toFixed(1)} s`;
    const speed = String(r.speed);
    if ($('speed').value !== speed && [...$('speed').options].some((o) => o.value === speed)) $('speed').value = speed;
  }
}

function setConnection() {
  const pill = $('connection');
  pill.className = 'pill ' + (state.connected ? 'ok' : state.bridgeConnected ? 'waiting' : 'down');
  const what = state.source === 'log' ? `log ${state.name}` : state.name ? `live ${state.name}` : '';
  $('connection-text').textContent = state.bridgeConnected
    ? (state.connected ? what : state.detail)
    : 'viewer bridge not reachable; retrying';
}

let cameraChoicesKey = '';
function updateCameraChoices() {
  const key = state.robots.map(robotName).join(',');
  if (key === cameraChoicesKey) return;
  cameraChoicesKey = key;
  const select = $('camera-mode');
  for (const o of [...select.options]) if (o.value.startsWith('robot:')) o.remove();
  state.robots.forEach((r) => {
    const o = document.createElement('option');
    o.value = `robot:${r.index}`;
    o.textContent = `Follow ${robotName(r)}${r.type !== null ? ` (type ${r.type})` : ''}`;
    select.add(o);
  });
  if (!state.cameraMode.startsWith('robot:') || Number(state.cameraMode.slice(6)) < state.robots.length) {
    select.value = state.cameraMode;
  } else {
    setCameraMode('robots');
  }
  const labels = $('labels');
  labels.replaceChildren(...state.robots.map((r) => {
    const d = document.createElement('div');
    d.className = `label ${r.side}`;
    d.textContent = robotName(r);
    return d;
  }));
}

function placeLabels() {
  const labels = $('labels').children;
  const w = canvas.clientWidth, h = canvas.clientHeight;
  const v = new THREE.Vector3();
  state.robots.forEach((r, i) => {
    const el = labels[i];
    if (!el) return;
    v.set(r.torso[0], r.torso[1], r.torso[2] + 0.32).project(camera);
    const visible = v.z < 1 && Math.abs(v.x) < 1.1 && Math.abs(v.y) < 1.1;
    el.style.display = visible ? '' : 'none';
    el.style.left = `${(v.x + 1) / 2 * w}px`;
    el.style.top = `${(1 - v.y) / 2 * h}px`;
    el.classList.toggle('followed', state.cameraMode === `robot:${r.index}`);
  });
}

// ------------------------------------------------------------------ camera

function trackedPoint() {
  const mode = state.cameraMode;
  if (mode.startsWith('robot:')) {
    const r = state.robots[Number(mode.slice(6))];
    return r ? new THREE.Vector3(r.torso[0], r.torso[1], FOLLOW_HEIGHT_M) : null;
  }
  if (mode === 'robots' && state.robots.length) {
    const c = new THREE.Vector3();
    for (const r of state.robots) c.add(new THREE.Vector3(r.torso[0], r.torso[1], FOLLOW_HEIGHT_M));
    return c.divideScalar(state.robots.length);
  }
  return null;
}

// Move the camera with what it follows, keeping the user's orbit offset.
function track() {
  const p = trackedPoint();
  if (!p) return;
  const delta = p.clone().sub(controls.target);
  camera.position.add(delta);
  controls.target.copy(p);
  controls.update();
}

function robotsSpread() {
  let spread = 0;
  for (const a of state.robots) for (const b of state.robots) {
    spread = Math.max(spread, Math.hypot(a.torso[0] - b.torso[0], a.torso[1] - b.torso[1]));
  }
  return spread;
}

function setCameraMode(mode) {
  if (!(mode === 'overview' || mode === 'robots' || mode === 'free' || /^robot:\d+$/.test(mode))) return false;
  state.cameraMode = mode;
  $('camera-mode').value = mode;
  if (mode === 'free') {
    // stays where it is
  } else if (mode === 'overview') {
    controls.target.set(0, 0, 0);
    camera.position.set(0, -21, 13);
  } else {
    const p = trackedPoint() ?? new THREE.Vector3();
    const dist = mode === 'robots' ? Math.max(3.5, robotsSpread() * 1.1 + 2) : 2.6;
    const dir = camera.position.clone().sub(controls.target);
    dir.z = 0;
    if (dir.lengthSq() < 1e-6) dir.set(0, -1, 0);
    dir.normalize().multiplyScalar(dist * 0.85).add(new THREE.Vector3(0, 0, dist * 0.5));
    controls.target.copy(p);
    camera.position.copy(p).add(dir);
  }
  controls.update();
  dirty = true;
  return true;
}

// A fixed camera: eye at `position`, looking at `target` (field metres); orbiting stays free.
function setView(position, target) {
  const ok = (v) => Array.isArray(v) && v.length === 3 && v.every(Number.isFinite);
  if (!ok(position) || !ok(target)) return false;
  state.cameraMode = 'free';
  $('camera-mode').value = 'free';
  camera.position.set(...position);
  controls.target.set(...target);
  controls.update();
  dirty = true;
  return true;
}

$('camera-mode').addEventListener('change', (e) => setCameraMode(e.target.value));

// Click (not drag) on a robot: follow it.
let downAt = null;
canvas.addEventListener('pointerdown', (e) => { downAt = [e.clientX, e.clientY]; });
canvas.addEventListener('pointerup', (e) => {
  if (!downAt || Math.hypot(e.clientX - downAt[0], e.clientY - downAt[1]) > 4) return;
  const ndc = new THREE.Vector2(e.clientX / canvas.clientWidth * 2 - 1, -(e.clientY / canvas.clientHeight) * 2 + 1);
  const ray = new THREE.Raycaster();
  ray.setFromCamera(ndc, camera);
  const hit = ray.intersectObjects(robotMeshes.flat().filter(Boolean), false)[0];
  if (hit && hit.object.userData.robot !== null) setCameraMode(`robot:${hit.object.userData.robot}`);
});

controls.addEventListener('change', () => { dirty = true; });

// ------------------------------------------------------------------ replay controls

let socket = null;
let seeking = false;
function send(cmd) {
  if (socket && socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify(cmd));
}
function play() { send({ cmd: 'play' }); }
function pause() { send({ cmd: 'pause' }); }
function seek(t) { send({ cmd: 'seek', t_s: Math.max(0, Number(t)) }); }
function setSpeed(x) { send({ cmd: 'speed', x: Number(x) }); }

$('play-pause').addEventListener('click', () => (state.replay?.playing ? pause() : play()));
$('seek').addEventListener('input', (e) => { seeking = true; seek(e.target.value); });
$('seek').addEventListener('change', (e) => { seek(e.target.value); seeking = false; });
$('speed').addEventListener('change', (e) => setSpeed(e.target.value));
window.addEventListener('keydown', (e) => {
  if (!state.replay || e.target.tagName === 'SELECT') return;
  if (e.code === 'Space') { e.preventDefault(); state.replay.playing ? pause() : play(); }
  if (e.code === 'ArrowRight') seek(state.replay.t_s + 5);
  if (e.code === 'ArrowLeft') seek(state.replay.t_s - 5);
});

// ------------------------------------------------------------------ the connection

function connect() {
  const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/ws`;
  socket = new WebSocket(url);
  socket.addEventListener('open', () => { state.bridgeConnected = true; setConnection(); });
  socket.addEventListener('close', () => {
    state.bridgeConnected = false;
    state.connected = false;
    setConnection();
    setTimeout(connect, 1000);
  });
  socket.addEventListener('message', (ev) => {
    let msg;
    try { msg = JSON.parse(ev.data); } catch { return; }
    switch (msg.type) {
      case 'hello':
        Object.assign(state, { source: msg.source, name: msg.name });
        document.body.classList.toggle('replay', msg.source === 'log');
        $('replay').hidden = msg.source !== 'log';
        if (msg.source === 'log') state.connected = true;
        setConnection();
        break;
      case 'status':
        Object.assign(state, { connected: msg.connected, detail: msg.detail });
        setConnection();
        break;
      case 'scene': applyScene(msg); break;
      case 'frame': applyFrame(msg); break;
      case 'error': state.lastError = msg.message; console.warn('viewer bridge:', msg.message); break;
      default: break;
    }
  });
}

// ------------------------------------------------------------------ drawing

function resize() {
  const w = window.innerWidth, h = window.innerHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  dirty = true;
}
window.addEventListener('resize', resize);

function render() {
  // The shadow follows what the camera looks at (a small shadow map, sharp near the action).
  sun.target.position.copy(controls.target);
  sun.position.copy(controls.target).add(SUN_OFFSET);
  renderer.render(scene, camera);
  placeLabels();
  state.framesRendered++;
  dirty = false;
}

function loop() {
  if (dirty) render(); // only when something changed: an idle page costs nothing
  requestAnimationFrame(loop);
}

// Projected pixel box of robot i's parts on the canvas (device pixels), for tests.
function robotScreenBox(i) {
  const meshes = robotMeshes[i];
  if (!meshes) return null;
  const box = new THREE.Box3();
  for (const m of meshes) if (m.visible) box.expandByObject(m);
  if (box.isEmpty()) return null;
  const w = renderer.domElement.width, h = renderer.domElement.height;
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  for (const cx of [box.min.x, box.max.x]) for (const cy of [box.min.y, box.max.y]) for (const cz of [box.min.z, box.max.z]) {
    const v = new THREE.Vector3(cx, cy, cz).project(camera);
    const px = (v.x + 1) / 2 * w, py = (1 - v.y) / 2 * h;
    x0 = Math.min(x0, px); x1 = Math.max(x1, px); y0 = Math.min(y0, py); y1 = Math.max(y1, py);
  }
  return { x0: Math.round(x0), y0: Math.round(y0), x1: Math.round(x1), y1: Math.round(y1) };
}

function viewPixels() {
  render();
  const gl = renderer.getContext();
  const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
  const px = new Uint8Array(w * h * 4);
  gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px); // same task as the draw: the buffer is still there
  const flipped = new Uint8Array(px.length);
  for (let y = 0; y < h; y++) flipped.set(px.subarray((h - 1 - y) * w * 4, (h - y) * w * 4), y * w * 4);
  let bin = '';
  for (let i = 0; i < flipped.length; i += 0x8000) bin += String.fromCharCode.apply(null, flipped.subarray(i, i + 0x8000));
  return { width: w, height: h, rgba: btoa(bin) };
}

window.gaitforgeViewer = Object.assign(state, {
  setCamera: setCameraMode,
  setView,
  follow: (i) => setCameraMode(`robot:${i}`),
  play, pause, seek, setSpeed,
  robotScreenBox,
  // Hold the view still (frames are kept back; the newest is drawn on release), e.g. for a screenshot.
  hold: (on) => {
    state.held = Boolean(on);
    if (!state.held && held) { const msg = held; held = null; applyFrame(msg); }
    return state.held;
  },
  // The 3D view's own pixels (no panels or labels), drawn now: {width, height, rgba: base64}, rows top first.
  viewPixels,
});

resize();
connect();
loop();
