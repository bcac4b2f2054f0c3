// CognitiveReality operator client: the live map (TSDF mesh + Gaussians + objects), ray selection,
// push-to-talk, the confirmation cards and the mission's events; desktop and WebXR immersive-vr.
// Map frame: z up, metres. three.js is y up: every map thing lives under `mapRoot` (rotated -90° about x).
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { PLYLoader } from "three/addons/loaders/PLYLoader.js";
import { SparkRenderer, SplatMesh } from "@sparkjsdev/spark";
import { encodeWav, Recorder } from "./audio.js";
import { Api, ApiError, EventStream } from "./api.js";
import { SceneStream } from "./stream.js";
import { RemoteStereo } from "./stereo.js";

const $ = (id) => document.getElementById(id);
const SESSION = sessionStorage.getItem("cogreal.session") || `op-${Math.random().toString(36).slice(2, 10)}`;
sessionStorage.setItem("cogreal.session", SESSION);

const state = {
  role: null, scene: null, selection: null, highlights: new Set(), proposals: new Map(),
  trail: [], frames: 0, fpsFrames: 0, fps: 0, loadedAt: null, meshVersion: null, gaussiansVersion: null,
  lastReply: null, xr: false, headPoses: 0, errors: [],
};
window.cogreal = { state, session: SESSION };
let stream = null;  // the scene stream (SceneStream), once connected
let dirty = 2;  // frames still to draw (see the frame loop)  // read by the browser tests and handy in the console

// -- rendering ------------------------------------------------------------------------------------
const view = $("view");
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
renderer.xr.enabled = true;
view.appendChild(renderer.domElement);
const scene3 = new THREE.Scene();
scene3.background = new THREE.Color(0x14161a);
const camera = new THREE.PerspectiveCamera(60, 1, 0.05, 200);
camera.position.set(6, 7, 9);
const controls = new OrbitControls(camera, renderer.domElement);
controls.enableDamping = false;
scene3.add(new THREE.HemisphereLight(0xffffff, 0x333344, 2.2));
const spark = new SparkRenderer({ renderer });
scene3.add(spark);
const mapRoot = new THREE.Group();
mapRoot.rotation.x = -Math.PI / 2;  // map z up -> three y up
scene3.add(mapRoot);
const layers = { mesh: new THREE.Group(), gaussians: new THREE.Group(), objects: new THREE.Group(),
  robot: new THREE.Group(), proposals: new THREE.Group(), places: new THREE.Group() };
for (const g of Object.values(layers)) mapRoot.add(g);
const grid = new THREE.GridHelper(20, 20, 0x335, 0x223);
grid.rotation.x = Math.PI / 2;  // in mapRoot: the z = 0 floor plane
mapRoot.add(grid);

function resize() {
  const w = view.clientWidth || 1, h = view.clientHeight || 1;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}
window.addEventListener("resize", () => { resize(); window.cogreal.redraw?.(); });
resize();

// -- API ------------------------------------------------------------------------------------------
const api = new Api(() => sessionStorage.getItem("cogreal.token"));
function showError(err) {
  const el = $("error");
  const msg = err instanceof ApiError ? err.userMessage() : `Unexpected error: ${err && err.message ? err.message : err}`;
  state.errors.push(msg);
  el.textContent = msg;
  el.hidden = false;
}
function clearError() { $("error").hidden = true; }
function status(text) { $("status").textContent = text; }

