// dentnav navigation station: top, front, lateral and 3-D views with one WebGL2 context (three.js,
// vendored: three.module.min.js, see VENDOR.md).  Scene in CT millimetres (LPS).  The plan is
// drawn on top of the drill (never hidden by it); CT slices through the planned entry are the
// background of the 2-D views.
//
// Cost (software WebGL, SwiftShader: every draw call and every pixel is CPU time):
// * the static scene -- CT slices (textures uploaded once), grids, bone surface, axes -- is
//   drawn once per scene, off-screen, for all four viewports, and kept on an opaque 2-D
//   canvas (#views-still) under this one;
// * this canvas (transparent) shows only what moves, per frame one clear and two draw calls
//   for all four views: one triangle list (drill shaft and tip, then the plan's cylinder and
//   its entry and end dots, in that order, so that the plan stays on top) and one line list
//   (the drill's dashed axis ahead, then the plan's axis), both in ct, drawn as four
//   instances -- one per view, its camera in the shader -- with the drill's few hundred
//   vertices moved on the CPU;
// * nothing is drawn when nothing changed (same pose, same colours).
import * as THREE from "/static/three.module.min.js";

export const REVISION = THREE.REVISION;
const W = 360, H = 270;                      // one viewport [px]
const HALF_H = 14;                           // ortho half-height [mm]
const GRID_MM = 5;
const STATE_COLOUR = { on_track: 0x3ddc84, off_track: 0xffb020, tracking_lost: 0x9e9e9e };
const PLAN = 0x3ddc84, DRILL = 0x4fc3f7, LOST = 0x9e9e9e;
const SLICE_LAYER = { axial: 1, coronal: 2, sagittal: 3 };
const VIEW_DEF = {
  top: { slice: "axial", grid: 5, title: "Top (from superior)" },
  front: { slice: "coronal", grid: 6, title: "Front (from anterior)" },
  lateral: { slice: "sagittal", grid: 7, title: "Lateral (from patient left)" },
};
// [name, column, row from the bottom] of the 2 × 2 layout
const LAYOUT = [["top", 0, 1], ["front", 1, 1], ["lateral", 0, 0], ["3d", 1, 0]];

// colours as given (no colour-space conversion): the static target and the canvas show the
// same bytes, and the CT slices their display window as sent
THREE.ColorManagement.enabled = false;

const v3 = (a) => new THREE.Vector3(a[0], a[1], a[2]);

function line(points, colour, order, layer) {
  const geom = new THREE.BufferGeometry().setFromPoints(points);
  const l = new THREE.Line(geom, new THREE.LineBasicMaterial({ color: colour, depthTest: false,
    transparent: true }));
  l.renderOrder = order;
  l.layers.set(layer);
  return l;
}

function overlayHTML(title, v) {
  const L = v ? v.letters : { right: "", left: "", top: "", bottom: "" };
  const axis = v ? `${v.x_axis} · ${v.y_axis} · grid ${GRID_MM} mm` : "";
  return `<div class="title">${title}</div>` +
    `<div class="l right">${L.right}</div><div class="l left">${L.left}</div>` +
    `<div class="l top">${L.top}</div><div class="l bottom">${L.bottom}</div>` +
    `<div class="axis">${axis}</div>`;
}

// --- the moving layer: one triangle list and one segment list in ct ------------------------
// Parts are appended in drawing order; each keeps its vertex range, its local positions (for
// the drill, re-placed every pose) and its RGBA colour.
class Batch {
  constructor() { this.parts = []; this.n = 0; }

  add(positions, rgba, local, offsets) {
    const part = { start: this.n, count: positions.length / 3, positions, rgba, local, offsets };
    this.parts.push(part);
    this.n += part.count;
    return part;
  }

