/* Run page: interactive 3-D view of a mesh (GLB from the API) with three.js, served locally. */
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

const box = document.getElementById("viewer");
const canvas = document.getElementById("viewer-canvas");
const msg = box.querySelector(".viewer-msg");
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xeef1f5);
scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8f99, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 2.2);
sun.position.set(3, 5, 4);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(40, 1, 0.01, 1000);
const controls = new OrbitControls(camera, canvas);
controls.enableDamping = true;
let current = null;

function resize() {
  const w = box.clientWidth, h = box.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}

function frame(object) {
  const bounds = new THREE.Box3().setFromObject(object);
  const sphere = bounds.getBoundingSphere(new THREE.Sphere());
  const r = sphere.radius || 1;
  const dist = r / Math.sin(THREE.MathUtils.degToRad(camera.fov / 2)) * 0.9;
  camera.position.copy(sphere.center).add(new THREE.Vector3(0.6, -0.9, 0.7).normalize().multiplyScalar(dist));
  camera.up.set(0, 0, 1);  // sdfrecon scenes are z-up
  camera.near = dist / 100;
  camera.far = dist * 100;
  camera.updateProjectionMatrix();
  controls.target.copy(sphere.center);
  controls.update();
}

function load(url) {
  box.dataset.state = "loading";
  msg.textContent = "loading " + url + " …";
  new GLTFLoader().load(url, gltf => {
    if (current) scene.remove(current);
    current = gltf.scene;
    let triangles = 0, vertices = 0, anyColored = false;
    current.traverse(o => {
      if (o.isMesh) {
        const colored = !!o.geometry.getAttribute("color");
        anyColored = anyColored || colored;
        o.material = new THREE.MeshStandardMaterial({ color: colored ? 0xffffff : 0xd9773a, vertexColors: colored,
                                                      roughness: 0.55, metalness: 0.05, side: THREE.DoubleSide });
        const pos = o.geometry.getAttribute("position");
        vertices += pos ? pos.count : 0;
        triangles += o.geometry.index ? o.geometry.index.count / 3 : (pos ? pos.count / 3 : 0);
      }
    });
    scene.add(current);
    frame(current);
    renderer.render(scene, camera);
    msg.textContent = `${vertices} vertices, ${Math.round(triangles)} triangles${anyColored ? ", vertex colours" : ""}`;
    box.dataset.state = "ready";
    box.dataset.triangles = String(Math.round(triangles));
    box.dataset.colored = String(anyColored);
  }, undefined, err => {
    box.dataset.state = "error";
    msg.textContent = "could not load the mesh: " + (err && err.message ? err.message : err);
    console.error("mesh viewer:", err);
  });
}

new ResizeObserver(resize).observe(box);
resize();
renderer.setAnimationLoop(() => { controls.update(); renderer.render(scene, camera); });
const select = document.getElementById("mesh-select");
if (select) select.addEventListener("change", () => load(select.value));
load(box.dataset.src);