// -- objects, quality, highlights, selection ------------------------------------------------------
const LABEL_COLORS = {};
function labelColor(label) {
  if (!LABEL_COLORS[label]) {
    let h = 0;
    for (const ch of label) h = (h * 31 + ch.charCodeAt(0)) >>> 0;
    LABEL_COLORS[label] = new THREE.Color().setHSL((h % 360) / 360, 0.65, 0.55);
  }
  return LABEL_COLORS[label];
}
function qualityColor(obj) {
  // PSNR 15 dB (red) .. 30 dB (green); coverage below 0.5 darkens it
  const p = obj.quality && obj.quality.psnr_db != null ? obj.quality.psnr_db : null;
  if (p == null) return new THREE.Color(0x888888);
  const t = Math.min(1, Math.max(0, (p - 15) / 15));
  const c = new THREE.Color().setHSL(t * 0.33, 0.9, 0.5);
  return c.multiplyScalar(0.5 + 0.5 * Math.min(1, (obj.coverage ?? 1) / 0.5));
}
function textSprite(text, color = "#ffffff") {
  const c = document.createElement("canvas");
  const ctx = c.getContext("2d");
  ctx.font = "bold 28px system-ui, sans-serif";
  c.width = Math.ceil(ctx.measureText(text).width) + 16;
  c.height = 40;
  ctx.font = "bold 28px system-ui, sans-serif";
  ctx.fillStyle = "rgba(0,0,0,0.6)";
  ctx.fillRect(0, 0, c.width, c.height);
  ctx.fillStyle = color;
  ctx.fillText(text, 8, 29);
  const tex = new THREE.CanvasTexture(c);
  tex.colorSpace = THREE.SRGBColorSpace;
  const s = new THREE.Sprite(new THREE.SpriteMaterial({ map: tex, depthTest: false, transparent: true }));
  s.scale.set(c.width / 260, c.height / 260, 1);
  s.renderOrder = 10;
  return s;
}
const objectViews = new Map();  // id -> {box, fill, label, obj}
function boxOf(obj) {
  const lo = obj.aabb.min, hi = obj.aabb.max;
  return new THREE.Box3(new THREE.Vector3(...lo), new THREE.Vector3(...hi));
}
function renderObjects() {
  window.cogreal.redraw?.();
  stream?.setHighlights(state.highlights);  // an object's Gaussians light up with its box
  const objs = state.scene ? state.scene.objects.filter((o) => o.status === "active") : [];
  const keep = new Set(objs.map((o) => o.id));
  for (const [id, v] of objectViews) {
    if (!keep.has(id)) { layers.objects.remove(v.group); objectViews.delete(id); }
  }
  const quality = $("show-quality").checked;
  for (const obj of objs) {
    let v = objectViews.get(obj.id);
    const box = boxOf(obj);
    const size = box.getSize(new THREE.Vector3()), center = box.getCenter(new THREE.Vector3());
    if (!v || v.key !== JSON.stringify([obj.aabb, obj.label])) {
      if (v) layers.objects.remove(v.group);
      const group = new THREE.Group();
      const geo = new THREE.BoxGeometry(size.x, size.y, size.z);
      const edges = new THREE.LineSegments(new THREE.EdgesGeometry(geo), new THREE.LineBasicMaterial({ color: 0xffffff }));
      const fill = new THREE.Mesh(geo, new THREE.MeshBasicMaterial({ color: 0xffffff, transparent: true, opacity: 0.12, depthWrite: false }));
      const label = textSprite(`${obj.label} #${obj.id}`);
      label.position.set(0, 0, size.z / 2 + 0.18);
      label.rotation.set(0, 0, 0);
      group.add(edges, fill, label);
      group.position.copy(center);
      layers.objects.add(group);
      v = { group, edges, fill, label, key: JSON.stringify([obj.aabb, obj.label]) };
      objectViews.set(obj.id, v);
    }
    v.obj = obj;
    const selected = state.selection && state.selection.id === obj.id;
    const lit = state.highlights.has(obj.id);
    const base = quality ? qualityColor(obj) : labelColor(obj.label);
    v.edges.material.color.copy(selected ? new THREE.Color(0xffffff) : lit ? new THREE.Color(0xffcc33) : base);
    v.edges.material.linewidth = selected ? 3 : 1;
    v.fill.material.color.copy(lit ? new THREE.Color(0xffcc33) : base);
    v.fill.material.opacity = selected ? 0.45 : lit ? 0.35 : quality ? 0.4 : 0.12;
    v.group.scale.setScalar(selected ? 1.04 : 1);
  }
}