  build(lines, material) { // drawn four times (instances), one per view: one draw call
    const geom = new THREE.InstancedBufferGeometry();
    geom.instanceCount = 4;
    this.pos = new THREE.BufferAttribute(new Float32Array(3 * this.n), 3);
    this.col = new THREE.BufferAttribute(new Float32Array(4 * this.n), 4);
    const off = new THREE.BufferAttribute(new Float32Array(2 * this.n), 2);
    this.pos.setUsage(THREE.DynamicDrawUsage);
    this.col.setUsage(THREE.DynamicDrawUsage);
    for (const p of this.parts) {
      this.pos.array.set(p.positions, 3 * p.start);
      if (p.offsets) off.array.set(p.offsets, 2 * p.start);
      this.paint(p, p.rgba);
    }
    geom.setAttribute("position", this.pos);
    geom.setAttribute("color", this.col);
    geom.setAttribute("offset", off);
    this.object = lines ? new THREE.LineSegments(geom, material) : new THREE.Mesh(geom, material);
    this.object.frustumCulled = false;
    return this.object;
  }

  paint(part, rgba) {
    part.rgba = rgba;
    const a = this.col.array;
    for (let i = part.start; i < part.start + part.count; i++) a.set(rgba, 4 * i);
    this.col.addUpdateRange(4 * part.start, 4 * part.count); // (upload only this part)
    this.col.needsUpdate = true;
  }

  place(part, m) { // local positions through the 4 × 4 matrix m (column-major) into ct
    const e = m.elements, src = part.local, dst = this.pos.array;
    for (let i = 0, j = 3 * part.start; i < src.length; i += 3, j += 3) {
      const x = src[i], y = src[i + 1], z = src[i + 2];
      dst[j] = e[0] * x + e[4] * y + e[8] * z + e[12];
      dst[j + 1] = e[1] * x + e[5] * y + e[9] * z + e[13];
      dst[j + 2] = e[2] * x + e[6] * y + e[10] * z + e[14];
    }
    this.pos.addUpdateRange(3 * part.start, src.length);
    this.pos.needsUpdate = true;
  }

  range(from) { this.object.geometry.setDrawRange(from ? from.start : 0, Infinity); }
}

// The moving layer's shader: instance k is view k of LAYOUT, its camera's view-projection,
// squeezed into the view's quarter of the canvas; fragments outside that quarter discarded
// (the scissor of a per-view draw, without the per-view draws).  A vertex with an offset is on
// the rim of a disc facing the view (the tip, the entry and end dots: a sphere's outline in
// 10 triangles instead of a sphere's 48): the offset [mm] through the projection's scale.
const MOVING_VS = `precision highp float;
uniform mat4 viewProj[4];
uniform vec2 scale[4];
in vec3 position;
in vec4 color;
in vec2 offset;
out vec4 vColor;
flat out int vView;
void main() {
  vec4 c = viewProj[gl_InstanceID] * vec4(position, 1.0);
  c.xy += offset * scale[gl_InstanceID]; // a disc's rim [mm] facing the view, at its centre's depth
  vec2 quarter = vec2((gl_InstanceID % 2 == 1) ? 0.5 : -0.5, (gl_InstanceID < 2) ? 0.5 : -0.5);
  c.xy = 0.5 * c.xy + quarter * c.w;
  vColor = color;
  vView = gl_InstanceID;
  gl_Position = c;
}`;
const MOVING_FS = `precision highp float;
uniform vec2 viewSize;
in vec4 vColor;
flat in int vView;
out vec4 outColor;
void main() {
  vec2 lo = vec2(float(vView % 2), (vView < 2) ? 1.0 : 0.0) * viewSize;
  vec2 p = gl_FragCoord.xy - lo;
  if (p.x < 0.0 || p.y < 0.0 || p.x >= viewSize.x || p.y >= viewSize.y) discard;
  outColor = vColor;
}`;

function movingMaterial(viewProj, scale) {
  return new THREE.RawShaderMaterial({ glslVersion: THREE.GLSL3, vertexShader: MOVING_VS,
    fragmentShader: MOVING_FS, uniforms: { viewProj: { value: viewProj }, scale: { value: scale },
      viewSize: { value: new THREE.Vector2(W, H) } },
    transparent: true, depthTest: false, depthWrite: false });
}

