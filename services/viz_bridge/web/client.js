// The reference client of the viz bridge: the table, the objects, the arm and the intent
// holograms (goal sphere, ghost grippers, instruction letter), on a desktop (orbit view and a
// status overlay) and in a WebXR headset (HoloLens 2: see-through, additive).
//
// Frames. The rig's messages are in base_link: x forward, y left, z up, metres, quaternions
// (x, y, z, w). three.js is y-up. Everything the bridge sends is drawn under ONE Group named
// "base_link", whose local frame IS base_link; that group's transform maps base_link into
// three's world:
//   - on the desktop: a rotation of -90 degrees about x (base_link z -> three y, base_link y ->
//     three -z, base_link x -> three x), so a base_link point (x, y, z) is at three (x, z, -y);
//   - in the headset: the registration, i.e. base_link's pose in the XR reference space
//     ("local-floor", y up, metres): position p and quaternion q_yaw * q_zup, where q_zup is
//     the desktop rotation and q_yaw a turn about the vertical. That pose is what the client
//     saves (localStorage) and sends to the bridge (viz/anchor, AnchorTransform.pose with
//     parent "headset_anchor" = the XR reference space).
//
// Registration (HoloLens 2 has no marker tracking in WebXR): in the headset a virtual Fetch
// base (a magenta outline at base_link, with a yellow turning rim and an arrow along +x) is
// moved by hand ray or controller until it sits on the real base: select (air tap) and drag
// inside the outline moves it on the floor, select-drag on the rim or squeeze-drag anywhere
// turns it about the vertical, a thumbstick turns it too; selecting "Confirm registration"
// saves it. It starts by itself when the page has no saved registration (or with
// ?register=1); a tap-and-hold (1.5 s) anywhere starts it again.
//
// ?emulate=hololens installs iwer's emulated headset (additive, see-through) before the XR
// button, so a browser without a headset can start a session (the tests do).
//
// The study's session (a "session" message: phase, pad): while the phase is "tutorial" the
// tutorial (tutorial_draw.js) is shown, as a DOM overlay on the desktop and as a panel over the
// table in the headset. A "register" message (the experimenter's console) opens the
// registration. ?view=console is the console's live view: no pad, no tutorial, no registration.

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { XRButton } from 'three/addons/webxr/XRButton.js';
import { startPadLoop } from './pad.js';
import { drawTutorial, fetchLayout, tutorialSvg } from './tutorial_draw.js';

const params = new URLSearchParams(location.search);
const consoleView = params.get('view') === 'console';
const ANCHOR_KEY = 'viz.anchor';
const Q_ZUP = new THREE.Quaternion().setFromAxisAngle(new THREE.Vector3(1, 0, 0), -Math.PI / 2);
const UP = new THREE.Vector3(0, 1, 0);
const HOLD_S = 1.5;       // tap-and-hold that reopens the registration
const RIM = 0.45;         // the turning rim reaches this far past the base's outline (m)
const TURN_RATE = 0.8;    // rad/s at full thumbstick

// --- the emulated headset (before anything asks navigator.xr) ---
let xrDevice = null;
if (params.get('emulate') === 'hololens') {
  const iwer = await import('iwer');
  xrDevice = new iwer.XRDevice({
    name: 'HoloLens 2 (emulated)',
    // two tracked pointers, left and right, as HoloLens 2's two hand rays (iwer's generic
    // config would add a third, handless one)
    controllerConfig: { ...iwer.generic, layout: { left: iwer.generic.layout.left, right: iwer.generic.layout.right } },
    supportedSessionModes: ['inline', 'immersive-ar', 'immersive-vr'],
    supportedFeatures: ['viewer', 'local', 'local-floor', 'unbounded', 'hand-tracking'],
    supportedFrameRates: [60],
    isSystemKeyboardSupported: true,
    internalNominalFrameRate: 60,
    // HoloLens 2: both immersive modes are see-through; the blend mode reads additive.
    environmentBlendModes: { 'immersive-ar': 'additive', 'immersive-vr': 'additive' },
    interactionMode: 'world-space',
    userAgent: navigator.userAgent,
  }, { stereoEnabled: false });
  xrDevice.installRuntime({ forceInstall: true });
}