// -- robot: pose, trail, planned path; named places ------------------------------------------------
const robotBody = new THREE.Mesh(new THREE.CylinderGeometry(0.22, 0.22, 0.3, 24), new THREE.MeshStandardMaterial({ color: 0x3aa0ff }));
robotBody.rotation.x = Math.PI / 2;  // cylinder axis along map z
const robotNose = new THREE.Mesh(new THREE.ConeGeometry(0.1, 0.25, 12), new THREE.MeshStandardMaterial({ color: 0xffffff }));
robotNose.rotation.z = -Math.PI / 2;
robotNose.position.set(0.3, 0, 0.15);
const robot = new THREE.Group();
robot.add(robotBody, robotNose);
robot.visible = false;
layers.robot.add(robot);
const trailLine = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: 0x3aa0ff }));
layers.robot.add(trailLine);
function robotXY(pose) {  // a Scene Model RobotPose {position, yaw} or a tools Pose2D {x, y, yaw}
  if (!pose) return null;
  return pose.position ? { x: pose.position[0], y: pose.position[1], yaw: pose.yaw ?? 0 } : { x: pose.x, y: pose.y, yaw: pose.yaw ?? 0 };
}
// The pose arrives as 'robot' events on /v1/events (bounded rate, server side); the scene poll's pose
// only counts while no event has come for 3 s (no stream, or an old server), so that a poll's older
// sample never drags the trail back.
function updateRobot(raw, source = "poll") {
  const pose = robotXY(raw);
  if (!pose) return;
  if (source === "event") { state.robotEventAt = performance.now(); state.robotEvents = (state.robotEvents || 0) + 1; }
  else if (state.robotEventAt && performance.now() - state.robotEventAt < 3000) return;
  window.cogreal.redraw?.();
  state.robot = pose;
  robot.visible = true;
  robot.position.set(pose.x, pose.y, 0.15);
  robot.rotation.z = pose.yaw;
  const last = state.trail[state.trail.length - 1];
  if (!last || Math.hypot(last[0] - pose.x, last[1] - pose.y) > 0.05) {
    state.trail.push([pose.x, pose.y]);
    if (state.trail.length > 2000) state.trail.shift();
    trailLine.geometry.setFromPoints(state.trail.map(([x, y]) => new THREE.Vector3(x, y, 0.03)));
  }
}
function renderPlaces(places) {
  layers.places.clear();
  for (const p of places) {
    if (!p.point) continue;
    const s = textSprite(`⌖ ${p.place}`, "#9fe");
    s.position.set(p.point[0], p.point[1], (p.point[2] ?? 0) + 0.3);
    layers.places.add(s);
  }
}
function renderProposals() {
  layers.proposals.clear();
  for (const p of state.proposals.values()) {
    if (p.status !== "pending" && p.status !== "accepted") continue;
    const pts = [];
    if (state.robot && p.status === "pending") pts.push(new THREE.Vector3(state.robot.x, state.robot.y, 0.05));
    for (const w of p.waypoints || []) pts.push(new THREE.Vector3(w.pose.x, w.pose.y, 0.05));
    const color = p.status === "pending" ? 0xffcc33 : 0x33dd77;
    if (pts.length > 1) layers.proposals.add(new THREE.Line(new THREE.BufferGeometry().setFromPoints(pts), new THREE.LineDashedMaterial({ color, dashSize: 0.15, gapSize: 0.08 })).computeLineDistances());
    const goal = (p.waypoints || [])[p.waypoints.length - 1];
    if (goal) {
      const ring = new THREE.Mesh(new THREE.RingGeometry(0.18, 0.26, 32), new THREE.MeshBasicMaterial({ color, side: THREE.DoubleSide }));
      ring.position.set(goal.pose.x, goal.pose.y, 0.04);
      layers.proposals.add(ring);
    }
  }
}

// -- the map's artefacts: mesh (PLY) and Gaussians (3DGS PLY), polled with ETags -------------------
const etags = { mesh: null, gaussians: null };
async function loadArtifact(kind) {
  const r = await api.raw(`/v1/scene/${kind}`, { headers: etags[kind] ? { "If-None-Match": etags[kind] } : {} });
  if (r.status === 304 || r.status === 404) return;
  if (!r.ok) throw await ApiError.from(r);
  etags[kind] = r.headers.get("ETag");
  const version = Number(r.headers.get("X-Scene-Version"));
  const bytes = await r.arrayBuffer();
  if (kind === "mesh") {
    showMesh(bytes, version);
  } else {
    const splats = new SplatMesh({ fileBytes: new Uint8Array(bytes) });
    await splats.initialized;
    for (const old of [...layers.gaussians.children]) { layers.gaussians.remove(old); old.dispose?.(); }
    layers.gaussians.add(splats);
    state.gaussiansVersion = version;
    dirty = 30;  // Spark sorts splats over a few frames
  }
}
function showMesh(bytes, version) {
  const geo = new PLYLoader().parse(bytes.buffer ? bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength) : bytes);
  geo.computeVertexNormals();
  const mat = new THREE.MeshStandardMaterial({ vertexColors: geo.hasAttribute("color"), roughness: 0.9 });
  layers.mesh.clear();
  layers.mesh.add(new THREE.Mesh(geo, mat));
  state.meshVersion = version;
  window.cogreal.redraw();
}
async function pollArtifacts() {
  if (stream && stream.version != null) return;  // the scene stream delivers both
  for (const kind of ["mesh", "gaussians"]) {
    try { await loadArtifact(kind); } catch (e) { if (!(e instanceof ApiError && e.status === 404)) showError(e); }
  }
}

