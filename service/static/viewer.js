/* Mesh viewer (three.js from npm, served locally): run page and compare page.

   Every `.viewer[data-src]` element of the page becomes a MeshViewer of the GLB at data-src, with
   optional data-error (the mesh's per-vertex distance to the ground truth, a float32 .npy written
   at evaluation, as a fraction of the ground truth's bounding-box diagonal), data-error-to (what
   the distance is measured to: mesh | sdf | points) and data-gt (the ground truth as GLB).
   One toolbar (#viewer-tools) drives all viewers of the page: display mode (shaded, normals,
   wireframe, error), the ground-truth overlay and the error colour scale; with several viewers
   (compare page) their cameras move together.

   A textured mesh (an export's textured.glb) is shown shaded with its texture. Buttons with
   data-view-mesh (a GLB url of #mesh-select's options: the run page's exports) load that mesh.

   State for tests and scripts: each viewer element's data-state (loading | ready | error),
   data-mode, data-triangles, data-colored, data-textured, data-error-state (none | ready | error: …),
   data-gt-state. */
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

// viridis (matplotlib), 9 stops in sRGB: dark purple = on the ground truth, yellow = at the scale's top
const VIRIDIS = ["#440154", "#472d7b", "#3b528b", "#2c728e", "#21918c", "#28ae80", "#5ec962", "#addc30", "#fde725"]
  .map(h => new THREE.Color().setStyle(h, THREE.SRGBColorSpace));
const MODES = ["shaded", "normals", "wireframe", "error"];
const TO_TEXT = { mesh: "ground-truth mesh", sdf: "exact surface", points: "nearest ground-truth point" };

/** The colour (linear RGB, into `out`) of t in [0, 1] on viridis. */
function viridis(t, out) {
  const x = Math.min(1, Math.max(0, t)) * (VIRIDIS.length - 1);
  const i = Math.min(VIRIDIS.length - 2, Math.floor(x));
  return out.copy(VIRIDIS[i]).lerp(VIRIDIS[i + 1], x - i);
}

/** Parse a little-endian float32 1-D .npy (NumPy's format, versions 1–3) into a Float32Array. */
export function parseNpy(buf) {
  const u8 = new Uint8Array(buf);
  if (u8.length < 10 || u8[0] !== 0x93 || String.fromCharCode(...u8.slice(1, 6)) !== "NUMPY")
    throw new Error("not a .npy file");
  const dv = new DataView(buf), v1 = u8[6] === 1;
  const hlen = v1 ? dv.getUint16(8, true) : dv.getUint32(8, true), start = v1 ? 10 : 12;
  const header = new TextDecoder("latin1").decode(u8.slice(start, start + hlen));
  if (!/'descr':\s*'<f4'/.test(header) || /'fortran_order':\s*True/.test(header))
    throw new Error("expected little-endian float32 values, got " + header.trim());
  const shape = /'shape':\s*\((\d+),?\)/.exec(header);
  if (!shape) throw new Error("expected a 1-D array, got " + header.trim());
  const n = Number(shape[1]), off = start + hlen;
  if (buf.byteLength < off + 4 * n) throw new Error(`truncated: ${n} values announced`);
  return new Float32Array(buf.slice(off, off + 4 * n));
}

function quantile(values, q) {
  const s = Float32Array.from(values).sort();
  return s.length ? s[Math.min(s.length - 1, Math.floor(q * (s.length - 1)))] : 0;
}

function fetchOk(url, what) {
  return fetch(url).then(r => { if (!r.ok) throw new Error(`${what}: HTTP ${r.status}`); return r; });
}

function loadGltf(url) {
  return new Promise((resolve, reject) => new GLTFLoader().load(url, resolve, undefined, reject));
}

