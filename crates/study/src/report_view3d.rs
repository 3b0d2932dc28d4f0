//! The report's interactive 3D view: every crushed grain's blocks before and after breakage,
//! coloured by fragment, with rotate / zoom / pan (three.js 0.147 and its OrbitControls,
//! vendored in `assets/three/` and inlined, so the single report.html works offline).
//!
//! Invariant: the page needs nothing but itself. After the first frame the viewer counts the
//! canvas pixels that differ from the background and writes the count into the container's
//! `data-nonblank-pixels` attribute, which the headless-browser test reads.

use crate::results::GrainView;
use std::fmt::Write;

static THREE_JS: &str = include_str!("../assets/three/three.min.js");
static ORBIT_JS: &str = include_str!("../assets/three/OrbitControls.js");

/// The section (heading, controls, canvas and scripts), or an empty string without views.
pub fn section(views: &[GrainView]) -> String {
    if views.is_empty() {
        return String::new();
    }
    let mut h = String::with_capacity(THREE_JS.len() + ORBIT_JS.len() + 64 * 1024);
    h.push_str(
        "<h2 id=\"view3d\">3D view of the crushed grains</h2>\n<p class=\"note\">Blocks of the \
         bonded-block model, coloured by the fragment they end in (fragment 0 = the largest, as \
         in fragments.csv); grain frame, loading along z (vertical). Drag to rotate, wheel to \
         zoom, right-drag to pan.</p>\n<p><label>grain <select id=\"v3d-grain\">",
    );
    for (k, v) in views.iter().enumerate() {
        let _ = write!(h, "<option value=\"{k}\">label {}</option>", v.label);
    }
    h.push_str(
        "</select></label> <label><input type=\"radio\" name=\"v3d-state\" value=\"before\"> \
         before loading</label> <label><input type=\"radio\" name=\"v3d-state\" value=\"after\" \
         checked> after breakage</label></p>\n<div id=\"v3d\" style=\"width:100%;max-width:900px;\
         height:560px;border:1px solid #ccc\" data-nonblank-pixels=\"-1\"></div>\n",
    );
    h.push_str("<script>\n");
    h.push_str(THREE_JS);
    h.push_str("\n</script>\n<script>\n");
    h.push_str(ORBIT_JS);
    h.push_str("\n</script>\n<script>\nconst GB_VIEWS = ");
    h.push_str(&serde_json::to_string(views).unwrap_or_else(|_| "[]".into()));
    h.push_str(";\n");
    h.push_str(VIEWER_JS);
    h.push_str("\n</script>\n");
    h
}

/// Decodes a view, builds one flat-shaded mesh per state and swaps them on request.
const VIEWER_JS: &str = r#"(function () {
  const box = document.getElementById('v3d');
  if (!window.THREE || !box) { return; }
  const bytes = (b64) => Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
  const u16 = (b64) => {
    const b = bytes(b64), d = new DataView(b.buffer), out = new Uint16Array(b.length / 2);
    for (let i = 0; i < out.length; i++) out[i] = d.getUint16(2 * i, true);
    return out;
  };
  // A palette of distinguishable colours; fragments beyond it cycle.
  const palette = [0x1f77b4, 0xff7f0e, 0x2ca02c, 0xd62728, 0x9467bd, 0x8c564b, 0xe377c2,
    0x7f7f7f, 0xbcbd22, 0x17becf, 0x393b79, 0xad494a, 0x637939, 0x8c6d31, 0x843c39, 0x7b4173];
  function geometry(v, state) {
    const nv = bytes(v.block_nverts), nf = bytes(v.block_nfaces), lens = bytes(v.loop_lens);
    const loops = bytes(v.loops), frag = u16(v.fragment);
    const q = u16(state === 'before' ? v.before : v.after);
    const pos = [], col = [];
    const c = new THREE.Color();
    let vbase = 0, f = 0, l = 0;
    for (let b = 0; b < v.n_blocks; b++) {
      c.setHex(palette[frag[b] % palette.length]);
      for (let k = 0; k < nf[b]; k++, f++) {
        const n = lens[f];
        const p = (j) => {
          const i = 3 * (vbase + loops[l + j]);
          return [v.origin_m[0] + q[i] * v.step_m, v.origin_m[1] + q[i + 1] * v.step_m,
            v.origin_m[2] + q[i + 2] * v.step_m];
        };
        for (let j = 1; j + 1 < n; j++) {
          for (const pt of [p(0), p(j), p(j + 1)]) { pos.push(...pt); col.push(c.r, c.g, c.b); }
        }
        l += n;
      }
      vbase += nv[b];
    }
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.Float32BufferAttribute(pos, 3));
    g.setAttribute('color', new THREE.Float32BufferAttribute(col, 3));
    g.computeVertexNormals();
    g.computeBoundingSphere();
    return g;
  }
  const w = box.clientWidth || 800, h = box.clientHeight || 560;
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setSize(w, h);
  renderer.setClearColor(0xffffff, 1);
  box.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.add(new THREE.AmbientLight(0xffffff, 0.45));
  const sun = new THREE.DirectionalLight(0xffffff, 0.75);
  scene.add(sun);
  const camera = new THREE.PerspectiveCamera(35, w / h, 1e-6, 10);
  camera.up.set(0, 0, 1);
  const controls = new THREE.OrbitControls(camera, renderer.domElement);
  let mesh = null;
  function show() {
    const k = +document.getElementById('v3d-grain').value;
    const st = document.querySelector('input[name="v3d-state"]:checked').value;
    if (mesh) { scene.remove(mesh); mesh.geometry.dispose(); }
    const g = geometry(GB_VIEWS[k], st);
    mesh = new THREE.Mesh(g, new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide }));
    scene.add(mesh);
    const s = g.boundingSphere;
    controls.target.copy(s.center);
    camera.position.set(s.center.x + 2.2 * s.radius, s.center.y - 3.2 * s.radius, s.center.z + 1.6 * s.radius);
    camera.near = s.radius / 100; camera.far = s.radius * 100; camera.updateProjectionMatrix();
    controls.update();
    render();
  }
  function render() {
    sun.position.copy(camera.position);
    renderer.render(scene, camera);
  }
  controls.addEventListener('change', render);
  document.getElementById('v3d-grain').addEventListener('change', show);
  for (const r of document.querySelectorAll('input[name="v3d-state"]')) r.addEventListener('change', show);
  show();
  // Self-check for the headless test: pixels of the canvas that are not the white background.
  const gl = renderer.getContext();
  const px = new Uint8Array(4 * gl.drawingBufferWidth * gl.drawingBufferHeight);
  gl.readPixels(0, 0, gl.drawingBufferWidth, gl.drawingBufferHeight, gl.RGBA, gl.UNSIGNED_BYTE, px);
  let n = 0;
  for (let i = 0; i < px.length; i += 4) if (px[i] < 250 || px[i + 1] < 250 || px[i + 2] < 250) n++;
  box.setAttribute('data-nonblank-pixels', String(n));
})();"#;