// -- the scene stream (/v1/stream): snapshot + deltas applied to Spark in place; polling is the fallback --
function startStream() {
  const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/v1/stream`;
  stream = new SceneStream({
    url, token: sessionStorage.getItem("cogreal.token"),
    onMesh: (group, version) => {  // the stream's mesh: one THREE.Mesh per TSDF block, updated in place
      if (group.parent !== layers.mesh) { layers.mesh.clear(); layers.mesh.add(group); }
      state.meshVersion = version;
      window.cogreal.redraw();
    },
    onChange: () => {
      if (!stream.group.parent) {
        for (const old of [...layers.gaussians.children]) { layers.gaussians.remove(old); old.dispose?.(); }
        layers.gaussians.add(stream.group);
      }
      state.gaussiansVersion = stream.version;
      dirty = Math.max(dirty, 30);
    },
    onState: (s, info) => { if (s === "closed" && info.code >= 4000) showError(new ApiError(info.code - 4000, "stream", `Scene stream: ${info.reason}`)); },
  }).connect();
  stream.setHighlights(state.highlights);
  window.cogreal.stream = stream;
}

// -- remote stereo: the host renders both eyes from this head pose (desktop: the orbit camera, +-32 mm) ----
let stereo = null;
const IPD = 0.064;
function eyePoses() {
  const inv = new THREE.Matrix4().copy(mapRoot.matrixWorld).invert();
  const xrCams = renderer.xr.isPresenting ? renderer.xr.getCamera().cameras : null;
  return [0, 1].map((i) => {
    const cam = xrCams && xrCams[i] ? xrCams[i] : camera;
    const world = cam.matrixWorld.clone();
    if (!xrCams) world.multiply(new THREE.Matrix4().makeTranslation((i === 0 ? -1 : 1) * IPD / 2, 0, 0));
    const fov = cam.isPerspectiveCamera && !xrCams ? cam.fov : THREE.MathUtils.radToDeg(2 * Math.atan(1 / cam.projectionMatrix.elements[5]));
    return { matrix: new THREE.Matrix4().multiplyMatrices(inv, world).toArray(), fov_y_deg: fov };
  });
}
let lastStereoPose = "", lastStereoSent = 0;
function sendStereoPose() {
  if (!stereo) return;
  const eyes = eyePoses(), key = JSON.stringify(eyes), now = performance.now();
  stereo.reproject(eyes);  // a late frame follows the head until the host's next one arrives
  if (key === lastStereoPose && now - lastStereoSent < 500) return;  // unchanged: a keep-alive twice a second
  lastStereoPose = key;
  lastStereoSent = now;
  stereo.sendPose(eyes);
}
// In a headset the host's eyes are the view: each eye's frame on a quad in front of that eye that only
// that eye sees (three.js renders XR camera L with layer 1 and R with layer 2), filling its field of view.
// The quads are children of the head camera (three.js moves it with the XR pose inside render), placed at
// each eye's offset from the head, so they follow the head in the frame being drawn.
scene3.add(camera);
const eyeQuads = [0, 1].map((i) => {
  const tex = new THREE.CanvasTexture($(i === 0 ? "eye-left" : "eye-right"));
  tex.colorSpace = THREE.SRGBColorSpace;
  const q = new THREE.Mesh(new THREE.PlaneGeometry(1, 1), new THREE.MeshBasicMaterial({ map: tex, depthTest: false, depthWrite: false }));
  q.layers.set(i + 1);
  q.renderOrder = 1000;
  q.frustumCulled = false;
  q.matrixAutoUpdate = false;
  q.visible = false;
  camera.add(q);
  return q;
});
window.cogreal.eyeQuads = eyeQuads;
function placeEyeQuads() {
  const on = Boolean(stereo) && renderer.xr.isPresenting;
  const head = on ? renderer.xr.getCamera() : null;
  const cams = head ? head.cameras : [];
  eyeQuads.forEach((q, i) => {
    const cam = cams[i];
    q.visible = Boolean(cam);
    if (!cam) return;
    const p = cam.projectionMatrix.elements, d = 1.0;
    const h = 2 * d / p[5], w = 2 * d / p[0];  // the eye's frustum at distance d (symmetric part)
    const eyeInHead = new THREE.Matrix4().copy(head.matrixWorld).invert().multiply(cam.matrixWorld);
    q.matrix.copy(eyeInHead).multiply(new THREE.Matrix4().makeTranslation(0, 0, -d)).multiply(new THREE.Matrix4().makeScale(w, h, 1));
    q.matrixWorldNeedsUpdate = true;
    q.material.map.needsUpdate = true;  // new frame or a reprojected redraw of the eye's canvas
    state.stereoXrDraws = (state.stereoXrDraws || 0) + 1;
  });
}

async function setRemoteStereo(on) {
  $("stereo").hidden = !on;
  // the host renders the map: the page keeps only its overlays (boxes, robot, paths)
  layers.gaussians.visible = !on && $("show-gaussians").checked;
  window.cogreal.redraw();
  if (!on) { stereo?.stop(); stereo = null; window.cogreal.stereo = null; return; }
  try {
    stereo = await new RemoteStereo({ api, canvases: [$("eye-left"), $("eye-right")], session: SESSION, quality: () => $("show-quality").checked }).start();
    window.cogreal.stereo = stereo;
    lastStereoPose = "";
    sendStereoPose();
  } catch (e) { $("remote-stereo").checked = false; $("stereo").hidden = true; stereo = null; showError(e); }
}
$("remote-stereo").addEventListener("change", () => setRemoteStereo($("remote-stereo").checked));
setInterval(sendStereoPose, 33);

// -- scene + session polling ----------------------------------------------------------------------
let fitted = false;
async function refreshScene() {
  const sc = await api.json("/v1/scene");
  state.scene = sc;
  renderObjects();
  updateRobot(sc.robot);
  if (!fitted && sc.bounds) {
    fitted = true;
    const lo = sc.bounds.aabb.min, hi = sc.bounds.aabb.max;
    const c = new THREE.Vector3((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0);
    const span = Math.max(hi[0] - lo[0], hi[1] - lo[1], 2);
    const target = mapRoot.localToWorld(c.clone());
    controls.target.copy(target);
    camera.position.copy(mapRoot.localToWorld(new THREE.Vector3(c.x - span * 0.15, c.y - span * 0.9, span * 0.95)));
    controls.update();
  }
}
async function refreshSession() {
  const r = await api.raw(`/v1/sessions/${encodeURIComponent(SESSION)}`);
  if (r.status === 404) return;  // a session opens with its first request
  if (!r.ok) throw await ApiError.from(r);
  const s = await r.json();
  state.highlights = new Set(s.highlights || []);
  renderObjects();
}
async function refreshProposals() {
  const list = await api.json(`/v1/proposals?session_id=${encodeURIComponent(SESSION)}`);
  for (const p of list) state.proposals.set(p.proposal_id, p);
  renderCards();
  renderProposals();
}
async function refreshPlaces() {
  try {
    const r = await api.json("/v1/tools/recall", { method: "POST", body: "{}" });
    renderPlaces((r.memories || []).filter((m) => m.kind === "place"));
  } catch { /* places are optional decoration */ }
}

// -- the confirmation cards -----------------------------------------------------------------------
function objectLabel(id) {
  const o = state.scene && state.scene.objects.find((x) => x.id === id);
  return o ? `${o.label} #${id}` : `#${id}`;
}
function renderCards() {
  const el = $("cards");
  const list = [...state.proposals.values()].sort((a, b) => b.created_at - a.created_at).slice(0, 8);
  if (!list.length) { el.innerHTML = '<p class="muted">No pending proposals.</p>'; return; }
  el.replaceChildren(...list.map((p) => {
    const card = document.createElement("div");
    card.className = `card ${p.status}`;
    card.dataset.proposal = p.proposal_id;
    const targets = (p.targets || []).map((t) => objectLabel(t.resolved_id)).join(", ") || "a point";
    const goal = (p.waypoints || [])[p.waypoints.length - 1];
    const h = document.createElement("div");
    h.innerHTML = `<strong>${p.mission}</strong> → <span class="target"></span>`;
    h.querySelector(".target").textContent = targets;
    const meta = document.createElement("div");
    meta.className = "meta";
    meta.textContent = `${goal ? `goal (${goal.pose.x.toFixed(2)}, ${goal.pose.y.toFixed(2)})` : ""} · v${p.scene_version} · ${p.status}${p.message ? ` · ${p.message}` : ""}`;
    card.append(h, meta);
    if (p.status === "pending" && state.role === "operator") {
      for (const [cls, text, verb] of [["accept", "Accept", "accept"], ["decline", "Decline", "decline"]]) {
        const b = document.createElement("button");
        b.className = cls;
        b.textContent = text;
        b.setAttribute("aria-label", `${text} ${p.mission} to ${targets}`);
        b.onclick = () => decide(p.proposal_id, verb);
        card.append(b);
      }
    }
    return card;
  }));
}
async function decide(id, verb) {
  clearError();
  try {
    const out = await api.json(`/v1/proposals/${encodeURIComponent(id)}/${verb}`, { method: "POST", allow409: true });
    if (out.proposal) state.proposals.set(id, out.proposal);
    status(out.message || `${verb}: ${out.status}`);
    await refreshProposals();
  } catch (e) { showError(e); }
}
window.cogreal.decide = decide;
// show a proposal the server sent elsewhere (tests: the card a role would get, rendered for this role)
window.cogreal.showProposal = (p) => { state.proposals.set(p.proposal_id, p); renderCards(); };