function rgba(hex, alpha) {
  const c = new THREE.Color(hex);
  return [c.r, c.g, c.b, alpha];
}

function triangles(geometry, matrix, backFaces) { // non-indexed positions, optionally doubled
  const g = geometry.index ? geometry.toNonIndexed() : geometry;
  if (matrix) g.applyMatrix4(matrix);
  const p = g.attributes.position.array;
  if (!backFaces) return Float32Array.from(p);
  const out = new Float32Array(2 * p.length); // back faces first (as three draws DoubleSide)
  for (let t = 0; t < p.length; t += 9) {
    out.set(p.subarray(t, t + 3), t); out.set(p.subarray(t + 6, t + 9), t + 3);
    out.set(p.subarray(t + 3, t + 6), t + 6);
  }
  out.set(p, p.length);
  return out;
}

function disc(radius, centre, n = 10) { // a triangle fan: [positions (all the centre), offsets]
  const pos = [], off = [];
  for (let i = 0; i < n; i++) {
    const a0 = (2 * Math.PI * i) / n, a1 = (2 * Math.PI * (i + 1)) / n; // counter-clockwise
    pos.push(...centre, ...centre, ...centre);
    off.push(0, 0, radius * Math.cos(a0), radius * Math.sin(a0), radius * Math.cos(a1),
      radius * Math.sin(a1));
  }
  return [Float32Array.from(pos), Float32Array.from(off)];
}

function dashes(length, dash, gap) { // segments along local z, 0 → length
  const out = [];
  for (let z = 0; z < length; z += dash + gap) out.push(0, 0, z, 0, 0, Math.min(length, z + dash));
  return Float32Array.from(out);
}

