// snakenav view: the page's program (an ES module; 'three' and the OrbitControls module are
// inlined into the same HTML file and loaded from blob URLs, see snakenav/viewer/html.py).
// Data: the JSON block #snakenav-data (arrays as base64 little-endian float32 / uint8).
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const dbg = window.snakenavViewer;  // created by the loader: {ready, errors}
const D = JSON.parse(document.getElementById("snakenav-data").textContent);

function b64(text, Type) {
  const bin = atob(text);
  const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new Type(bytes.buffer);
}

const F = D.frames, S = D.snakes, N = D.nodes;
const time = b64(D.time, Float64Array);
const X = b64(D.x, Float32Array);  // (F, S, N, 3)
const R = D.radius, L = D.length;
const ring = 12;  // vertices around the tube

// -- renderer, scene, camera ------------------------------------------------------------------
const canvas = document.getElementById("view");
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xeef1f5);
const camera = new THREE.PerspectiveCamera(40, 1, 0.01 * L, 500 * L);
camera.up.set(0, 0, 1);
scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8070, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(-0.4, -0.6, 1.0);
scene.add(sun);
const controls = new OrbitControls(camera, canvas);
controls.enableDamping = false;

// -- ground -----------------------------------------------------------------------------------
const G = D.ground;
const gx0 = G.x0, gx1 = G.x1, gy0 = G.y0, gy1 = G.y1;
const cls = b64(G.cls, Uint8Array);  // (ny, nx), 255: no material
const palette = G.colours.map(c => new THREE.Color(c));
const none = new THREE.Color(0xcccccc);
let groundZ = G.height;
if (G.kind === "plane") {
  const data = new Uint8Array(4 * G.nx * G.ny);
  for (let i = 0; i < G.nx * G.ny; i++) {
    const c = cls[i] === 255 ? none : palette[cls[i]];
    data[4 * i] = Math.round(255 * c.r); data[4 * i + 1] = Math.round(255 * c.g);
    data[4 * i + 2] = Math.round(255 * c.b); data[4 * i + 3] = 255;
  }
  const tex = new THREE.DataTexture(data, G.nx, G.ny, THREE.RGBAFormat);
  tex.colorSpace = THREE.LinearSRGBColorSpace;
  tex.magFilter = THREE.NearestFilter;
  tex.needsUpdate = true;
  const dx = (gx1 - gx0) / Math.max(G.nx - 1, 1), dy = (gy1 - gy0) / Math.max(G.ny - 1, 1);
  const w = gx1 - gx0 + dx, h = gy1 - gy0 + dy;
  const mesh = new THREE.Mesh(new THREE.PlaneGeometry(w, h),
    new THREE.MeshBasicMaterial({ map: tex, color: 0xffffff }));
  mesh.position.set(0.5 * (gx0 + gx1), 0.5 * (gy0 + gy1), G.height);
  mesh.name = "ground";
  scene.add(mesh);
} else {
  // a height field: vertices on the raster, coloured by material and shaded by elevation
  const z = b64(G.z, Float32Array);
  let zmin = Infinity, zmax = -Infinity;
  for (const v of z) if (Number.isFinite(v)) { zmin = Math.min(zmin, v); zmax = Math.max(zmax, v); }
  groundZ = Number.isFinite(zmin) ? zmin : 0;
  const pos = new Float32Array(3 * G.nx * G.ny), col = new Float32Array(3 * G.nx * G.ny);
  const low = new THREE.Color(0x2f3a4a), c = new THREE.Color();
  for (let j = 0; j < G.ny; j++) for (let i = 0; i < G.nx; i++) {
    const k = j * G.nx + i;
    pos[3 * k] = gx0 + (gx1 - gx0) * i / (G.nx - 1);
    pos[3 * k + 1] = gy0 + (gy1 - gy0) * j / (G.ny - 1);
    pos[3 * k + 2] = Number.isFinite(z[k]) ? z[k] : groundZ;
    const e = zmax > zmin && Number.isFinite(z[k]) ? (z[k] - zmin) / (zmax - zmin) : 0.5;
    c.copy(cls[k] === 255 ? none : palette[cls[k]]).lerp(low, 0.55 * (1 - e));
    col[3 * k] = c.r; col[3 * k + 1] = c.g; col[3 * k + 2] = c.b;
  }
  const idx = [];
  for (let j = 0; j + 1 < G.ny; j++) for (let i = 0; i + 1 < G.nx; i++) {
    const a = j * G.nx + i, b = a + 1, d = a + G.nx, e = d + 1;
    if ([a, b, d, e].every(q => Number.isFinite(z[q]))) idx.push(a, b, e, a, e, d);
  }
  const geo = new THREE.BufferGeometry();
  geo.setAttribute("position", new THREE.BufferAttribute(pos, 3));
  geo.setAttribute("color", new THREE.BufferAttribute(col, 3));
  geo.setIndex(idx);
  geo.computeVertexNormals();
  const mesh = new THREE.Mesh(geo, new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide }));
  mesh.name = "ground";
  scene.add(mesh);
}