// -- selection: the same ray as the VR controller, in the map frame --------------------------------
const raycaster = new THREE.Raycaster();
function mapRay(originWorld, dirWorld) {
  const inv = new THREE.Matrix4().copy(mapRoot.matrixWorld).invert();
  const o = originWorld.clone().applyMatrix4(inv);
  const d = dirWorld.clone().transformDirection(inv);
  return { origin: [o.x, o.y, o.z], direction: [d.x, d.y, d.z] };
}
function pick(originWorld, dirWorld) {
  const ray = mapRay(originWorld, dirWorld);
  const r = new THREE.Ray(new THREE.Vector3(...ray.origin), new THREE.Vector3(...ray.direction));
  let best = null;
  for (const [id, v] of objectViews) {
    const hit = r.intersectBox(boxOf(v.obj), new THREE.Vector3());
    if (hit) {
      const d = hit.distanceTo(r.origin);
      if (!best || d < best.d) best = { id, d, point: hit };
    }
  }
  let point = best ? best.point : null;
  if (!best && r.direction.z < -1e-6) {  // the floor (z = 0)
    const t = -r.origin.z / r.direction.z;
    point = r.origin.clone().addScaledVector(r.direction, t);
  }
  state.selection = { id: best ? best.id : null, ray, point: point ? [point.x, point.y, point.z] : null };
  $("selection").textContent = best ? `Selected ${objectLabel(best.id)}` : point ? `Floor point (${point.x.toFixed(2)}, ${point.y.toFixed(2)})` : "Nothing selected.";
  renderObjects();
  return state.selection;
}
let downAt = null;
renderer.domElement.addEventListener("pointerdown", (e) => { downAt = [e.clientX, e.clientY]; });
renderer.domElement.addEventListener("pointerup", (e) => {
  if (!downAt || Math.hypot(e.clientX - downAt[0], e.clientY - downAt[1]) > 4) return;  // a drag orbits
  const rect = renderer.domElement.getBoundingClientRect();
  const ndc = new THREE.Vector2(((e.clientX - rect.left) / rect.width) * 2 - 1, -((e.clientY - rect.top) / rect.height) * 2 + 1);
  raycaster.setFromCamera(ndc, camera);
  pick(raycaster.ray.origin, raycaster.ray.direction);
});
window.cogreal.worldOf = (id) => {  // three-world centre of an object (tests aim the XR controller)
  const v = objectViews.get(id);
  return v ? v.group.getWorldPosition(new THREE.Vector3()).toArray() : null;
};
window.cogreal.project = (id) => {  // CSS pixel of an object's centre (tests)
  const v = objectViews.get(id);
  if (!v) return null;
  const p = v.group.getWorldPosition(new THREE.Vector3()).project(camera);
  const rect = renderer.domElement.getBoundingClientRect();
  return { x: rect.left + ((p.x + 1) / 2) * rect.width, y: rect.top + ((1 - p.y) / 2) * rect.height };
};

