// The pcs viewer page: draws the latest merged cloud the server sent, over
// the field, and the status panel. Message formats: docs/VIEWER.md.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const HEADER_LEN = 16;
const CAMERA_BLOCK_LEN = 24;
const POINT_LEN = 8;
const CAMERA_COLOURS = [0xe6194b, 0x3cb44b, 0x4363d8, 0xf58231, 0x911eb4, 0x42d4f4, 0xf032e6, 0xbfef45];
// Height colouring spans the floor to a tall humanoid.
const HEIGHT_MAX_MM = 1200;
const BACKGROUND = 0x181a1e;

// Colours are given in sRGB and should be shown as given.
THREE.ColorManagement.enabled = false;

const container = document.getElementById('view');
const renderer = new THREE.WebGLRenderer({ antialias: false });
renderer.outputColorSpace = THREE.LinearSRGBColorSpace;
renderer.setPixelRatio(window.devicePixelRatio || 1);
renderer.setClearColor(BACKGROUND);
container.appendChild(renderer.domElement);

const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(45, 1, 10, 60000);
camera.up.set(0, 0, 1);
const controls = new OrbitControls(camera, renderer.domElement);
controls.screenSpacePanning = true;

const state = {
  colourMode: 'real',
  message: null,       // the latest decoded cloud message
  status: null,        // the latest status message
  detections: null,    // the latest detections message (pcs vision)
  messages: 0,         // cloud messages received
  drawnPoints: 0,
  displayFps: 0,
  socket: 'connecting',
};

// --- the cloud ---------------------------------------------------------
let capacity = 0;
const geometry = new THREE.BufferGeometry();
const material = new THREE.PointsMaterial({ size: 2, vertexColors: true, sizeAttenuation: false });
const points = new THREE.Points(geometry, material);
points.frustumCulled = false;
scene.add(points);

function ensureCapacity(n) {
  if (n <= capacity) return;
  capacity = Math.max(n, Math.ceil(capacity * 1.5), 4096);
  const pos = new THREE.BufferAttribute(new Float32Array(capacity * 3), 3);
  const col = new THREE.BufferAttribute(new Uint8Array(capacity * 3), 3, true);
  pos.setUsage(THREE.DynamicDrawUsage);
  col.setUsage(THREE.DynamicDrawUsage);
  geometry.setAttribute('position', pos);
  geometry.setAttribute('color', col);
}

function decodeCloud(buffer) {
  if (buffer.byteLength < HEADER_LEN) return null;
  const view = new DataView(buffer);
  const magic = String.fromCharCode(view.getUint8(0), view.getUint8(1), view.getUint8(2), view.getUint8(3));
  if (magic !== 'PCSV' || view.getUint8(4) !== 1) return null;
  const count = view.getUint8(5);
  const stride = view.getUint16(6, true);
  const cameras = [];
  let offset = HEADER_LEN + CAMERA_BLOCK_LEN * count;
  if (buffer.byteLength < offset) return null;
  for (let i = 0; i < count; i++) {
    const b = HEADER_LEN + CAMERA_BLOCK_LEN * i;
    const pointsSent = view.getUint32(b + 16, true);
    cameras.push({
      id: view.getUint16(b, true),
      seq: view.getUint32(b + 4, true),
      captureNs: view.getBigUint64(b + 8, true),
      pointsSent,
      pointsInFrame: view.getUint32(b + 20, true),
      offset,
    });
    offset += pointsSent * POINT_LEN;
  }
  if (offset !== buffer.byteLength) return null;
  return { buffer, stride, cameras, total: (offset - HEADER_LEN - CAMERA_BLOCK_LEN * count) / POINT_LEN };
}

function heightColour(zMm, out, i) {
  const t = Math.min(1, Math.max(0, zMm / HEIGHT_MAX_MM));
  // Blue (low) through green to red (high).
  const c = new THREE.Color().setHSL((1 - t) * 0.66, 1, 0.5);
  out[i] = c.r * 255; out[i + 1] = c.g * 255; out[i + 2] = c.b * 255;
}