// -- snakes: tubes of radius R, a head ball, a head track ---------------------------------------
const endFrame = new Int32Array(S);
for (let s = 0; s < S; s++) {
  let k = 0;
  while (k + 1 < F && time[k + 1] <= D.endTime[s] + 1e-9) k++;
  endFrame[s] = k;
}
const snakes = [];
for (let s = 0; s < S; s++) {
  const colour = new THREE.Color(D.colours[s]);
  const geo = new THREE.BufferGeometry();
  geo.setAttribute("position", new THREE.BufferAttribute(new Float32Array(3 * N * ring), 3));
  geo.setAttribute("normal", new THREE.BufferAttribute(new Float32Array(3 * N * ring), 3));
  const idx = [];
  for (let i = 0; i + 1 < N; i++) for (let j = 0; j < ring; j++) {
    const a = i * ring + j, b = i * ring + (j + 1) % ring, c = a + ring, d = b + ring;
    idx.push(a, c, b, b, c, d);
  }
  geo.setIndex(idx);
  const body = new THREE.Mesh(geo, new THREE.MeshStandardMaterial({ color: colour, roughness: 0.55, metalness: 0.0 }));
  body.name = `snake-${s}`;
  body.frustumCulled = false;
  body.userData.snake = s;
  const head = new THREE.Mesh(new THREE.SphereGeometry(1.25, 16, 12),
    new THREE.MeshStandardMaterial({ color: colour.clone().multiplyScalar(0.55), roughness: 0.5 }));
  head.name = `head-${s}`;
  const tail = new THREE.Mesh(new THREE.SphereGeometry(1.0, 12, 8), body.material);
  const track = new Float32Array(3 * F);
  for (let k = 0; k < F; k++) {
    const o = ((k * S + s) * N + (N - 1)) * 3;
    track[3 * k] = X[o]; track[3 * k + 1] = X[o + 1]; track[3 * k + 2] = X[o + 2] + R;
  }
  const tgeo = new THREE.BufferGeometry();
  tgeo.setAttribute("position", new THREE.BufferAttribute(track, 3));
  const line = new THREE.Line(tgeo, new THREE.LineBasicMaterial({ color: colour }));
  line.frustumCulled = false;
  const group = new THREE.Group();
  group.add(body, head, tail, line);
  if (D.targets) {
    const [tx, ty] = D.targets[s];
    const circle = new THREE.Mesh(new THREE.RingGeometry(D.successRadius * 0.94, D.successRadius, 64),
      new THREE.MeshBasicMaterial({ color: colour, side: THREE.DoubleSide }));
    circle.position.set(tx, ty, groundZ + 0.2 * R);
    const disc = new THREE.Mesh(new THREE.CircleGeometry(D.successRadius * 0.94, 64),
      new THREE.MeshBasicMaterial({ color: colour, transparent: true, opacity: 0.22, side: THREE.DoubleSide }));
    disc.position.copy(circle.position);
    disc.visible = false;
    const pole = new THREE.Mesh(new THREE.CylinderGeometry(0.6 * R, 0.6 * R, 0.15 * L, 8),
      new THREE.MeshStandardMaterial({ color: colour }));
    pole.rotation.x = Math.PI / 2;
    pole.position.set(tx, ty, groundZ + 0.075 * L);
    group.add(circle, disc, pole);
    group.userData.disc = disc;
  }
  scene.add(group);
  snakes.push({ group, body, head, tail, line, visible: true });
}

const v = new THREE.Vector3(), t = new THREE.Vector3(), nrm = new THREE.Vector3(), bin = new THREE.Vector3();
const up = new THREE.Vector3(0, 0, 1), side = new THREE.Vector3(1, 0, 0);
let radiusScale = 1.0;

function node(k, s, i, out) {
  const o = ((k * S + s) * N + i) * 3;
  return out.set(X[o], X[o + 1], X[o + 2]);
}