// -- requests: typed and spoken -------------------------------------------------------------------
function grounding(form) {
  const s = state.selection;
  if (!s) return;
  form.append("ray", [...s.ray.origin, ...s.ray.direction].map((n) => n.toFixed(4)).join(","));
  if (s.id != null) form.append("selected_ids", String(s.id));
}
async function sendPtt(form) {
  clearError();
  form.append("session_id", SESSION);
  grounding(form);
  status("Thinking…");
  try {
    const out = await api.json("/v1/ptt", { method: "POST", body: form });
    showReply(out);
    if (out.proposal) state.proposals.set(out.proposal.proposal_id, out.proposal);
    renderCards();
    renderProposals();
    await refreshSession();
    status("Ready.");
  } catch (e) { status("Ready."); showError(e); }
}
function showReply(out) {
  state.lastReply = out;
  const el = $("reply");
  el.replaceChildren();
  const t = document.createElement("div");
  t.className = "transcript";
  t.textContent = `“${out.transcript}”`;
  const r = document.createElement("div");
  r.textContent = out.reply;
  const l = document.createElement("div");
  l.className = "latency";
  l.textContent = Object.entries(out.latency_ms || {}).map(([k, v]) => `${k} ${Math.round(v)} ms`).join(" · ");
  el.append(t, r, l);
  if ($("speak").checked && window.speechSynthesis) speechSynthesis.speak(new SpeechSynthesisUtterance(out.reply));
}
$("ask").addEventListener("submit", (e) => {
  e.preventDefault();
  const text = $("utterance").value.trim();
  if (!text) return;
  const f = new FormData();
  f.append("transcript", text);
  $("utterance").value = "";
  sendPtt(f);
});