export class MeshViewer {
  /** A viewer drawing into `box` (a .viewer element holding a canvas and a .viewer-msg). */
  constructor(box) {
    this.box = box;
    this.canvas = box.querySelector("canvas");
    this.msg = box.querySelector(".viewer-msg");
    const up = (box.dataset.up || "0,0,1").split(",").map(Number);
    this.up = up.length === 3 && up.every(Number.isFinite) && up.some(v => v) ? up : [0, 0, 1];
    this.renderer = new THREE.WebGLRenderer({ canvas: this.canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0xeef1f5);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8f99, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 2.2);
    sun.position.set(3, 5, 4);
    this.scene.add(sun);
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.01, 1000);
    this.controls = new OrbitControls(this.camera, this.canvas);
    this.controls.enableDamping = true;
    this.controls.listenToKeyEvents(this.canvas);  // arrows pan, shift + arrows orbit (canvas focused)
    this.mode = "shaded";
    this.errorMax = null;          // the colour scale's top (fraction of the diagonal); null: auto
    this.showGt = false;
    this.object = null; this.gt = null; this.errors = null; this.meshes = [];
    this.listeners = [];
    // frames on demand, not in a loop: an idle page costs no GPU (or, headless, CPU) time
    this.pending = false;
    this.controls.addEventListener("change", () => this.requestRender());
    new ResizeObserver(() => this.resize()).observe(box);
    this.resize();
  }

  /** Draw a frame soon (once however often asked before it); damping asks for more while it moves. */
  requestRender() {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      const moving = this.controls.update();
      this.renderer.render(this.scene, this.camera);
      if (moving) this.requestRender();
    });
  }

  resize() {
    const w = this.box.clientWidth || 300, h = this.box.clientHeight || 200;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.requestRender();
  }

  frame(object) {
    const sphere = new THREE.Box3().setFromObject(object).getBoundingSphere(new THREE.Sphere());
    const r = sphere.radius || 1;
    const dist = r / Math.sin(THREE.MathUtils.degToRad(this.camera.fov / 2)) * 0.9;
    // the data's up axis (data-up: the dataset's, e.g. y for the bunny and the cow; z by default),
    // the view from the front-left, above; the offset's axes are a cyclic permutation of x, y, z
    const up = this.up, k = [0, 1, 2].reduce((a, i) => (Math.abs(up[i]) > Math.abs(up[a]) ? i : a), 2);
    const axis = i => new THREE.Vector3().setComponent(i, 1);
    const offset = axis((k + 1) % 3).multiplyScalar(0.6).add(axis((k + 2) % 3).multiplyScalar(-0.9))
      .add(axis(k).multiplyScalar(0.7 * Math.sign(up[k] || 1)));
    this.camera.up.copy(axis(k).multiplyScalar(Math.sign(up[k] || 1)));
    this.camera.position.copy(sphere.center).add(offset.normalize().multiplyScalar(dist));
    this.camera.near = dist / 100;
    this.camera.far = dist * 100;
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(sphere.center);
    this.controls.update();
    this.home = { center: sphere.center.clone(), radius: r, dist };
    this.requestRender();
  }

  /** Load a mesh: {src: GLB url, error: .npy url or null, errorTo, gt: GLB url or null}. */
  async load({ src, error = null, errorTo = null, gt = null }) {
    const box = this.box, token = (this.token = (this.token || 0) + 1);  // a later load supersedes this one
    box.dataset.state = "loading";
    box.dataset.errorState = error ? "loading" : "none";
    box.dataset.gtState = gt ? "loading" : "none";
    this.msg.textContent = "loading " + src + " …";
    this.errorTo = errorTo;
    try {
      const gltf = await loadGltf(src);
      if (token !== this.token) return;
      if (this.object) this.scene.remove(this.object);
      if (this.gt) { this.scene.remove(this.gt); this.gt = null; }
      this.object = gltf.scene;
      this.meshes = [];
      let triangles = 0, vertices = 0, colored = false, textured = false;
      const found = [];
      this.object.traverse(o => { if (o.isMesh) found.push(o); });  // collected first: wires are added below
      found.forEach(o => {
        const g = o.geometry, pos = g.getAttribute("position");
        g.userData.rgb = g.getAttribute("color") || null;
        colored = colored || !!g.userData.rgb;
        o.userData.map = (o.material && o.material.map) || null;  // kept: apply() replaces the material
        textured = textured || !!o.userData.map;
        vertices += pos ? pos.count : 0;
        triangles += g.index ? g.index.count / 3 : (pos ? pos.count / 3 : 0);
        const wire = new THREE.Mesh(g, new THREE.MeshBasicMaterial({ color: 0x1d232b, wireframe: true, transparent: true, opacity: 0.45 }));
        wire.visible = false;
        o.add(wire);
        this.meshes.push({ mesh: o, wire });
      });
      this.vertices = vertices;
      this.scene.add(this.object);
      this.frame(this.object);
      this.msg.textContent = `${vertices} vertices, ${Math.round(triangles)} triangles${colored ? ", vertex colours" : ""}${textured ? ", texture" : ""}`;
      box.dataset.triangles = String(Math.round(triangles));
      box.dataset.colored = String(colored);
      box.dataset.textured = String(textured);
      this.errors = null;
      if (error) await this.loadErrors(error);
      this.apply();
      box.dataset.state = "ready";
      this.emit("loaded");
      if (gt) this.loadGt(gt, token);  // the overlay follows; the mesh is usable meanwhile
    } catch (err) {
      box.dataset.state = "error";
      this.msg.textContent = "could not load the mesh: " + (err && err.message ? err.message : err);
      console.error("mesh viewer:", err);
    }
  }

  async loadErrors(url) {
    try {
      const values = parseNpy(await (await fetchOk(url, "vertex error")).arrayBuffer());
      if (values.length !== this.vertices)
        throw new Error(`${values.length} error values for a mesh of ${this.vertices} vertices`);
      let k = 0;
      for (const { mesh } of this.meshes) {
        const n = mesh.geometry.getAttribute("position").count;
        mesh.geometry.userData.err = values.subarray(k, k + n);
        mesh.geometry.userData.errColors = new THREE.BufferAttribute(new Float32Array(3 * n), 3);
        k += n;
      }
      this.errors = { values, p95: quantile(values, 0.95), median: quantile(values, 0.5), max: values.reduce((a, b) => Math.max(a, b), 0) };
      this.box.dataset.errorState = "ready";
    } catch (err) {
      this.errors = null;
      this.box.dataset.errorState = "error: " + (err && err.message ? err.message : err);
      this.msg.textContent += " · no error colours (" + (err && err.message ? err.message : err) + ")";
      console.warn("mesh viewer:", err);  // the mesh itself is fine: a warning, not an error
    }
  }

  async loadGt(url, token) {
    try {
      const gltf = await loadGltf(url);
      if (token !== this.token) return;  // another mesh was picked meanwhile
      this.gt = gltf.scene;
      this.gt.traverse(o => {
        if (o.isMesh) o.material = new THREE.MeshStandardMaterial({ color: 0x2a6fc8, transparent: true, opacity: 0.3,
                                                                   depthWrite: false, side: THREE.DoubleSide, roughness: 0.7 });
        else if (o.isPoints) o.material = new THREE.PointsMaterial({ color: 0x2a6fc8, size: 2, sizeAttenuation: false });
      });
      this.gt.visible = this.showGt;
      this.scene.add(this.gt);
      this.box.dataset.gtState = "ready";
      this.requestRender();
    } catch (err) {
      this.box.dataset.gtState = "error";
      console.warn("mesh viewer: ground truth:", err);
    }
  }

  /** The colour scale's top in use (fraction of the diagonal): the chosen one, else the 95th percentile. */
  scaleMax() {
    return this.errorMax || (this.errors ? Math.max(this.errors.p95, 1e-6) : null);
  }

  /** Set the display: mode (shaded | normals | wireframe | error), the overlay, the error scale. */
  set({ mode, gt, errorMax } = {}) {
    if (mode !== undefined) {
      if (!MODES.includes(mode)) throw new Error("unknown mode " + mode);
      this.mode = mode === "error" && !this.errors ? "shaded" : mode;
    }
    if (gt !== undefined) this.showGt = !!gt;
    if (errorMax !== undefined) this.errorMax = errorMax;
    this.apply();
  }

  apply() {
    const mode = this.mode, top = this.scaleMax(), c = new THREE.Color();
    for (const { mesh, wire } of this.meshes) {
      const g = mesh.geometry;
      let material;
      if (mode === "normals") {
        material = new THREE.MeshNormalMaterial({ side: THREE.DoubleSide });
      } else if (mode === "error" && g.userData.err) {
        const e = g.userData.err, attr = g.userData.errColors;
        for (let i = 0; i < e.length; i++) {
          viridis(e[i] / top, c);
          attr.setXYZ(i, c.r, c.g, c.b);
        }
        attr.needsUpdate = true;
        g.setAttribute("color", attr);
        material = new THREE.MeshStandardMaterial({ vertexColors: true, roughness: 0.8, metalness: 0, side: THREE.DoubleSide });
      } else {
        if (g.userData.rgb) g.setAttribute("color", g.userData.rgb); else g.deleteAttribute("color");
        const map = mode === "shaded" ? mesh.userData.map : null;
        const colored = !!g.userData.rgb && mode === "shaded" && !map;
        material = new THREE.MeshStandardMaterial({
          color: mode === "wireframe" ? 0xf4f5f7 : (colored || map ? 0xffffff : 0xd9773a), vertexColors: colored, map,
          roughness: 0.55, metalness: 0.05, side: THREE.DoubleSide,
          polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1 });  // the wire stays in front
      }
      if (mesh.material) mesh.material.dispose();
      mesh.material = material;
      wire.visible = mode === "wireframe";
    }
    if (this.gt) this.gt.visible = this.showGt;
    this.box.dataset.mode = this.mode;
    this.requestRender();
    this.emit("display");
  }

  /** Take another viewer's view relative to each one's own framing: the same direction and up,
      the same zoom and pan as fractions of the mesh's size (runs of one scene: the same camera). */
  follow(other) {
    if (!this.home || !other.home) return;
    const k = this.home.radius / other.home.radius;
    const pan = other.controls.target.clone().sub(other.home.center).multiplyScalar(k);
    const rel = other.camera.position.clone().sub(other.controls.target).multiplyScalar(k);
    this.controls.target.copy(this.home.center).add(pan);
    this.camera.position.copy(this.controls.target).add(rel);
    this.camera.up.copy(other.camera.up);
    this.camera.lookAt(this.controls.target);
    this.camera.near = other.camera.near * k; this.camera.far = other.camera.far * k;
    this.camera.updateProjectionMatrix();
    this.requestRender();
  }

  on(fn) { this.listeners.push(fn); }
  emit(what) { this.listeners.forEach(fn => fn(what, this)); }
}