function updateSnake(s, frame) {
  const k = Math.min(frame, endFrame[s]);
  const sn = snakes[s];
  const pos = sn.body.geometry.attributes.position.array, nor = sn.body.geometry.attributes.normal.array;
  const r = R * radiusScale;
  const a = new THREE.Vector3(), b = new THREE.Vector3(), p = new THREE.Vector3();
  for (let i = 0; i < N; i++) {
    node(k, s, Math.min(i + 1, N - 1), a);
    node(k, s, Math.max(i - 1, 0), b);
    t.subVectors(a, b).normalize();
    nrm.crossVectors(t, up);
    if (nrm.lengthSq() < 1e-12) nrm.crossVectors(t, side);
    nrm.normalize();
    bin.crossVectors(nrm, t).normalize();  // points up for a horizontal body
    node(k, s, i, p);
    for (let j = 0; j < ring; j++) {
      const ang = 2 * Math.PI * j / ring, c = Math.cos(ang), sn_ = Math.sin(ang);
      v.copy(nrm).multiplyScalar(c).addScaledVector(bin, sn_);
      const q = 3 * (i * ring + j);
      pos[q] = p.x + r * v.x; pos[q + 1] = p.y + r * v.y; pos[q + 2] = p.z + r * v.z;
      nor[q] = v.x; nor[q + 1] = v.y; nor[q + 2] = v.z;
    }
  }
  sn.body.geometry.attributes.position.needsUpdate = true;
  sn.body.geometry.attributes.normal.needsUpdate = true;
  sn.body.geometry.computeBoundingSphere();
  node(k, s, N - 1, p);
  sn.head.position.copy(p);
  sn.head.scale.setScalar(r);
  node(k, s, 0, p);
  sn.tail.position.copy(p);
  sn.tail.scale.setScalar(r);
  sn.line.geometry.setDrawRange(0, k + 1);
  if (sn.group.userData.disc) sn.group.userData.disc.visible = frame >= endFrame[s] && D.outcome[s] === "reached";
}

// -- user interface ---------------------------------------------------------------------------
const $ = id => document.getElementById(id);
$("title").textContent = D.title;
if (D.note) { $("note").textContent = D.note; $("note").hidden = false; }
const slider = $("scrub");
slider.max = String(F - 1);
const list = $("snakes");
const statusCells = [];
for (let s = 0; s < S; s++) {
  const row = document.createElement("label");
  row.className = "snake";
  const box = document.createElement("input");
  box.type = "checkbox"; box.checked = true; box.dataset.snake = String(s);
  box.addEventListener("change", () => { setVisible(s, box.checked); });
  const sw = document.createElement("span");
  sw.className = "swatch"; sw.style.background = D.colours[s];
  const name = document.createElement("span");
  name.className = "name"; name.textContent = D.labels[s];
  const st = document.createElement("span");
  st.className = "status";
  row.append(box, sw, name, st);
  list.append(row);
  statusCells.push(st);
}
function setVisible(s, on) {
  snakes[s].visible = on;
  snakes[s].group.visible = on;
  list.querySelectorAll("input")[s].checked = on;
  render();
}
function selectWhere(pred) { for (let s = 0; s < S; s++) setVisible(s, pred(s)); }
$("all").onclick = () => selectWhere(() => true);
$("none").onclick = () => selectWhere(() => false);
if (D.targets) {
  $("reached").hidden = false; $("missed").hidden = false;
  $("reached").onclick = () => selectWhere(s => D.outcome[s] === "reached");
  $("missed").onclick = () => selectWhere(s => D.outcome[s] !== "reached");
}

let frame = 0, simTime = 0, playing = false, speed = 1, last = null, renders = 0;
const fmt = x => x.toFixed(2);
function status(s) {
  const k = Math.min(frame, endFrame[s]);
  const over = frame >= endFrame[s];  // its run has ended (reached, failed, timed out, or the end)
  let d = "";
  if (D.targets) {
    const o = ((k * S + s) * N + (N - 1)) * 3;
    d = `d = ${fmt(Math.hypot(X[o] - D.targets[s][0], X[o + 1] - D.targets[s][1]) / L)} L`;
  }
  if (!over) return D.targets ? `going, ${d}` : "moving";
  const when = `at ${time[endFrame[s]].toFixed(1)} s`;
  if (D.outcome[s] === "reached") return `reached ${when}, ${d}`;
  if (D.outcome[s] === "missed") return `missed (time out), ${d}`;
  if (D.outcome[s] === "failed") return `failed ${when}`;
  return `finished ${when}`;
}

const centre = new THREE.Vector3(), prevCentre = new THREE.Vector3();
function visibleCentre(out) {
  out.set(0, 0, 0);
  let n = 0;
  for (let s = 0; s < S; s++) if (snakes[s].visible) {
    const k = Math.min(frame, endFrame[s]);
    for (const i of [0, N >> 1, N - 1]) { node(k, s, i, v); out.add(v); n++; }
  }
  return n ? out.multiplyScalar(1 / n) : null;
}