const recorder = new Recorder();
async function pttStart() {
  if (recorder.active) return;
  clearError();
  try {
    await recorder.start();
    $("ptt").classList.add("recording");
    $("ptt").setAttribute("aria-pressed", "true");
    status("Listening…");
  } catch (e) { showError(new ApiError(0, "microphone", `The microphone is not available: ${e.message || e}`)); }
}
async function pttStop() {
  if (!recorder.active) return;
  $("ptt").classList.remove("recording");
  $("ptt").setAttribute("aria-pressed", "false");
  const { samples, rate } = await recorder.stop();
  if (samples.length < rate * 0.2) {
    showError(new ApiError(0, "audio", "Nothing was recorded: hold the button while you speak."));
    status("Ready.");
    return;
  }
  const f = new FormData();
  f.append("audio", new Blob([encodeWav(samples, rate)], { type: "audio/wav" }), "ptt.wav");
  state.audioSent = (state.audioSent || 0) + 1;
  await sendPtt(f);
}
$("ptt").addEventListener("pointerdown", (e) => { e.preventDefault(); pttStart(); });
$("ptt").addEventListener("pointerup", pttStop);
$("ptt").addEventListener("pointerleave", pttStop);
window.addEventListener("keydown", (e) => { if (e.code === "Space" && !e.repeat && document.activeElement.tagName !== "INPUT") { e.preventDefault(); pttStart(); } });
window.addEventListener("keyup", (e) => { if (e.code === "Space" && document.activeElement.tagName !== "INPUT") { e.preventDefault(); pttStop(); } });

// -- the operator's viewpoint ---------------------------------------------------------------------
let lastPoseSent = 0;
async function sendOperatorPose(worldPos, worldDir) {
  const now = performance.now();
  if (now - lastPoseSent < 500 || !state.role || state.role === "viewer") return;
  lastPoseSent = now;
  const inv = new THREE.Matrix4().copy(mapRoot.matrixWorld).invert();
  const p = worldPos.clone().applyMatrix4(inv), d = worldDir.clone().transformDirection(inv);
  const body = JSON.stringify({ x: p.x, y: p.y, yaw: Math.atan2(d.y, d.x) });
  try {
    await api.json(`/v1/sessions/${encodeURIComponent(SESSION)}/operator_pose`, { method: "PUT", body });
    state.headPoses += 1;
  } catch (e) { showError(e); }
}
controls.addEventListener("end", () => sendOperatorPose(camera.position, camera.getWorldDirection(new THREE.Vector3())));

// -- WebXR immersive-vr: controller ray + trigger selects, squeeze (grip) held = push-to-talk ------
const rayGeo = new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(0, 0, 0), new THREE.Vector3(0, 0, -5)]);
for (const i of [0, 1]) {
  const c = renderer.xr.getController(i);
  c.add(new THREE.Line(rayGeo, new THREE.LineBasicMaterial({ color: 0xffcc33 })));
  c.addEventListener("select", () => {
    const o = c.getWorldPosition(new THREE.Vector3());
    const d = new THREE.Vector3(0, 0, -1).applyQuaternion(c.getWorldQuaternion(new THREE.Quaternion()));
    pick(o, d);
  });
  c.addEventListener("squeezestart", pttStart);
  c.addEventListener("squeezeend", pttStop);
  scene3.add(c);
}
async function setupXR() {
  if (!navigator.xr || !(await navigator.xr.isSessionSupported("immersive-vr").catch(() => false))) return;
  const b = $("enter-xr");
  b.hidden = false;
  b.onclick = async () => {
    try {
      const s = await navigator.xr.requestSession("immersive-vr", { optionalFeatures: ["local-floor"] });
      renderer.xr.setReferenceSpaceType("local-floor");
      await renderer.xr.setSession(s);
      state.xr = true;
      s.addEventListener("end", () => { state.xr = false; });
    } catch (e) { showError(new ApiError(0, "xr", `Could not start VR: ${e.message || e}`)); }
  };
}
window.cogreal.setupXR = setupXR;