/** The colour bar of the error mode: viridis from 0 to `top` (fraction of the diagonal), in %. */
function drawColorBar(bar, top, to) {
  bar.innerHTML = "";
  const stops = VIRIDIS.map((c, i) => `#${c.getHexString(THREE.SRGBColorSpace)} ${(100 * i / (VIRIDIS.length - 1)).toFixed(1)}%`);
  const title = Object.assign(document.createElement("div"), { className: "cb-title",
    textContent: `distance to the ${TO_TEXT[to] || "ground truth"}, % of the diagonal` });
  const ramp = Object.assign(document.createElement("div"), { className: "cb-ramp" });
  ramp.style.background = `linear-gradient(to right, ${stops.join(", ")})`;
  ramp.setAttribute("role", "img");
  ramp.setAttribute("aria-label", `colour scale from 0 to ${(100 * top).toPrecision(3)} % of the diagonal`);
  const ticks = Object.assign(document.createElement("div"), { className: "cb-ticks" });
  [0, 0.5, 1].forEach(f => {
    const s = document.createElement("span");
    s.textContent = (f === 1 ? "≥ " : "") + (f === 0 ? "0" : (100 * top * f).toPrecision(2)) + " %";
    ticks.appendChild(s);
  });
  bar.append(title, ramp, ticks);
}