function fillGeometry() {
  const msg = state.message;
  if (!msg) return;
  ensureCapacity(msg.total);
  const pos = geometry.getAttribute('position').array;
  const col = geometry.getAttribute('color').array;
  let k = 0;
  for (const cam of msg.cameras) {
    // Points are 8-byte aligned in the message; the page assumes a
    // little-endian platform, as every browser's is.
    const xyzc = new Int16Array(msg.buffer, cam.offset, cam.pointsSent * 4);
    const rgb = new Uint16Array(msg.buffer, cam.offset, cam.pointsSent * 4);
    const camColour = new THREE.Color(CAMERA_COLOURS[(cam.id - 1) % CAMERA_COLOURS.length]);
    for (let p = 0; p < cam.pointsSent; p++, k++) {
      const s = p * 4;
      const z = xyzc[s + 2];
      pos[k * 3] = xyzc[s];
      pos[k * 3 + 1] = xyzc[s + 1];
      pos[k * 3 + 2] = z;
      const c = k * 3;
      if (state.colourMode === 'real') {
        const v = rgb[s + 3];
        const r = (v >> 10) & 31, g = (v >> 5) & 31, b = v & 31;
        col[c] = (r << 3) | (r >> 2); col[c + 1] = (g << 3) | (g >> 2); col[c + 2] = (b << 3) | (b >> 2);
      } else if (state.colourMode === 'camera') {
        col[c] = camColour.r * 255; col[c + 1] = camColour.g * 255; col[c + 2] = camColour.b * 255;
      } else {
        heightColour(z, col, c);
      }
    }
  }
  geometry.getAttribute('position').needsUpdate = true;
  geometry.getAttribute('color').needsUpdate = true;
  geometry.setDrawRange(0, k);
  state.drawnPoints = k;
  requestRender();
}

// --- the field ---------------------------------------------------------
const fieldGroup = new THREE.Group();
scene.add(fieldGroup);

async function loadField() {
  const field = await (await fetch('/field.json')).json();
  const carpet = new THREE.Mesh(
    new THREE.PlaneGeometry(field.length_mm, field.width_mm),
    new THREE.MeshBasicMaterial({ color: 0x1f4a2b }));
  carpet.position.z = -2;
  fieldGroup.add(carpet);
  const floor = [];
  for (const [x0, y0, x1, y1] of field.floor_segments_mm) floor.push(x0, y0, 0, x1, y1, 0);
  const lines = new THREE.BufferGeometry();
  lines.setAttribute('position', new THREE.Float32BufferAttribute(floor, 3));
  fieldGroup.add(new THREE.LineSegments(lines, new THREE.LineBasicMaterial({ color: 0xe0e0e0 })));
  const goals = new THREE.BufferGeometry();
  goals.setAttribute('position', new THREE.Float32BufferAttribute(field.goal_segments_mm.flat(), 3));
  fieldGroup.add(new THREE.LineSegments(goals, new THREE.LineBasicMaterial({ color: 0xb0b0b0 })));
  const hx = field.crop_length_mm / 2, hy = field.crop_width_mm / 2;
  const crop = new THREE.BufferGeometry();
  crop.setAttribute('position', new THREE.Float32BufferAttribute(
    [-hx, -hy, 0, hx, -hy, 0, hx, -hy, 0, hx, hy, 0, hx, hy, 0, -hx, hy, 0, -hx, hy, 0, -hx, -hy, 0], 3));
  fieldGroup.add(new THREE.LineSegments(crop, new THREE.LineBasicMaterial({ color: 0x555a60 })));
  requestRender();
}

// --- detections (pcs vision) ------------------------------------------------
// Robots as team-coloured columns (lying: flat boxes) with a heading stick
// and their number, balls as orange spheres at their height, and each
// one's positions over the last second as a line on the floor.
const TEAM_COLOURS = { yellow: 0xf0d020, blue: 0x3070ff };
const TRACK_S = 1.0;
const detectionGroup = new THREE.Group();
scene.add(detectionGroup);
const trails = new Map(); // "team/id" or "ball" → [{t, x, y}]

function numberSprite(text, colour) {
  const canvas = document.createElement('canvas');
  canvas.width = 64; canvas.height = 64;
  const g = canvas.getContext('2d');
  g.fillStyle = '#' + colour.toString(16).padStart(6, '0');
  g.font = 'bold 48px sans-serif';
  g.textAlign = 'center'; g.textBaseline = 'middle';
  g.fillText(text, 32, 34);
  const sprite = new THREE.Sprite(new THREE.SpriteMaterial({ map: new THREE.CanvasTexture(canvas), depthTest: false }));
  sprite.scale.set(160, 160, 1);
  return sprite;
}

function clearGroup(group) {
  for (const child of [...group.children]) {
    group.remove(child);
    child.traverse((o) => {
      if (o.geometry) o.geometry.dispose();
      if (o.material) { if (o.material.map) o.material.map.dispose(); o.material.dispose(); }
    });
  }
}