// -- events: SSE over fetch (the token rides in a header), reconnect with Last-Event-ID -------------
function logEvent(text) {
  const li = document.createElement("li");
  li.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  $("events").prepend(li);
  while ($("events").children.length > 60) $("events").lastChild.remove();
}
const events = new EventStream(api, `/v1/events?robot=true&session_id=${encodeURIComponent(SESSION)}`, {
  onEvent: async (type, data) => {
    if (type === "scene_version") { await refreshScene().catch(showError); logEvent(`map v${data.version}`); }
    else if (type === "highlights") { state.highlights = new Set(data.object_ids || []); renderObjects(); }
    else if (type === "proposal") { state.proposals.set(data.proposal_id, data); renderCards(); renderProposals(); logEvent(`proposal ${data.mission} ${data.status}`); }
    else if (type === "mission") { logEvent(`robot: ${data.mission} ${data.status}`); state.lastMission = data; await refreshScene().catch(() => {}); }
    else if (type === "robot") { updateRobot(data.pose, "event"); }
  },
  onState: (s) => { state.eventsOpen = s === "open"; if (s === "lost") status("Connection lost: reconnecting…"); else if (s === "open") status("Connected."); },
});

// -- connect --------------------------------------------------------------------------------------
async function connect() {
  clearError();
  try {
    const me = await api.json("/v1/me");
    state.role = me.role;
    $("role").textContent = `role: ${me.role}`;
    status("Connected.");
    const t0 = performance.now();
    if (!stream && !new URLSearchParams(location.search).has("nostream")) startStream();
    await refreshScene();
    await Promise.all([refreshSession(), refreshProposals(), refreshPlaces(), pollArtifacts()]);
    state.loadedAt = performance.now() - t0;
    events.start();
    setupXR();
  } catch (e) { status("Not connected."); showError(e); }
}
$("login").addEventListener("submit", (e) => {
  e.preventDefault();
  sessionStorage.setItem("cogreal.token", $("token").value.trim());
  connect();
});
for (const id of ["show-mesh", "show-gaussians", "show-quality"]) $(id).addEventListener("change", () => {
  layers.mesh.visible = $("show-mesh").checked;
  layers.gaussians.visible = $("show-gaussians").checked;
  renderObjects();
});
if (sessionStorage.getItem("cogreal.token")) { $("token").value = sessionStorage.getItem("cogreal.token"); connect(); }

// the scene: on each scene_version / mission event; polled at 1 Hz only while the event stream is
// down, else every 10 s as a safety net
let lastScenePoll = 0;
setInterval(() => {
  if (!state.role) return;
  const due = state.eventsOpen ? 10000 : 1000;
  if (performance.now() - lastScenePoll < due) return;
  lastScenePoll = performance.now();
  refreshScene().catch(() => {});
}, 1000);
setInterval(() => { if (state.role) pollArtifacts(); }, 5000);

// -- the frame loop -------------------------------------------------------------------------------
// Frames are drawn when something changed (software GL on a laptop stays cool, the CPU stays free for
// the rest); in VR every frame; with #continuous in the URL every frame too (the fps benchmark).
const continuous = location.hash.includes("continuous");
controls.autoRotate = location.hash.includes("orbit");  // #orbit: the view turns by itself (benchmarks)
window.cogreal.redraw = () => { dirty = Math.max(dirty, 2); };
controls.addEventListener("change", window.cogreal.redraw);
new MutationObserver(window.cogreal.redraw).observe($("panel"), { subtree: true, childList: true });
let fpsT = performance.now();
const headInMap = new THREE.Vector3(), mapInverse = new THREE.Matrix4();
renderer.setAnimationLoop(() => {
  if (controls.autoRotate) controls.update();
  if (stream) {  // the server picks a bounded resident set around the head
    const head = renderer.xr.isPresenting ? renderer.xr.getCamera() : camera;
    head.getWorldPosition(headInMap).applyMatrix4(mapInverse.copy(mapRoot.matrixWorld).invert());
    stream.setPose(headInMap.x, headInMap.y, headInMap.z);
  }
  if (!dirty && !continuous && !renderer.xr.isPresenting) return;
  dirty = Math.max(0, dirty - 1);
  placeEyeQuads();
  renderer.render(scene3, camera);
  state.frames += 1;
  state.fpsFrames += 1;
  const now = performance.now();
  if (now - fpsT > 1000) {
    state.fps = (state.fpsFrames * 1000) / (now - fpsT);
    state.fpsFrames = 0;
    fpsT = now;
    const live = stream && stream.version != null ? ` · stream v${stream.version}, lag ${Math.round(stream.lagMs)} ms, ${stream.resident.size} Gaussians` : "";
    $("stats").textContent = `${state.fps.toFixed(1)} fps · mesh v${state.meshVersion ?? "-"} · Gaussians v${state.gaussiansVersion ?? "-"}${live}`;
  }
  if (renderer.xr.isPresenting) {
    const head = renderer.xr.getCamera();
    sendOperatorPose(head.getWorldPosition(new THREE.Vector3()), head.getWorldDirection(new THREE.Vector3()));
  }
});
