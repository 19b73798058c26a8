// baker's viewer: a baked .glb lit by its lightmap, with orbit controls, exposure and the
// lightmap on or off. tools/view.py serves it; the URL says what to do:
//   ?model=URL                      view one asset (mode=view, the default)
//   &eye=x,y,z&target=x,y,z&fov=60  the camera (default: framing the asset)
//   &exposure=X                     default: the bake's (extras.baker.exposure), else 1
//   &lightmap=off                   start with the lightmap off
//   &shading=standard               three.js's MeshStandardMaterial instead of the exact Lambert
//   &mode=screenshot&size=512       render one frame, POST it as PNG to /report/screenshot
//   &mode=check&models=URL,URL...   load each, POST what the loader built to /report/check
// Colours: linear tone mapping (radiance x exposure, clipped) and sRGB output, as baker's
// --bake-into basecolor and tools/render_view.py apply them.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { EXTENSION, MOZLightmapExtension } from "./lightmap.js";

const params = new URLSearchParams(location.search);
const mode = params.get("mode") || "view";
const capture = mode !== "view";
document.body.classList.toggle("capture", capture);

window.addEventListener("error", (event) => fail(event.message || String(event.error)));
window.addEventListener("unhandledrejection", (event) => fail(String(event.reason && event.reason.message || event.reason)));

function fail(message) {
  document.getElementById("message").textContent = `error: ${message}`;
  if (capture) post("error", JSON.stringify({ message }));
}

function post(kind, body, type = "application/json") {
  return fetch(`./report/${kind}`, { method: "POST", body, headers: { "Content-Type": type } });
}

function vector(name) {
  const value = params.get(name);
  if (!value) return null;
  const parts = value.split(",").map(Number);
  if (parts.length !== 3 || parts.some((x) => !Number.isFinite(x))) throw new Error(`${name} must be x,y,z, got ${value}`);
  return new THREE.Vector3(...parts);
}

async function load(url) {
  const loader = new GLTFLoader();
  loader.register((parser) => new MOZLightmapExtension(parser));
  return loader.loadAsync(url);
}

// Every mesh the loader built, with what it found: the lightmap, its UV channel and the
// geometry's UV sets; `baked` where the glTF material carries MOZ_lightmap or baker's basecolor.
function describe(gltf) {
  const json = gltf.parser.json;
  const meshes = [];
  gltf.scene.traverse((object) => {
    if (!object.isMesh) return;
    const material = object.material;
    const reference = gltf.parser.associations.get(material);
    const definition = reference && reference.materials !== undefined ? json.materials[reference.materials] : {};
    const extensions = definition.extensions || {};
    meshes.push({
      name: object.name,
      material: material.name,
      materialType: material.type,
      lightmapped: EXTENSION in extensions,
      basecolor: "KHR_materials_unlit" in extensions,
      lightMap: material.lightMap ? { channel: material.lightMap.channel, intensity: material.lightMapIntensity,
        encoding: material.lightMap.userData.encoding, type: material.lightMap.type,
        width: material.lightMap.image.width, height: material.lightMap.image.height } : null,
      map: material.map ? { channel: material.map.channel } : null,
      uvSets: Object.keys(object.geometry.attributes).filter((name) => /^uv\d?$/.test(name)).sort(),
    });
  });
  return { meshes, extras: (json.extras || {}).baker || null, animations: gltf.animations.length };
}

// The exact shading: a Lambertian surface reflects albedo / pi of the irradiance, which is
// what the lightmap's definition says and what baker baked. three.js's MeshStandardMaterial
// takes its specular share from the diffuse too, a few percent darker (shading=standard).
function exactShading(root) {
  root.traverse((object) => {
    const old = object.material;
    if (!object.isMesh || !old || !old.isMeshStandardMaterial || !old.lightMap) return;
    const lambert = new THREE.MeshLambertMaterial();
    for (const key of ["name", "color", "map", "lightMap", "lightMapIntensity", "emissive", "emissiveMap",
      "emissiveIntensity", "normalMap", "normalScale", "alphaMap", "aoMap", "aoMapIntensity", "transparent",
      "opacity", "alphaTest", "side", "vertexColors", "depthWrite", "userData"]) {
      if (old[key] !== undefined && lambert[key] !== undefined) {
        lambert[key] = old[key] && old[key].isColor || old[key] && old[key].isVector2 ? old[key].clone() : old[key];
      }
    }
    object.material = lambert;
  });
}

function bounds(root) {
  const box = new THREE.Box3().setFromObject(root);
  return box.isEmpty() ? new THREE.Box3(new THREE.Vector3(-1, -1, -1), new THREE.Vector3(1, 1, 1)) : box;
}