function noteTrail(key, x, y, now) {
  const trail = trails.get(key) || [];
  trail.push({ t: now, x, y });
  while (trail.length && now - trail[0].t > TRACK_S) trail.shift();
  trails.set(key, trail);
}

function drawDetections(m) {
  state.detections = m;
  const now = performance.now() / 1000;
  clearGroup(detectionGroup);
  for (const r of m.robots) {
    const colour = TEAM_COLOURS[r.team] ?? 0xffffff;
    const material = new THREE.MeshBasicMaterial({ color: colour, transparent: true, opacity: 0.45 });
    const h = Math.max(r.height_mm, 20);
    const body = r.fallen
      ? new THREE.Mesh(new THREE.BoxGeometry(h, 120, 60), material)
      : new THREE.Mesh(new THREE.CylinderGeometry(70, 70, h, 16), material);
    if (r.fallen) {
      body.position.set(r.x_mm + Math.cos(r.heading_rad) * h / 2, r.y_mm + Math.sin(r.heading_rad) * h / 2, 30);
      body.rotation.z = r.heading_rad;
    } else {
      body.rotation.x = Math.PI / 2; // the cylinder's axis is y; the field's up is z
      body.position.set(r.x_mm, r.y_mm, h / 2);
    }
    detectionGroup.add(body);
    const stick = new THREE.BufferGeometry();
    const z = r.fallen ? 70 : h + 10;
    stick.setAttribute('position', new THREE.Float32BufferAttribute([
      r.x_mm, r.y_mm, z, r.x_mm + Math.cos(r.heading_rad) * 200, r.y_mm + Math.sin(r.heading_rad) * 200, z], 3));
    detectionGroup.add(new THREE.Line(stick, new THREE.LineBasicMaterial({ color: colour })));
    const label = numberSprite(String(r.robot_id), colour);
    label.position.set(r.x_mm, r.y_mm, (r.fallen ? 100 : h) + 140);
    detectionGroup.add(label);
    noteTrail(`${r.team}/${r.robot_id}`, r.x_mm, r.y_mm, now);
  }
  m.balls.forEach((b, i) => {
    const ball = new THREE.Mesh(new THREE.SphereGeometry(40, 16, 12), new THREE.MeshBasicMaterial({ color: 0xff7a00 }));
    ball.position.set(b.x_mm, b.y_mm, b.z_mm);
    detectionGroup.add(ball);
    const drop = new THREE.BufferGeometry();
    drop.setAttribute('position', new THREE.Float32BufferAttribute([b.x_mm, b.y_mm, 0, b.x_mm, b.y_mm, b.z_mm], 3));
    detectionGroup.add(new THREE.Line(drop, new THREE.LineBasicMaterial({ color: 0xff7a00 })));
    noteTrail(`ball/${i}`, b.x_mm, b.y_mm, now);
  });
  for (const [key, trail] of trails) {
    if (!trail.length || now - trail[trail.length - 1].t > TRACK_S) { trails.delete(key); continue; }
    const line = new THREE.BufferGeometry();
    line.setAttribute('position', new THREE.Float32BufferAttribute(trail.flatMap((p) => [p.x, p.y, 3]), 3));
    const team = key.split('/')[0];
    detectionGroup.add(new THREE.Line(line, new THREE.LineBasicMaterial({ color: TEAM_COLOURS[team] ?? 0xff7a00 })));
  }
  requestRender();
}

// --- view --------------------------------------------------------------
function fitDistance() {
  const halfFov = THREE.MathUtils.degToRad(camera.fov / 2);
  const needH = 3800 / 2 / Math.tan(halfFov);
  const needW = 5200 / 2 / (Math.tan(halfFov) * camera.aspect);
  return Math.max(needH, needW) * 1.05;
}

function topDown() {
  controls.target.set(0, 0, 0);
  camera.position.set(0, -0.001, fitDistance());
  controls.update();
  requestRender();
}

function perspective() {
  const d = fitDistance();
  controls.target.set(0, 0, 200);
  camera.position.set(0, -d * 0.8, d * 0.6);
  controls.update();
  requestRender();
}

function resize() {
  const w = container.clientWidth || 1, h = container.clientHeight || 1;
  renderer.setSize(w, h);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  requestRender();
}

let renderPending = false;
function requestRender() {
  if (renderPending) return;
  renderPending = true;
  requestAnimationFrame(() => {
    renderPending = false;
    renderer.render(scene, camera);
  });
}