// --- renderer, scene, desktop camera ---
const renderer = new THREE.WebGLRenderer({ antialias: true, alpha: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
renderer.setSize(window.innerWidth, window.innerHeight);
renderer.xr.enabled = true;
renderer.xr.setReferenceSpaceType('local-floor');
document.body.appendChild(renderer.domElement);

const DESKTOP_BACKGROUND = new THREE.Color(0x0b0e12);
const scene = new THREE.Scene();
scene.background = DESKTOP_BACKGROUND;
scene.add(new THREE.HemisphereLight(0xffffff, 0x445566, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(-1, 3, 2);
scene.add(sun);

const camera = new THREE.PerspectiveCamera(50, window.innerWidth / window.innerHeight, 0.02, 50);
camera.position.set(-1.0, 2.0, 1.55);        // behind the robot, over its right shoulder
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(0.55, 0.8, 0.0);         // between the arm and the table
controls.update();

const base = new THREE.Group();
base.name = 'base_link';
base.quaternion.copy(Q_ZUP);
scene.add(base);

let dirty = true;   // desktop: render only when something changed
controls.addEventListener('change', () => { dirty = true; });
window.addEventListener('resize', () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(window.innerWidth, window.innerHeight);
  dirty = true;
});

// --- materials (bright only: black is transparent on an additive display) ---
const armMaterial = new THREE.MeshLambertMaterial({ color: 0xb8c6d4 });
const lineMaterial = (color, opacity = 1) =>
  new THREE.LineBasicMaterial({ color, transparent: opacity < 1, opacity });
const fillMaterial = (color, opacity) =>
  new THREE.MeshBasicMaterial({ color, transparent: true, opacity, depthWrite: false });

function setPose(obj, pose) {
  const [p, q] = pose;
  obj.position.set(p[0], p[1], p[2]);
  obj.quaternion.set(q[0], q[1], q[2], q[3]);
}

function outlinedBox(size, fill, edges) {
  const g = new THREE.Group();
  const geo = new THREE.BoxGeometry(size[0], size[1], size[2]);
  if (fill) g.add(new THREE.Mesh(geo, fill));
  const lines = new THREE.LineSegments(new THREE.EdgesGeometry(geo), edges);
  lines.userData.outline = true;
  g.add(lines);
  return g;
}

function textTexture(text, color, { width = 128, height = 128, size = 104, border = null } = {}) {
  const canvas = document.createElement('canvas');
  canvas.width = width; canvas.height = height;
  const ctx = canvas.getContext('2d');
  if (border) {
    ctx.strokeStyle = border; ctx.lineWidth = 8;
    ctx.strokeRect(6, 6, width - 12, height - 12);
  }
  ctx.fillStyle = color;
  const font = (px) => `bold ${px}px "DejaVu Sans", "Segoe UI", sans-serif`;
  ctx.font = font(size);
  const fit = (width - 32) / ctx.measureText(text).width;   // shrink to fit the width
  if (fit < 1) ctx.font = font(Math.floor(size * fit));
  ctx.textAlign = 'center';
  ctx.textBaseline = 'middle';
  ctx.fillText(text, width / 2, height / 2 + 4);
  const tex = new THREE.CanvasTexture(canvas);
  tex.colorSpace = THREE.SRGBColorSpace;
  return tex;
}

const css = (rgba) => `rgba(${Math.round(rgba[0] * 255)}, ${Math.round(rgba[1] * 255)}, ${Math.round(rgba[2] * 255)}, 1)`;

// --- the scene from the bridge: table, objects, robot ---
const world = { table: null, objects: new Map(), robot: null, gripper: null, base: null };
const arm = { links: [], segments: [], fingers: null, shape: null };
let sceneInfo = null;

function clearGroup(group) {
  for (const child of [...group.children]) {
    group.remove(child);
    child.traverse((o) => { if (o.geometry) o.geometry.dispose(); });
  }
}

function buildScene(msg) {
  sceneInfo = msg;
  clearHolograms();
  clearGroup(base);
  const { table, objects } = msg.scene;

  // The table: its pose is the centre of its top surface.
  const t = outlinedBox(table.size, fillMaterial(0x8fb4d8, 0.18), lineMaterial(0xdff0ff));
  t.name = 'table';
  setPose(t, table.pose);
  t.children.forEach((c) => c.position.set(0, 0, -table.size[2] / 2));
  base.add(t);
  world.table = t;

  world.objects.clear();
  for (const obj of objects) {
    const g = outlinedBox(obj.size, fillMaterial(0xffc870, 0.45), lineMaterial(0xffe6b0));
    g.name = `object-${obj.id}`;
    setPose(g, obj.pose);
    const label = new THREE.Sprite(new THREE.SpriteMaterial({ map: textTexture(obj.id, '#fff3c4'), transparent: true }));
    label.name = `label-${obj.id}`;
    label.scale.set(0.05, 0.05, 1);
    label.position.set(0, 0, obj.size[2] / 2 + 0.04);
    label.userData.outline = true;
    g.add(label);
    base.add(g);
    world.objects.set(obj.id, g);
  }

  // The robot: the base's outline, the arm's segments between link origins, the gripper.
  const robot = new THREE.Group();
  robot.name = 'robot';
  world.base = baseOutline(msg.base, 0x9fb3c6, 0.9);
  world.base.name = 'robot-base';
  robot.add(world.base);
  arm.shape = msg.gripper;
  arm.segments = [];
  const gripper = new THREE.Group();
  gripper.name = 'gripper';
  const boxes = {};
  for (const b of msg.gripper.boxes) {
    const m = new THREE.Mesh(new THREE.BoxGeometry(...b.size), armMaterial);
    m.position.set(...b.center);
    m.name = `gripper-${b.name}`;
    boxes[b.name] = m;
    gripper.add(m);
  }
  arm.fingers = boxes;
  gripper.visible = false;
  robot.add(gripper);
  world.gripper = gripper;
  world.robot = robot;
  base.add(robot);

  base.add(holoRoot);
  base.add(registration.group);
  if (tutorial.panel) base.add(tutorial.panel);
  registration.build(msg.base);
  applyMode();
  dirty = true;
}

function baseOutline(dims, color, opacity) {
  // Fetch's round base: a circle on the floor, one at the top, four uprights; +x arrow.
  const g = new THREE.Group();
  const mat = lineMaterial(color, opacity);
  const n = 48;
  for (const z of [0.005, dims.height]) {
    const pts = [];
    for (let i = 0; i <= n; i++) {
      const a = (i / n) * Math.PI * 2;
      pts.push(new THREE.Vector3(dims.radius * Math.cos(a), dims.radius * Math.sin(a), z));
    }
    g.add(new THREE.Line(new THREE.BufferGeometry().setFromPoints(pts), mat));
  }
  const ups = [];
  for (let i = 0; i < 4; i++) {
    const a = (i / 4) * Math.PI * 2 + Math.PI / 4;
    const x = dims.radius * Math.cos(a), y = dims.radius * Math.sin(a);
    ups.push(new THREE.Vector3(x, y, 0.005), new THREE.Vector3(x, y, dims.height));
  }
  const r = dims.radius;
  ups.push(new THREE.Vector3(0, 0, 0.005), new THREE.Vector3(r + 0.12, 0, 0.005),
    new THREE.Vector3(r + 0.12, 0, 0.005), new THREE.Vector3(r + 0.05, 0.05, 0.005),
    new THREE.Vector3(r + 0.12, 0, 0.005), new THREE.Vector3(r + 0.05, -0.05, 0.005));
  g.add(new THREE.LineSegments(new THREE.BufferGeometry().setFromPoints(ups), mat));
  return g;
}

// An arm segment: a cylinder between two link origins (in base_link).
const SEGMENT_GEO = new THREE.CylinderGeometry(0.04, 0.04, 1, 14);
const _a = new THREE.Vector3(), _b = new THREE.Vector3(), _d = new THREE.Vector3();
function placeSegment(mesh, a, b) {
  _d.subVectors(b, a);
  const len = _d.length();
  mesh.visible = len > 1e-4;
  if (!mesh.visible) return;
  mesh.position.addVectors(a, b).multiplyScalar(0.5);
  mesh.quaternion.setFromUnitVectors(UP, _d.divideScalar(len));
  mesh.scale.set(1, len, 1);
}

let lastState = null;
function applyState(state) {
  lastState = state;
  if (!world.robot) return;
  // objects move (a held one rides with the gripper)
  for (const [id, pose] of Object.entries(state.object_poses || {})) {
    const g = world.objects.get(id);
    if (g) setPose(g, pose);
  }
  const links = state.link_poses || [];
  const points = links.map(([, pose]) => new THREE.Vector3(...pose[0]));
  const gripperLink = links.find(([name]) => name === 'gripper_link');
  if (points.length >= 2) {
    // the torso column from the top of the base to the torso lift link, then link to link,
    // the last segment ending at the back of the palm
    const chain = [new THREE.Vector3(points[0].x, points[0].y, sceneInfo.base.height), ...points];
    if (gripperLink) {
      const g = new THREE.Object3D();
      setPose(g, gripperLink[1]);
      g.updateMatrix();
      chain[chain.length - 1] = new THREE.Vector3(-0.13, 0, 0).applyMatrix4(g.matrix);
    }
    while (arm.segments.length < chain.length - 1) {
      const m = new THREE.Mesh(SEGMENT_GEO, armMaterial);
      m.name = `segment-${arm.segments.length}`;
      arm.segments.push(m);
      world.robot.add(m);
    }
    for (let i = 0; i < arm.segments.length; i++) {
      if (i < chain.length - 1) placeSegment(arm.segments[i], chain[i], chain[i + 1]);
      else arm.segments[i].visible = false;
    }
  }
  if (gripperLink) {
    setPose(world.gripper, gripperLink[1]);
    world.gripper.visible = true;
    const half = Math.min(Math.max(state.gripper_aperture, 0), arm.shape.open_aperture) / 2;
    const th = arm.shape.finger_thickness;
    if (arm.fingers.finger_left) arm.fingers.finger_left.position.y = half + th / 2;
    if (arm.fingers.finger_right) arm.fingers.finger_right.position.y = -half - th / 2;
  }
  for (const [name, pose] of links) {
    let marker = world.robot.getObjectByName(`link-${name}`);
    if (!marker) {
      marker = new THREE.Object3D();
      marker.name = `link-${name}`;
      world.robot.add(marker);
    }
    setPose(marker, pose);
  }
  dirty = true;
}

// --- holograms (Marker semantics: add = create or replace, delete, deleteall of a ns) ---
const holoRoot = new THREE.Group();
holoRoot.name = 'holograms';
const holograms = new Map();   // "ns/id" -> Object3D
const SPHERE_GEO = new THREE.SphereGeometry(0.5, 40, 20);
const SPHERE_WIRE = new THREE.WireframeGeometry(new THREE.SphereGeometry(0.5, 16, 10));
function clearHolograms() {
  for (const obj of holograms.values()) disposeHologram(obj);
  holograms.clear();
}

function holoName(h) {
  if (h.ns === 'goal') return h.id === 0 ? 'goal' : `goal-${h.id}`;
  if (h.ns === 'ghosts') return `ghost-${h.id}`;
  if (h.ns === 'instruction') return h.id === 0 ? 'instruction' : `instruction-${h.id}`;
  return `${h.ns}-${h.id}`;
}

function disposeHologram(obj) {
  holoRoot.remove(obj);
  obj.traverse((o) => {
    if (o.material) {
      if (o.material.map) o.material.map.dispose();
      o.material.dispose();
    }
  });
}

function makeHologram(h) {
  const [r, g, b, a] = h.rgba;
  const color = new THREE.Color(r, g, b);
  const group = new THREE.Group();
  if (h.kind === 'sphere') {
    group.add(new THREE.Mesh(SPHERE_GEO, fillMaterial(color, a)));
    const wire = new THREE.LineSegments(SPHERE_WIRE, lineMaterial(color, Math.min(1, a + 0.4)));
    group.add(wire);
  } else if (h.kind === 'gripper') {
    for (const box of (sceneInfo ? sceneInfo.gripper.boxes : [])) {
      const part = outlinedBox(box.size, fillMaterial(color, a), lineMaterial(color, Math.min(1, a + 0.4)));
      part.position.set(...box.center);
      part.name = `${holoName(h)}-${box.name}`;
      group.add(part);
    }
  } else {
    const sprite = new THREE.Sprite(new THREE.SpriteMaterial({
      map: textTexture(h.text, css(h.rgba)), transparent: true, opacity: a, depthWrite: false }));
    group.add(sprite);
  }
  group.userData = { kind: h.kind, text: h.text, rgba: h.rgba.join(','), ns: h.ns, id: h.id };
  return group;
}

function applyHolograms(msg) {
  for (const h of msg.scene.items) {
    const key = `${h.ns}/${h.id}`;
    if (h.action === 'deleteall') {
      for (const [k, obj] of [...holograms]) {
        if (obj.userData.ns === h.ns) { disposeHologram(obj); holograms.delete(k); }
      }
    } else if (h.action === 'delete') {
      const obj = holograms.get(key);
      if (obj) { disposeHologram(obj); holograms.delete(key); }
    } else {
      let obj = holograms.get(key);
      if (obj && (obj.userData.kind !== h.kind || obj.userData.text !== h.text
                  || obj.userData.rgba !== h.rgba.join(','))) {
        disposeHologram(obj); holograms.delete(key); obj = null;
      }
      if (!obj) {
        obj = makeHologram(h);
        obj.name = holoName(h);
        holograms.set(key, obj);
        holoRoot.add(obj);
      }
      setPose(obj, h.pose);
      if (h.kind === 'text') obj.scale.set(h.scale[1], h.scale[1], 1);
      else obj.scale.set(h.scale[0], h.scale[1], h.scale[2]);
    }
  }
  condition = msg.scene.condition;
  dirty = true;
}

// --- status overlay ---
const statusBox = document.getElementById('status');
let status = {};
let condition = null;
let connected = false;
let note = '';
function fmt(v, digits = 2) { return (v === null || v === undefined) ? '–' : (typeof v === 'number' ? v.toFixed(digits) : String(v)); }
function renderStatus() {
  const s = status;
  const goal = s.inferred_goal || s.most_likely_goal;
  const rows = [
    ['instructed', fmt(s.instructed)],
    ['inferred goal', goal ? `${goal} (p = ${fmt(s.goal_probability)})${s.inferred_goal ? '' : ', below threshold'}` : '–'],
    ['alpha', fmt(s.alpha)],
    ['condition', fmt(s.condition || condition)],
    ['assistance', s.fallback ? `off (${s.fallback})` : (s.target_goal ? `toward ${s.target_goal}` : 'no target')],
    ['trial', fmt(s.trial_id, 0)],
  ];
  const lines = rows.map(([k, v]) => `<div class="line"><span class="key">${k}</span> <span class="value">${escapeHtml(v)}</span></div>`);
  lines.push(`<div class="line ${connected ? '' : 'warn'}">${connected ? 'bridge connected' : 'bridge: reconnecting…'}`
             + `${xrDevice ? ' · emulated HoloLens 2' : ''}</div>`);
  if (note) lines.push(`<div class="line warn">${escapeHtml(note)}</div>`);
  statusBox.innerHTML = lines.join('');
}
function escapeHtml(s) { return String(s).replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' }[c])); }
renderStatus();

// --- the bridge connection ---
let socket = null;
let unsentAnchor = null;   // a confirmed registration waiting for the connection
let bridgeAnchor = null;
function connect() {
  socket = new WebSocket(`wss://${location.host}/ws`);
  socket.onopen = () => {
    connected = true;
    if (unsentAnchor) { socket.send(JSON.stringify({ type: 'anchor', pose: unsentAnchor })); unsentAnchor = null; }
    renderStatus();
  };
  socket.onclose = () => { connected = false; renderStatus(); setTimeout(connect, 1000); };
  socket.onmessage = (event) => {
    const msg = JSON.parse(event.data);
    if (msg.type === 'scene') buildScene(msg);
    else if (msg.type === 'holograms') applyHolograms(msg);
    else if (msg.type === 'state') applyState(msg.state);
    else if (msg.type === 'status') { status = msg.status; renderStatus(); }
    else if (msg.type === 'anchor') { bridgeAnchor = msg.pose; if (!registration.active) applyMode(); }
    else if (msg.type === 'session') { session = msg.session; if (!consoleView) updateTutorial(); }
    else if (msg.type === 'register' && !consoleView) registration.begin();
  };
}
connect();

// --- the participant's pad (input --source browser) ---
const padLoop = startPadLoop((msg) => {
  if (consoleView || !socket || socket.readyState !== WebSocket.OPEN) return false;
  socket.send(JSON.stringify(msg));
  return true;
}, 'headset');

// --- the registration (headset) ---
function loadAnchor() {
  try {
    const a = JSON.parse(localStorage.getItem(ANCHOR_KEY));
    if (a && Array.isArray(a.position) && Array.isArray(a.orientation)) return [a.position, a.orientation];
  } catch (e) { /* unreadable: none */ }
  return null;
}

const registration = {
  active: false,
  x: 0, y: 0, z: -1.2, yaw: Math.PI / 2,   // default: 1.2 m ahead, base_link x pointing away
  group: new THREE.Group(),
  panel: null,
  build(dims) {
    clearGroup(this.group);
    this.group.name = 'registration';
    this.dims = dims;
    const outline = baseOutline(dims, 0xff66ff, 1);
    outline.name = 'virtual-base';
    this.group.add(outline);
    // the turning rim: a ring between the outline and RIM further out, with ticks
    const pts = [];
    const n = 64;
    for (const r of [dims.radius + 0.05, dims.radius + RIM]) {
      for (let i = 0; i < n; i++) {
        const a0 = (i / n) * Math.PI * 2, a1 = ((i + 1) / n) * Math.PI * 2;
        pts.push(new THREE.Vector3(r * Math.cos(a0), r * Math.sin(a0), 0.01), new THREE.Vector3(r * Math.cos(a1), r * Math.sin(a1), 0.01));
      }
    }
    for (let i = 0; i < 12; i++) {
      const a = (i / 12) * Math.PI * 2;
      pts.push(new THREE.Vector3((dims.radius + 0.05) * Math.cos(a), (dims.radius + 0.05) * Math.sin(a), 0.01),
        new THREE.Vector3((dims.radius + RIM) * Math.cos(a), (dims.radius + RIM) * Math.sin(a), 0.01));
    }
    const rim = new THREE.LineSegments(new THREE.BufferGeometry().setFromPoints(pts), lineMaterial(0xffff66, 0.8));
    rim.name = 'turning-rim';
    this.group.add(rim);
    // the confirm panel: behind the robot at chest height, turned to the viewer every frame
    const panel = new THREE.Mesh(new THREE.PlaneGeometry(0.36, 0.12), new THREE.MeshBasicMaterial({
      map: textTexture('Confirm registration', '#ffffff', { width: 512, height: 170, size: 52, border: '#4dff88' }),
      transparent: true, side: THREE.DoubleSide, depthWrite: false }));
    panel.name = 'confirm';
    panel.position.set(-0.45, 0, 1.2);
    this.group.add(panel);
    this.panel = panel;
    this.group.visible = this.active;
  },
  pose() {
    const q = new THREE.Quaternion().setFromAxisAngle(UP, this.yaw).multiply(Q_ZUP);
    return [[this.x, this.y, this.z], [q.x, q.y, q.z, q.w]];
  },
  setFromPose(pose) {
    const [p, q] = pose;
    this.x = p[0]; this.y = p[1]; this.z = p[2];
    const qYaw = new THREE.Quaternion(q[0], q[1], q[2], q[3]).multiply(Q_ZUP.clone().invert());
    this.yaw = 2 * Math.atan2(qYaw.y, qYaw.w);
  },
  begin() {
    const current = loadAnchor() || bridgeAnchor;
    if (current) this.setFromPose(current);
    this.active = true;
    drag = null;
    note = 'registration: move the magenta base onto the real one, then confirm';
    applyMode();
  },
  moveTo(x, z) { this.x = x; this.z = z; applyMode(); },
  setYaw(yaw) { this.yaw = yaw; applyMode(); },
  confirm() {
    const pose = this.pose();
    localStorage.setItem(ANCHOR_KEY, JSON.stringify({ position: pose[0], orientation: pose[1] }));
    if (socket && socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify({ type: 'anchor', pose }));
    else unsentAnchor = pose;
    this.active = false;
    drag = null;
    note = 'registration saved';
    applyMode();
    return pose;
  },
};

// Where base_link is in three's world, and what is drawn, for the current mode.
function applyMode() {
  const xr = renderer.xr.isPresenting;
  if (xr) {
    const pose = registration.active ? registration.pose() : (loadAnchor() || bridgeAnchor || registration.pose());
    setPose(base, pose);
  } else {
    base.position.set(0, 0, 0);
    base.quaternion.copy(Q_ZUP);
  }
  // In the headset the real arm is there: draw it depth-only, so holograms behind it are hidden.
  armMaterial.colorWrite = !xr;
  armMaterial.needsUpdate = true;
  // The table and the objects are real too: in the headset only their outlines, and only
  // while registering (they help to line up); on the desktop filled and outlined.
  for (const g of [world.table, ...world.objects.values()]) {
    if (!g) continue;
    g.visible = !xr || registration.active;
    g.children.forEach((c) => { if (!c.userData.outline) c.visible = !xr; });
  }
  if (world.base) world.base.visible = !xr;
  registration.group.visible = xr && registration.active;
  rays.forEach((r) => { r.visible = xr; });
  scene.background = xr ? null : DESKTOP_BACKGROUND;
  renderStatus();
  dirty = true;
}

// --- the tutorial (the study's tutorial phase) ---
let session = null;
const tutorial = { pad: null, layout: null, overlay: null, panel: null, loading: null };
async function updateTutorial() {
  const on = session && session.phase === 'tutorial';
  const pad = session ? session.pad : '';
  if (on && tutorial.pad !== pad && tutorial.loading !== pad) {
    tutorial.loading = pad;
    try {
      tutorial.layout = await fetchLayout(pad);
      tutorial.pad = pad;
      if (!tutorial.overlay) {
        tutorial.overlay = document.createElement('div');
        tutorial.overlay.id = 'tutorial';
        tutorial.overlay.className = 'tutorial';
        document.body.appendChild(tutorial.overlay);
      }
      drawTutorial(tutorial.overlay, tutorial.layout);
      await tutorialPanel(tutorial.layout);
    } catch (err) {
      note = `tutorial: ${err.message}`;
    } finally {
      tutorial.loading = null;
    }
  }
  if (tutorial.overlay) tutorial.overlay.hidden = !on || renderer.xr.isPresenting;
  if (tutorial.panel) tutorial.panel.visible = Boolean(on && renderer.xr.isPresenting);
  renderStatus();
  dirty = true;
}

// In the headset: the same drawing on a 1 m panel above the far edge of the table, facing the
// participant behind the robot (base_link: its normal along -x, upright along +z).
async function tutorialPanel(layout) {
  const img = new Image();
  img.src = `data:image/svg+xml;charset=utf-8,${encodeURIComponent(tutorialSvg(layout))}`;
  await img.decode();
  const canvas = document.createElement('canvas');
  canvas.width = 1200; canvas.height = 600;
  canvas.getContext('2d').drawImage(img, 0, 0, 1200, 600);
  const tex = new THREE.CanvasTexture(canvas);
  tex.colorSpace = THREE.SRGBColorSpace;
  if (tutorial.panel) { tutorial.panel.material.map.dispose(); tutorial.panel.material.map = tex; tutorial.panel.material.needsUpdate = true; return; }
  const panel = new THREE.Mesh(new THREE.PlaneGeometry(1.0, 0.5),
    new THREE.MeshBasicMaterial({ map: tex, transparent: true, side: THREE.DoubleSide, depthWrite: false }));
  panel.name = 'tutorial-panel';
  panel.quaternion.setFromRotationMatrix(new THREE.Matrix4().makeBasis(
    new THREE.Vector3(0, -1, 0), new THREE.Vector3(0, 0, 1), new THREE.Vector3(-1, 0, 0)));
  panel.position.set(1.1, 0, 1.35);
  panel.visible = false;
  base.add(panel);
  tutorial.panel = panel;
}

// --- XR session and input ---
const xrButton = XRButton.createButton(renderer, { optionalFeatures: ['hand-tracking'] });
// The mode XRButton offers: immersive-ar where supported, else immersive-vr (on HoloLens 2 both
// are see-through).
let xrMode = null;
if (navigator.xr) {
  navigator.xr.isSessionSupported('immersive-ar')
    .then(async (ar) => { xrMode = ar ? 'immersive-ar' : ((await navigator.xr.isSessionSupported('immersive-vr')) ? 'immersive-vr' : null); })
    .catch(() => { xrMode = null; });
}
if (!consoleView) document.body.appendChild(xrButton);  // the console's view is no headset

const controllers = [0, 1].map((i) => renderer.xr.getController(i));
const rays = [];
for (const c of controllers) {
  const ray = new THREE.Line(new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(0, 0, 0), new THREE.Vector3(0, 0, -3)]),
    lineMaterial(0x66ffff, 0.9));
  ray.name = 'ray';
  ray.visible = false;
  rays.push(ray);
  c.add(ray);
  scene.add(c);
  c.addEventListener('connected', (e) => { c.userData.inputSource = e.data; });
  c.addEventListener('disconnected', () => { c.userData.inputSource = null; if (drag && drag.controller === c) drag = null; });
  c.addEventListener('selectstart', () => onSelectStart(c));
  c.addEventListener('selectend', () => onRelease(c, 'select'));
  c.addEventListener('squeezestart', () => onSqueezeStart(c));
  c.addEventListener('squeezeend', () => onRelease(c, 'squeeze'));
}

let drag = null;   // {controller, mode: 'move'|'rotate', button, offset | angle0, yaw0}
let hold = null;   // {controller, t}
const raycaster = new THREE.Raycaster();
const floor = new THREE.Plane(UP.clone(), 0);

function aim(controller) {
  controller.updateMatrixWorld(true);
  const origin = new THREE.Vector3().setFromMatrixPosition(controller.matrixWorld);
  const dir = new THREE.Vector3(0, 0, -1).transformDirection(controller.matrixWorld);
  raycaster.set(origin, dir);
  return raycaster.ray;
}

function floorHit(controller) {
  floor.constant = -registration.y;   // the plane y = registration.y
  return aim(controller).intersectPlane(floor, new THREE.Vector3());
}

const angleOf = (h) => Math.atan2(-(h.z - registration.z), h.x - registration.x);

function onSelectStart(c) {
  if (!renderer.xr.isPresenting) return;
  if (!registration.active) { hold = { controller: c, t: performance.now() }; return; }
  aim(c);
  scene.updateMatrixWorld(true);
  if (registration.panel && raycaster.intersectObject(registration.panel).length) { registration.confirm(); return; }
  const h = floorHit(c);
  if (!h) return;
  const d = Math.hypot(h.x - registration.x, h.z - registration.z);
  const r = registration.dims.radius;
  if (d <= r + 0.05) drag = { controller: c, button: 'select', mode: 'move', dx: registration.x - h.x, dz: registration.z - h.z };
  else if (d <= r + RIM) drag = { controller: c, button: 'select', mode: 'rotate', angle0: angleOf(h), yaw0: registration.yaw };
}

function onSqueezeStart(c) {
  if (!renderer.xr.isPresenting || !registration.active) return;
  const h = floorHit(c);
  if (h) drag = { controller: c, button: 'squeeze', mode: 'rotate', angle0: angleOf(h), yaw0: registration.yaw };
}

function onRelease(c, button) {
  if (drag && drag.controller === c && drag.button === button) drag = null;
  if (hold && hold.controller === c) hold = null;
}

function updateInput(dt) {
  if (hold && (performance.now() - hold.t) / 1000 >= HOLD_S) { hold = null; registration.begin(); }
  if (!registration.active) return;
  if (drag) {
    const h = floorHit(drag.controller);
    if (h) {
      if (drag.mode === 'move') { registration.x = h.x + drag.dx; registration.z = h.z + drag.dz; }
      else registration.yaw = drag.yaw0 + (angleOf(h) - drag.angle0);
    }
  }
  for (const c of controllers) {
    const gp = c.userData.inputSource && c.userData.inputSource.gamepad;
    if (gp && gp.axes.length >= 4 && Math.abs(gp.axes[2]) > 0.15) registration.yaw -= gp.axes[2] * TURN_RATE * dt;
  }
  setPose(base, registration.pose());
  if (registration.panel) {
    // billboard: face the viewer, upright
    const cam = renderer.xr.getCamera();
    const target = new THREE.Vector3().setFromMatrixPosition(cam.matrixWorld);
    registration.panel.parent.updateMatrixWorld(true);
    const p = new THREE.Vector3().setFromMatrixPosition(registration.panel.matrixWorld);
    const yaw = Math.atan2(target.x - p.x, target.z - p.z);
    const world = new THREE.Quaternion().setFromAxisAngle(UP, yaw);
    const parentQ = new THREE.Quaternion();
    registration.panel.parent.getWorldQuaternion(parentQ);
    registration.panel.quaternion.copy(parentQ.invert().multiply(world));
  }
}

renderer.xr.addEventListener('sessionstart', () => {
  controls.enabled = false;
  document.getElementById('help').hidden = true;
  if (params.get('register') === '1' || !(loadAnchor() || bridgeAnchor)) registration.begin();
  applyMode();
  updateTutorial();
});
renderer.xr.addEventListener('sessionend', () => {
  controls.enabled = true;
  document.getElementById('help').hidden = false;
  registration.active = false;
  drag = null; hold = null;
  applyMode();
  updateTutorial();
});

// --- the loop ---
let frames = 0;
let lastT = 0;
renderer.setAnimationLoop((t) => {
  const dt = lastT ? Math.min(0.1, (t - lastT) / 1000) : 0;
  lastT = t;
  if (renderer.xr.isPresenting) updateInput(dt);
  else if (!dirty) return;
  dirty = false;
  renderer.render(scene, camera);
  frames++;
});

// --- for tests and the console: read the scene graph ---
function describe(obj) {
  obj.updateWorldMatrix(true, false);
  const p = new THREE.Vector3(), q = new THREE.Quaternion(), s = new THREE.Vector3();
  obj.matrixWorld.decompose(p, q, s);
  let visible = true;
  for (let o = obj; o; o = o.parent) visible = visible && o.visible;
  return { name: obj.name, position: p.toArray(), quaternion: q.toArray(), scale: s.toArray(), visible };
}
window.__rig = {
  THREE, scene, renderer, camera, base, xrDevice,
  ready: () => sceneInfo !== null,
  connected: () => connected,
  frames: () => frames,
  object: (name) => { const o = scene.getObjectByName(name); return o ? describe(o) : null; },
  holograms: () => [...holograms.values()].map((o) => ({ ...describe(o), kind: o.userData.kind, ns: o.userData.ns, id: o.userData.id, text: o.userData.text })),
  status: () => ({ text: statusBox.innerText, data: status, condition }),
  state: () => lastState,
  anchor: () => loadAnchor(),
  pad: () => ({ sent: padLoop.sent(), pad: padLoop.pad(), keys: padLoop.keys() }),
  session: () => session,
  tutorial: () => ({ pad: tutorial.pad, shown: Boolean(tutorial.overlay && !tutorial.overlay.hidden),
    text: tutorial.overlay ? tutorial.overlay.innerText : '', panel: tutorial.panel ? describe(tutorial.panel) : null }),
  registration: () => ({ active: registration.active, x: registration.x, y: registration.y, z: registration.z, yaw: registration.yaw, pose: registration.pose() }),
  register: registration,
  xr: {
    session: () => renderer.xr.getSession(),
    presenting: () => renderer.xr.isPresenting,
    mode: () => xrMode,
    blendMode: () => (renderer.xr.getSession() ? renderer.xr.getSession().environmentBlendMode : null),
    armColorWrite: () => armMaterial.colorWrite,
  },
};