async function check() {
  const results = [];
  for (const url of (params.get("models") || "").split(",").filter(Boolean)) {
    try {
      results.push({ url, ...describe(await load(url)) });
    } catch (error) {
      results.push({ url, error: String(error && error.message || error) });
    }
  }
  await post("check", JSON.stringify(results));
}

async function view() {
  const url = params.get("model");
  if (!url) throw new Error("no model given (?model=URL)");
  const gltf = await load(url);
  const extras = (gltf.parser.json.extras || {}).baker || {};
  const scene = new THREE.Scene();
  scene.add(gltf.scene);
  const lightmapped = [];
  const unlit = [];
  if ((params.get("shading") || "exact") === "exact") exactShading(gltf.scene);
  gltf.scene.traverse((object) => {
    if (!object.isMesh) return;
    if (object.material.lightMap) lightmapped.push(object.material);
    if (object.material.isMeshBasicMaterial && extras.form === "basecolor") unlit.push(object.material);
  });
  for (const material of unlit) material.toneMapped = false; // baked and tone-mapped already
  let realtimeLights = 0;
  gltf.scene.traverse((object) => { if (object.isLight) realtimeLights++; });

  const size = Number(params.get("size") || 0);
  const renderer = new THREE.WebGLRenderer({ antialias: !capture, preserveDrawingBuffer: capture });
  renderer.setPixelRatio(capture ? 1 : window.devicePixelRatio);
  renderer.outputColorSpace = THREE.SRGBColorSpace;
  renderer.toneMapping = THREE.LinearToneMapping;
  const baseExposure = Number(params.get("exposure") || extras.exposure || 1);
  renderer.toneMappingExposure = baseExposure;
  document.body.appendChild(renderer.domElement);

  const box = bounds(gltf.scene);
  const radius = box.getSize(new THREE.Vector3()).length() / 2;
  const target = vector("target") || box.getCenter(new THREE.Vector3());
  const eye = vector("eye") || target.clone().add(new THREE.Vector3(0.35, 0.45, 1).normalize().multiplyScalar(radius * 2.4));
  const reach = eye.distanceTo(box.getCenter(new THREE.Vector3())) + radius;
  const camera = new THREE.PerspectiveCamera(Number(params.get("fov") || 60), 1, reach * 1e-4, reach * 2);
  camera.position.copy(eye);
  camera.up.set(0, 1, 0);
  camera.lookAt(target);

  // With the lightmap off and no light of its own, the asset shows its albedo: a uniform
  // ambient irradiance of pi / exposure.
  const ambient = new THREE.AmbientLight(0xffffff, Math.PI / baseExposure);
  ambient.visible = false;
  scene.add(ambient);
  function setLightmap(on) {
    for (const material of lightmapped) {
      material.userData.lightMap ??= material.lightMap;
      material.lightMap = on ? material.userData.lightMap : null;
      material.needsUpdate = true;
    }
    ambient.visible = !on && realtimeLights === 0;
  }
  setLightmap(params.get("lightmap") !== "off");

  function resize() {
    const width = size || window.innerWidth, height = size || window.innerHeight;
    renderer.setSize(width, height);
    camera.aspect = width / height;
    camera.updateProjectionMatrix();
  }
  resize();

  if (mode === "screenshot") {
    renderer.render(scene, camera);
    const blob = await new Promise((resolve) => renderer.domElement.toBlob(resolve, "image/png"));
    await post("screenshot", blob, "image/png");
    return;
  }

  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.copy(target);
  controls.update();
  window.addEventListener("resize", resize);
  const exposure = document.getElementById("exposure");
  const exposureValue = document.getElementById("exposure-value");
  const showExposure = () => {
    renderer.toneMappingExposure = baseExposure * 2 ** Number(exposure.value);
    exposureValue.textContent = `${renderer.toneMappingExposure.toPrecision(3)} (${Number(exposure.value).toFixed(1)} EV)`;
  };
  exposure.addEventListener("input", showExposure);
  showExposure();
  const toggle = document.getElementById("lightmap");
  toggle.checked = params.get("lightmap") !== "off";
  toggle.disabled = lightmapped.length === 0;
  toggle.addEventListener("change", () => setLightmap(toggle.checked));
  const shading = document.getElementById("shading");
  shading.value = params.get("shading") || "exact";
  shading.addEventListener("change", () => {
    params.set("shading", shading.value);
    location.search = params.toString();
  });
  document.getElementById("title").textContent = `${url.split("/").pop()}: ${extras.form || "no baker extras"}` +
    (extras.content ? `, lightmap holds ${extras.content}` : "");
  document.getElementById("message").textContent = `${lightmapped.length} lightmapped, ${unlit.length} baked basecolor, ` +
    `${realtimeLights} real-time lights`;
  renderer.setAnimationLoop(() => renderer.render(scene, camera));
}

(mode === "check" ? check() : view()).catch((error) => fail(String(error && error.message || error)));