controls.addEventListener('change', requestRender);
window.addEventListener('resize', resize);
document.getElementById('top-down').addEventListener('click', topDown);
document.getElementById('perspective').addEventListener('click', perspective);
document.getElementById('colour-mode').addEventListener('change', (e) => {
  state.colourMode = e.target.value;
  fillGeometry();
});
const sizeInput = document.getElementById('point-size');
sizeInput.addEventListener('input', () => {
  material.size = Number(sizeInput.value);
  document.getElementById('point-size-value').textContent = sizeInput.value;
  requestRender();
});
document.getElementById('show-field').addEventListener('change', (e) => {
  fieldGroup.visible = e.target.checked;
  requestRender();
});
document.getElementById('show-detections').addEventListener('change', (e) => {
  detectionGroup.visible = e.target.checked;
  requestRender();
});

// --- status panel --------------------------------------------------------
function fmt(v, digits = 0) {
  return v === null || v === undefined || Number.isNaN(v) ? '–' : v.toFixed(digits);
}

function age(ms) {
  if (ms === null || ms === undefined) return 'never';
  return ms < 1000 ? `${ms.toFixed(0)} ms` : `${(ms / 1000).toFixed(1)} s`;
}

function renderStatus() {
  const s = state.status;
  const body = document.querySelector('#cameras tbody');
  if (s) {
    const rows = s.cameras.map((c) => {
      const colour = '#' + CAMERA_COLOURS[(c.camera_id - 1) % CAMERA_COLOURS.length].toString(16).padStart(6, '0');
      const online = c.online && state.socket === 'open';
      return `<tr data-camera="${c.camera_id}" data-online="${online}" data-fps="${c.fps.toFixed(2)}">`
        + `<td><span class="swatch" style="background:${colour}"></span>${c.camera_id}</td>`
        + `<td class="state">${online ? 'online' : 'OFFLINE'}</td>`
        + `<td>${fmt(c.fps, 1)}</td><td>${c.points}</td><td>${fmt(c.bytes_per_s / 1000, 0)}</td>`
        + `<td>${fmt(c.latency_ms, 1)} (${fmt(c.latency_p99_ms, 1)})</td>`
        + `<td>${c.lost_packets}</td><td>${c.incomplete_frames}</td><td>${age(c.last_frame_age_ms)}</td></tr>`;
    });
    body.innerHTML = rows.join('');
    const warnings = [...s.warnings];
    if (state.socket !== 'open') warnings.unshift('disconnected from pcs: reconnecting…');
    document.getElementById('warnings').innerHTML = warnings.map((w) => `<li>${escapeHtml(w)}</li>`).join('');
    const spread = s.capture_spread_ms === null ? '–' : `${s.capture_spread_ms.toFixed(1)} ms`;
    document.getElementById('summary').textContent =
      `drawing ${state.drawnPoints} points at ${state.displayFps.toFixed(1)} fps`
      + ` (${fmt(s.viewer.bytes_per_message / 1000, 0)} kB a message); capture spread ${spread},`
      + ` frame interval ${s.frame_interval_ms.toFixed(1)} ms; ${s.viewer.browsers} browser(s)`;
  }
}

function escapeHtml(t) {
  return t.replace(/[&<>"]/g, (ch) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' }[ch]));
}

// --- the stream ------------------------------------------------------------
function setSocketState(s) {
  state.socket = s;
  const el = document.getElementById('connection');
  el.dataset.state = s;
  el.textContent = { open: 'live', closed: 'disconnected', connecting: 'connecting…' }[s];
  renderStatus();
}

function connect() {
  setSocketState('connecting');
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => setSocketState('open');
  ws.onmessage = (ev) => {
    if (typeof ev.data === 'string') {
      const m = JSON.parse(ev.data);
      if (m.type === 'status') {
        state.status = m;
        renderStatus();
      } else if (m.type === 'detections') {
        drawDetections(m);
      }
      return;
    }
    const msg = decodeCloud(ev.data);
    if (!msg) return;
    state.messages++;
    state.message = msg;
    fillGeometry();
    noteDrawn(performance.now());
  };
  ws.onclose = () => {
    setSocketState('closed');
    setTimeout(connect, 1000);
  };
}

// Display rate over the last 30 clouds drawn.
const drawnAt = [];
function noteDrawn(t) {
  drawnAt.push(t);
  if (drawnAt.length > 30) drawnAt.shift();
  const span = (drawnAt[drawnAt.length - 1] - drawnAt[0]) / 1000;
  state.displayFps = span > 0 ? (drawnAt.length - 1) / span : 0;
}

// For tests and the console.
window.pcsViewer = state;

resize();
perspective();
loadField();
connect();