/** The toolbar that drives `viewers` (all of the page): mode radios, overlay checkbox, scale. */
function buildTools(tools, viewers) {
  const anyError = () => viewers.some(v => v.errors), anyGt = () => viewers.some(v => v.box.dataset.gtState !== "none");
  tools.innerHTML = "";
  const modes = Object.assign(document.createElement("fieldset"), { className: "modes" });
  modes.appendChild(Object.assign(document.createElement("legend"), { textContent: "display" }));
  const radios = {};
  MODES.forEach(m => {
    const lab = document.createElement("label");
    const r = Object.assign(document.createElement("input"), { type: "radio", name: "viewer-mode-" + tools.id, value: m });
    r.checked = m === viewers[0].mode;
    r.addEventListener("change", () => { if (r.checked) viewers.forEach(v => v.set({ mode: m })); refresh(); });
    radios[m] = r;
    lab.append(r, " " + (m === "error" ? "error to GT" : m));
    modes.appendChild(lab);
  });
  const gtLab = document.createElement("label");
  const gt = Object.assign(document.createElement("input"), { type: "checkbox", id: tools.id + "-gt" });
  gt.addEventListener("change", () => viewers.forEach(v => v.set({ gt: gt.checked })));
  gtLab.append(gt, " ground truth");
  const scaleLab = document.createElement("label");
  const scale = Object.assign(document.createElement("select"), { id: tools.id + "-scale" });
  [["auto", "auto (95th pct)"], ["0.25", "0.25 %"], ["0.5", "0.5 %"], ["1", "1 %"], ["2", "2 %"], ["5", "5 %"]].forEach(([v, t]) =>
    scale.appendChild(Object.assign(document.createElement("option"), { value: v, textContent: t })));
  scale.addEventListener("change", () => { applyScale(); refresh(); });
  scaleLab.append("scale ", scale);
  tools.append(modes, gtLab, scaleLab);
  const bars = viewers.map(v => {
    const bar = Object.assign(document.createElement("div"), { className: "colorbar" });
    bar.hidden = true;
    v.box.appendChild(bar);
    return bar;
  });
  function applyScale() {
    // one scale for all viewers: the same colour means the same error side by side
    const auto = Math.max(...viewers.map(v => (v.errors ? v.errors.p95 : 0)), 1e-6);
    const top = scale.value === "auto" ? auto : Number(scale.value) / 100;
    viewers.forEach(v => v.set({ errorMax: top }));
  }
  function refresh() {
    radios.error.disabled = !anyError();
    radios.error.parentElement.title = anyError() ? "colour by the distance to the ground truth" : "no per-vertex error for this mesh (no ground truth)";
    gt.disabled = !anyGt();
    scale.disabled = !anyError();
    viewers.forEach((v, i) => {
      bars[i].hidden = v.mode !== "error";
      if (v.mode === "error") drawColorBar(bars[i], v.scaleMax(), v.errorTo);
    });
    const m = viewers[0].mode;
    if (radios[m] && !radios[m].checked) radios[m].checked = true;
  }
  viewers.forEach(v => v.on(what => { if (what === "loaded") { applyScale(); v.set({ mode: radios.error.checked ? "error" : v.mode, gt: gt.checked }); } refresh(); }));
  refresh();
}