function setFrame(k, keepTime = false) {
  const before = visibleCentre(prevCentre) ? prevCentre.clone() : null;
  frame = Math.max(0, Math.min(F - 1, k | 0));
  if (!keepTime) simTime = time[frame];
  for (let s = 0; s < S; s++) updateSnake(s, frame);
  slider.value = String(frame);
  $("time").textContent = `t = ${fmt(time[frame])} s / ${fmt(time[F - 1])} s`;
  for (let s = 0; s < S; s++) statusCells[s].textContent = status(s);
  if ($("follow").checked && before && visibleCentre(centre)) {
    const dlt = centre.clone().sub(before);
    camera.position.add(dlt);
    controls.target.add(dlt);
    controls.update();
  }
  render();
}

function render() { renderer.render(scene, camera); renders++; }

function resize() {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  render();
}

function frameAt(tm) {
  let lo = 0, hi = F - 1;
  while (lo < hi) { const m = (lo + hi + 1) >> 1; if (time[m] <= tm + 1e-9) lo = m; else hi = m - 1; }
  return lo;
}

let ticks = 0;
function tick(now) {
  ticks++;
  if (playing) {
    if (last !== null) simTime += speed * (now - last) / 1000;
    last = now;
    if (simTime >= time[F - 1]) { simTime = time[F - 1]; setPlaying(false); }
    const k = frameAt(simTime);
    if (k !== frame) setFrame(k, true);
  }
  requestAnimationFrame(tick);
}

function setPlaying(on) {
  playing = on;
  last = null;
  if (on && frame >= F - 1) { simTime = 0; setFrame(0); }
  $("play").textContent = on ? "\u275a\u275a pause" : "\u25b6 play";
}

$("play").onclick = () => setPlaying(!playing);
slider.addEventListener("input", () => { setPlaying(false); setFrame(Number(slider.value)); });
$("speed").addEventListener("change", () => { speed = Number($("speed").value); });
$("thick").addEventListener("change", () => { radiusScale = Number($("thick").value); setFrame(frame, true); });
controls.addEventListener("change", render);
window.addEventListener("resize", resize);
window.addEventListener("keydown", e => {
  if (e.key === " ") { setPlaying(!playing); e.preventDefault(); }
  if (e.key === "ArrowRight") setFrame(frame + 1);
  if (e.key === "ArrowLeft") setFrame(frame - 1);
});

function viewAll(mode) {
  const box = new THREE.Box3();
  for (let k = 0; k < F; k += Math.max(1, (F / 50) | 0)) for (let s = 0; s < S; s++) {
    for (const i of [0, N - 1]) box.expandByPoint(node(k, s, i, v));
  }
  if (D.targets) for (const [tx, ty] of D.targets) box.expandByPoint(v.set(tx, ty, groundZ));
  box.expandByScalar(0.3 * L);
  const c = box.getCenter(new THREE.Vector3()), size = box.getSize(new THREE.Vector3());
  const r = 0.5 * Math.max(size.x, size.y, 0.5 * L) / Math.tan(THREE.MathUtils.degToRad(camera.fov / 2));
  controls.target.copy(c);
  if (mode === "top") camera.position.set(c.x, c.y - 1e-3 * r, c.z + 1.05 * r);
  else camera.position.set(c.x + 0.35 * r, c.y - 0.95 * r, c.z + 0.75 * r);
  controls.update();
  render();
}
$("view3d").onclick = () => viewAll("3d");
$("viewtop").onclick = () => viewAll("top");

// -- start ------------------------------------------------------------------------------------
resize();
viewAll(D.view || "3d");
setFrame(0);
requestAnimationFrame(tick);

Object.defineProperties(dbg, {  // live values (Object.assign would copy them once)
  frame: { get: () => frame }, time: { get: () => time[frame] }, renders: { get: () => renders },
  ticks: { get: () => ticks }, simTime: { get: () => simTime }, playing: { get: () => playing },
});
Object.assign(dbg, {
  THREE, nSnakes: S, frames: F, nodes: N,
  setFrame, play: () => setPlaying(true), pause: () => setPlaying(false), viewAll,
  drawnSnakes: () => snakes.filter(sn => sn.group.visible && sn.body.visible
    && sn.body.geometry.attributes.position.count === N * ring && sn.group.parent === scene).length,
  headPositions: () => snakes.map(sn => sn.head.position.toArray()),
  statusTexts: () => statusCells.map(c => c.textContent),
  timeText: () => $("time").textContent,
  cameraTarget: () => controls.target.toArray(),
  render,
});
dbg.loadMs = performance.now();
dbg.ready = true;
