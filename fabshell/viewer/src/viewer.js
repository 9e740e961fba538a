// fabshell's 3D view of a package (report/index.html): the assembly's GLB,
// embedded in the page as base64, shown with three.js, coloured by mold.
// Built into ../fabshell-viewer.js by ../build.sh (esbuild, one classic
// script, so that the page works from disk: file:// pages may not load
// modules or fetch files).
import {
  AmbientLight,
  Box3,
  Color,
  DirectionalLight,
  EdgesGeometry,
  LineBasicMaterial,
  LineSegments,
  PerspectiveCamera,
  Raycaster,
  Scene,
  Vector2,
  Vector3,
  WebGLRenderer,
} from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";

function bytesOf(base64) {
  const s = atob(base64);
  const out = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
  return out.buffer;
}

// Show the GLB (base64) in `container`; `status` receives what happened, and
// `picked` the element under a click. Resolves with the number of elements.
function show(container, glbBase64, status, picked) {
  return new Promise((resolve, reject) => {
    const width = container.clientWidth || 800;
    const height = container.clientHeight || 500;
    const renderer = new WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    renderer.setPixelRatio(window.devicePixelRatio || 1);
    renderer.setSize(width, height);
    container.appendChild(renderer.domElement);
    const scene = new Scene();
    scene.background = new Color(0xf4f4f4);
    scene.add(new AmbientLight(0xffffff, 1.2));
    const sun = new DirectionalLight(0xffffff, 2.0);
    sun.position.set(0.4, 1.0, 0.6);
    scene.add(sun);
    const camera = new PerspectiveCamera(40, width / height, 0.01, 1e5);
    const controls = new OrbitControls(camera, renderer.domElement);
    const render = () => renderer.render(scene, camera);
    controls.addEventListener("change", render);
    new GLTFLoader().parse(
      bytesOf(glbBase64),
      "",
      (gltf) => {
        // each element's edges, so that neighbours of one mold stay apart
        const edgeMaterial = new LineBasicMaterial({ color: 0x333333 });
        const meshes = [];
        gltf.scene.traverse((o) => {
          if (o.isMesh) meshes.push(o);
        });
        for (const o of meshes) o.add(new LineSegments(new EdgesGeometry(o.geometry, 20), edgeMaterial));
        scene.add(gltf.scene);
        const box = new Box3().setFromObject(gltf.scene);
        const centre = box.getCenter(new Vector3());
        const size = box.getSize(new Vector3()).length();
        camera.position.copy(centre).add(new Vector3(0.45, 0.55, 0.7).normalize().multiplyScalar(0.36 * size / Math.sin((camera.fov * Math.PI) / 360)));
        camera.near = size / 1000;
        camera.far = size * 20;
        camera.updateProjectionMatrix();
        controls.target.copy(centre);
        controls.update();
        const n = meshes.length;
        const ray = new Raycaster();
        renderer.domElement.addEventListener("click", (ev) => {
          const r = renderer.domElement.getBoundingClientRect();
          const p = new Vector2(
            ((ev.clientX - r.left) / r.width) * 2 - 1,
            -((ev.clientY - r.top) / r.height) * 2 + 1
          );
          ray.setFromCamera(p, camera);
          const hit = ray.intersectObjects(meshes, false)[0];
          if (hit && picked) {
            const o = hit.object;
            const mold = (o.userData && o.userData.mold) || (o.parent && o.parent.name) || "";
            picked.textContent = `${o.name} (mold ${mold})`;
          }
        });
        window.addEventListener("resize", () => {
          const w = container.clientWidth || width;
          const h = container.clientHeight || height;
          camera.aspect = w / h;
          camera.updateProjectionMatrix();
          renderer.setSize(w, h);
          render();
        });
        render();
        if (status) {
          status.textContent = `3D view: ${n} elements`;
          status.dataset.drawnMs = performance.now().toFixed(0);
        }
        resolve(n);
      },
      (err) => {
        if (status) status.textContent = `3D view failed: ${err}`;
        reject(err);
      }
    );
  });
}

window.fabshellViewer = { show };