/** Cameras that move together: moving one moves the others. */
function syncCameras(viewers) {
  let leader = null;
  viewers.forEach(v => v.controls.addEventListener("change", () => {
    if (leader && leader !== v) return;
    leader = v;
    viewers.forEach(o => { if (o !== v) { o.follow(v); o.controls.update(); } });
    leader = null;
  }));
  // a mesh that loads after another takes its camera, so that they start aligned
  viewers.forEach(v => v.on(what => {
    if (what !== "loaded") return;
    const first = viewers.find(o => o !== v && o.object && o.box.dataset.state === "ready");
    if (first) { v.follow(first); v.controls.update(); }
  }));
}

function optionsOf(el) {
  const d = el.dataset;
  return { src: d.src, error: d.error || null, errorTo: d.errorTo || null, gt: d.gt || null };
}

const boxes = [...document.querySelectorAll(".viewer[data-src]")];
const viewers = boxes.map(b => new MeshViewer(b));
const tools = document.getElementById("viewer-tools");
if (tools && viewers.length) buildTools(tools, viewers);
if (viewers.length > 1) syncCameras(viewers);
viewers.forEach(v => v.load(optionsOf(v.box)));
const select = document.getElementById("mesh-select");
if (select && viewers.length) select.addEventListener("change", () => viewers[0].load(optionsOf(select.selectedOptions[0])));
document.querySelectorAll("[data-view-mesh]").forEach(b => b.addEventListener("click", () => {
  const opt = select && [...select.options].find(o => o.value === b.dataset.viewMesh);
  if (!opt || !viewers.length) return;
  select.value = opt.value;
  viewers[0].load(optionsOf(opt));
  viewers[0].box.scrollIntoView({ block: "nearest" });
}));
window.SdfViewers = viewers;