export function createViews(canvas, overlays, stillCanvas) {
  const gl = canvas.getContext("webgl2", { antialias: false, alpha: true, depth: false,
    stencil: false, preserveDrawingBuffer: false, powerPreference: "high-performance" });
  if (!gl) throw new Error("no WebGL2 context");
  const renderer = new THREE.WebGLRenderer({ canvas, context: gl });
  renderer.outputColorSpace = THREE.LinearSRGBColorSpace;
  renderer.setPixelRatio(1);
  renderer.setSize(2 * W, 2 * H, false);
  renderer.autoClear = false;
  renderer.setClearColor(0x000000, 1);
  // the static scene is drawn off-screen once per scene and kept on the still canvas under
  // this one; this canvas (transparent) shows only what moves
  const still = new THREE.WebGLRenderTarget(2 * W, 2 * H, { depthBuffer: true,
    minFilter: THREE.NearestFilter, magFilter: THREE.NearestFilter, generateMipmaps: false });
  const background = new THREE.Scene();
  const moving = new THREE.Scene();
  const cams = {};
  const mesh = new Batch(), lines = new Batch();
  let drill = null; // {shaft, tip, ahead}: parts of mesh / lines
  let stillDirty = true, dirty = true;
  const pose = new Float64Array(6); // the drill's tip and axis as drawn (ct, mm)
  let hasPose = false;
  const m4 = new THREE.Matrix4(), q = new THREE.Quaternion(), Z = new THREE.Vector3(0, 0, 1);
  const pv = new THREE.Vector3(), av = new THREE.Vector3(), ONE = new THREE.Vector3(1, 1, 1);
  // drawn: draws of the views; ms: their main-thread time (three.js and GL command calls; the
  // rasterisation itself runs in the GPU process)
  const state = { drawn: 0, ready: false, ms: 0, stillDrawn: 0 };

  for (const [name, def] of Object.entries(VIEW_DEF)) overlays[name].innerHTML = overlayHTML(def.title);
  overlays["3d"].innerHTML = overlayHTML("3D (from left, anterior, superior)") +
    '<div class="axis">x → L (red) · y → P (green) · z → S (blue), 10 mm</div>';

  function setScene(hello) {
    for (const sc of [background, moving]) { // a new scene (reconnection): free the old one
      sc.traverse((o) => {
        if (o.geometry) o.geometry.dispose();
        if (o.material) { if (o.material.map) o.material.map.dispose(); o.material.dispose(); }
      });
      sc.clear();
    }
    for (const k of Object.keys(cams)) delete cams[k];
    mesh.parts = []; mesh.n = 0; lines.parts = []; lines.n = 0; drill = null; hasPose = false;
    const s = hello.scene;
    if (!s) { state.ready = true; stillDirty = dirty = true; return; }
    const plan = s.plan;
    const entry = v3(plan.entry_mm), end = v3(plan.end_mm), axis = v3(plan.axis).normalize();
    const centre = entry.clone().addScaledVector(axis, plan.planned_depth_mm / 2);
    for (const sl of s.slices) { // uploaded once: the slice planes go through the entry
      const bytes = Uint8Array.from(atob(sl.data_b64), (c) => c.charCodeAt(0));
      const rgbaBytes = new Uint8Array(bytes.length * 4);
      for (let i = 0; i < bytes.length; i++) {
        rgbaBytes[4 * i] = rgbaBytes[4 * i + 1] = rgbaBytes[4 * i + 2] = bytes[i]; rgbaBytes[4 * i + 3] = 255;
      }
      const tex = new THREE.DataTexture(rgbaBytes, sl.width, sl.height, THREE.RGBAFormat);
      tex.magFilter = THREE.LinearFilter; tex.needsUpdate = true;
      const c = sl.corners_mm;
      const geom = new THREE.BufferGeometry();
      geom.setAttribute("position", new THREE.Float32BufferAttribute([...c[0], ...c[1], ...c[2], ...c[3]], 3));
      geom.setAttribute("uv", new THREE.Float32BufferAttribute([0, 0, 1, 0, 1, 1, 0, 1], 2));
      geom.setIndex([0, 1, 2, 0, 2, 3]);
      const quad = new THREE.Mesh(geom, new THREE.MeshBasicMaterial({ map: tex, side: THREE.DoubleSide,
        depthTest: false, depthWrite: false, transparent: true, opacity: 0.9 }));
      quad.renderOrder = -10;
      quad.layers.set(SLICE_LAYER[sl.name]);
      background.add(quad);
    }
    const pts = new THREE.BufferGeometry();
    pts.setAttribute("position", new THREE.Float32BufferAttribute(s.surface_mm.flat(), 3));
    const cloud = new THREE.Points(pts, new THREE.PointsMaterial({ color: 0xe8dcc0, size: 1.5,
      sizeAttenuation: false }));
    cloud.layers.set(4);
    background.add(cloud);
    // grids (5 mm) in each 2-D view's plane, and 3-D axes
    for (const [name, def] of Object.entries(VIEW_DEF)) {
      const v = s.views[name], r = v3(v.right), u = v3(v.up);
      const seg = []; // one LineSegments per view: one draw call
      for (let k = -4; k <= 4; k++) {
        const a = centre.clone().addScaledVector(r, k * GRID_MM), b = centre.clone().addScaledVector(u, k * GRID_MM);
        seg.push(a.clone().addScaledVector(u, -20), a.clone().addScaledVector(u, 20));
        seg.push(b.clone().addScaledVector(r, -20), b.clone().addScaledVector(r, 20));
      }
      const grid = new THREE.LineSegments(new THREE.BufferGeometry().setFromPoints(seg),
        new THREE.LineBasicMaterial({ color: 0x303030, depthTest: false, transparent: true }));
      grid.renderOrder = -5;
      grid.layers.set(def.grid);
      background.add(grid);
      overlays[name].innerHTML = overlayHTML(def.title, v);
      const cam = new THREE.OrthographicCamera(-HALF_H * W / H, HALF_H * W / H, HALF_H, -HALF_H, 1, 1000);
      cam.up.copy(u);
      cam.position.copy(centre).addScaledVector(v3(v.toward), 200);
      cam.lookAt(centre);
      cam.layers.set(0); cam.layers.enable(SLICE_LAYER[def.slice]); cam.layers.enable(def.grid);
      cams[name] = cam;
    }
    const origin = entry.clone().addScaledVector(new THREE.Vector3(-1, -1, 1), 12);
    [[1, 0, 0, 0xff5555], [0, 1, 0, 0x55ff55], [0, 0, 1, 0x5599ff]].forEach(([x, y, z, c]) =>
      background.add(line([origin, origin.clone().add(new THREE.Vector3(x, y, z).multiplyScalar(10))], c, 7, 4)));
    const cam3 = new THREE.PerspectiveCamera(40, W / H, 1, 2000);
    cam3.up.set(0, 0, 1);
    cam3.position.copy(centre).add(new THREE.Vector3(1, -1, 0.8).normalize().multiplyScalar(90));
    cam3.lookAt(centre);
    cam3.layers.set(0); [1, 2, 3, 4].forEach((l) => cam3.layers.enable(l));
    cams["3d"] = cam3;
    // the moving layer, in drawing order: the drill (a 1.2 mm rod 25 mm back from the tip,
    // translucent; the tip), then the plan over it (cylinder of the implant radius, entry and
    // drilling-end dots); lines: the drill's axis 12 mm ahead (dashed), then the plan's axis
    // (low-poly: SwiftShader's cost here goes with the triangles, four views of each)
    const shaftLocal = triangles(new THREE.CylinderGeometry(0.6, 0.6, 25, 8, 1),
      new THREE.Matrix4().makeRotationX(Math.PI / 2).setPosition(0, 0, -12.5));
    const [tipLocal, tipRim] = disc(0.8, [0, 0, 0]);
    drill = {
      shaft: mesh.add(shaftLocal.slice(), rgba(DRILL, 0.45), shaftLocal),
      tip: mesh.add(tipLocal.slice(), rgba(LOST, 1), tipLocal, tipRim),
    };
    const len = entry.distanceTo(end);
    const cylM = new THREE.Matrix4().compose(entry.clone().add(end).multiplyScalar(0.5),
      new THREE.Quaternion().setFromUnitVectors(new THREE.Vector3(0, 1, 0), axis), ONE);
    mesh.add(triangles(new THREE.CylinderGeometry(plan.radius_mm, plan.radius_mm, len, 16, 1, true),
      cylM, true), rgba(PLAN, 0.25));
    for (const p of [entry, end]) {
      const [at, rim] = disc(0.5, [p.x, p.y, p.z]);
      mesh.add(at, rgba(PLAN, 1), null, rim);
    }
    const aheadLocal = dashes(12, 1.0, 0.7);
    drill.ahead = lines.add(aheadLocal.slice(), rgba(DRILL, 1), aheadLocal);
    const a0 = entry.clone().addScaledVector(axis, -8), a1 = end.clone().addScaledVector(axis, 3);
    drill.planLine = lines.add(Float32Array.of(a0.x, a0.y, a0.z, a1.x, a1.y, a1.z), rgba(PLAN, 1));
    const viewProj = LAYOUT.map(([name]) => {
      const cam = cams[name];
      cam.updateMatrixWorld();
      return new THREE.Matrix4().multiplyMatrices(cam.projectionMatrix, cam.matrixWorldInverse);
    });
    const scale = LAYOUT.map(([name]) => { // mm in the view's plane → clip units
      const e = cams[name].projectionMatrix.elements;
      return new THREE.Vector2(e[0], e[5]);
    });
    const material = movingMaterial(viewProj, scale);
    moving.add(mesh.build(false, material), lines.build(true, material));
    drill.tip.hex = LOST; drill.shaft.hex = DRILL;
    mesh.range(mesh.parts[2]); lines.range(drill.planLine); // no pose yet: the plan only
    state.ready = true; stillDirty = dirty = true;
  }

  function setFrame(msg) { // (no allocation unless a colour changes)
    if (!drill) return;
    const g = msg.guidance;
    const tipColour = g.valid ? STATE_COLOUR[msg.banner.state] : STATE_COLOUR.tracking_lost;
    const shaftColour = g.valid ? DRILL : LOST;
    const t = g.tip_ct_mm, a = g.axis_ct;
    const moved = !!(t && a) && (!hasPose || t[0] !== pose[0] || t[1] !== pose[1] ||
      t[2] !== pose[2] || a[0] !== pose[3] || a[1] !== pose[4] || a[2] !== pose[5]);
    if (moved) { // the drill's vertices to the new pose
      pose[0] = t[0]; pose[1] = t[1]; pose[2] = t[2]; pose[3] = a[0]; pose[4] = a[1]; pose[5] = a[2];
      pv.set(t[0], t[1], t[2]);
      q.setFromUnitVectors(Z, av.set(a[0], a[1], a[2]).normalize());
      m4.compose(pv, q, ONE);
      mesh.place(drill.shaft, m4); mesh.place(drill.tip, m4); lines.place(drill.ahead, m4);
      if (!hasPose) { mesh.range(null); lines.range(null); hasPose = true; }
      dirty = true;
    }
    if (drill.tip.hex !== tipColour) {
      mesh.paint(drill.tip, rgba(tipColour, 1)); drill.tip.hex = tipColour;
      dirty = true;
    }
    if (drill.shaft.hex !== shaftColour) {
      mesh.paint(drill.shaft, rgba(shaftColour, 0.45)); drill.shaft.hex = shaftColour;
      dirty = true;
    }
  }

  function drawStill() { // the static scene, all four viewports, once, onto the still canvas
    renderer.setRenderTarget(still);
    renderer.setClearColor(0x000000, 1);
    still.scissorTest = false;
    renderer.clear();
    still.scissorTest = true;
    for (const [name, x, y] of LAYOUT) {
      still.viewport.set(x * W, y * H, W, H);
      still.scissor.set(x * W, y * H, W, H);
      renderer.setRenderTarget(still); // (applies the target's viewport and scissor)
      if (cams[name]) renderer.render(background, cams[name]);
    }
    const rows = new Uint8Array(4 * 4 * W * H);
    renderer.readRenderTargetPixels(still, 0, 0, 2 * W, 2 * H, rows);
    renderer.setRenderTarget(null);
    const img = new ImageData(2 * W, 2 * H), stride = 4 * 2 * W;
    for (let y = 0; y < 2 * H; y++) { // GL rows run bottom-up
      img.data.set(rows.subarray((2 * H - 1 - y) * stride, (2 * H - y) * stride), y * stride);
    }
    stillCanvas.getContext("2d", { alpha: false }).putImageData(img, 0, 0);
    stillDirty = false;
    state.stillDrawn += 1;
  }

  function drawViews() { // the moving layer over a transparent canvas: a clear, two draws
    if (stillDirty) drawStill();
    renderer.setRenderTarget(null);
    renderer.setScissorTest(false);
    renderer.setViewport(0, 0, 2 * W, 2 * H);
    renderer.setClearColor(0x000000, 0);
    renderer.clear();
    if (drill) renderer.render(moving, cams["3d"]); // (the camera is the shader's, per view)
  }

  // ?views_hz=N: draw the views at most N times a second (a weak client: software WebGL
  // must not hold back the figures, which update at every frame); default every change
  const maxHz = Number(new URLSearchParams(location.search).get("views_hz")) || 0;
  let lastDraw = -Infinity;
  function draw(ts) {
    if (dirty && state.ready && (maxHz <= 0 || ts - lastDraw >= 1000 / maxHz - 2)) {
      const t0 = performance.now();
      dirty = false;
      lastDraw = ts;
      drawViews();
      state.drawn += 1;
      state.ms += performance.now() - t0;
    }
    requestAnimationFrame(draw);
  }
  requestAnimationFrame(draw);

  // the moving layer's pixels, drawn afresh in this task (RGBA rows bottom-up; tests: what is
  // drawn over the still picture is not empty)
  function pixels() {
    if (!state.ready) return null;
    drawViews();
    const out = new Uint8Array(4 * 4 * W * H);
    gl.readPixels(0, 0, 2 * W, 2 * H, gl.RGBA, gl.UNSIGNED_BYTE, out);
    return out;
  }
  return { setScene, setFrame, state, gl, pixels };
}
