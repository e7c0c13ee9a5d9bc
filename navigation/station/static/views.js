// dentnav navigation station: top, front, lateral and 3-D views on one WebGL2 canvas (three.js,
// vendored: three.module.min.js, see VENDOR.md).  Scene in CT millimetres (LPS).  The plan is
// drawn on top of the drill (never hidden by it); CT slices through the planned entry are the
// background of the 2-D views.
import * as THREE from "/static/three.module.min.js";

export const REVISION = THREE.REVISION;
const W = 360, H = 270;                      // one viewport [px]
const HALF_H = 14;                           // ortho half-height [mm]
const GRID_MM = 5;
const STATE_COLOUR = { on_track: 0x3ddc84, off_track: 0xffb020, tracking_lost: 0x9e9e9e };
const SLICE_LAYER = { axial: 1, coronal: 2, sagittal: 3 };
const VIEW_DEF = {
  top: { slice: "axial", grid: 5, title: "Top (from superior)", x: 0, y: 0 },
  front: { slice: "coronal", grid: 6, title: "Front (from anterior)", x: 1, y: 0 },
  lateral: { slice: "sagittal", grid: 7, title: "Lateral (from patient left)", x: 0, y: 1 },
};

const v3 = (a) => new THREE.Vector3(a[0], a[1], a[2]);

function line(points, colour, order, layer, dashed) {
  const geom = new THREE.BufferGeometry().setFromPoints(points);
  const mat = dashed
    ? new THREE.LineDashedMaterial({ color: colour, dashSize: 1.0, gapSize: 0.7, depthTest: false })
    : new THREE.LineBasicMaterial({ color: colour, depthTest: false, transparent: true });
  const l = new THREE.Line(geom, mat);
  if (dashed) l.computeLineDistances();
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

export function createViews(canvas, overlays) {
  const gl = canvas.getContext("webgl2", { antialias: false, preserveDrawingBuffer: true });
  if (!gl) throw new Error("no WebGL2 context");
  const renderer = new THREE.WebGLRenderer({ canvas, context: gl });
  renderer.setPixelRatio(1);
  renderer.setSize(2 * W, 2 * H, false);
  renderer.setScissorTest(true);
  renderer.setClearColor(0x000000, 1);
  const scene = new THREE.Scene();
  const cams = {};
  const drill = new THREE.Group();
  let tip = null, shaft = null, ahead = null;
  let dirty = true;
  const state = { drawn: 0, ready: false };

  for (const [name, def] of Object.entries(VIEW_DEF)) overlays[name].innerHTML = overlayHTML(def.title);
  overlays["3d"].innerHTML = overlayHTML("3D (from left, anterior, superior)") +
    '<div class="axis">x → L (red) · y → P (green) · z → S (blue), 10 mm</div>';

  function setScene(hello) {
    scene.clear();
    const s = hello.scene;
    if (!s) { state.ready = true; dirty = true; return; }
    const plan = s.plan;
    const entry = v3(plan.entry_mm), end = v3(plan.end_mm), axis = v3(plan.axis).normalize();
    const centre = entry.clone().addScaledVector(axis, plan.planned_depth_mm / 2);
    for (const sl of s.slices) {
      const bytes = Uint8Array.from(atob(sl.data_b64), (c) => c.charCodeAt(0));
      const rgba = new Uint8Array(bytes.length * 4);
      for (let i = 0; i < bytes.length; i++) {
        rgba[4 * i] = rgba[4 * i + 1] = rgba[4 * i + 2] = bytes[i]; rgba[4 * i + 3] = 255;
      }
      const tex = new THREE.DataTexture(rgba, sl.width, sl.height, THREE.RGBAFormat);
      tex.magFilter = THREE.LinearFilter; tex.needsUpdate = true;
      const c = sl.corners_mm;
      const geom = new THREE.BufferGeometry();
      geom.setAttribute("position", new THREE.Float32BufferAttribute([...c[0], ...c[1], ...c[2], ...c[3]], 3));
      geom.setAttribute("uv", new THREE.Float32BufferAttribute([0, 0, 1, 0, 1, 1, 0, 1], 2));
      geom.setIndex([0, 1, 2, 0, 2, 3]);
      const mesh = new THREE.Mesh(geom, new THREE.MeshBasicMaterial({ map: tex, side: THREE.DoubleSide,
        depthTest: false, depthWrite: false, transparent: true, opacity: 0.9 }));
      mesh.renderOrder = -10;
      mesh.layers.set(SLICE_LAYER[sl.name]);
      scene.add(mesh);
    }
    const pts = new THREE.BufferGeometry();
    pts.setAttribute("position", new THREE.Float32BufferAttribute(s.surface_mm.flat(), 3));
    const cloud = new THREE.Points(pts, new THREE.PointsMaterial({ color: 0xe8dcc0, size: 1.5,
      sizeAttenuation: false }));
    cloud.layers.set(4);
    scene.add(cloud);
    // the plan: cylinder of the implant radius, the axis, entry and drilling end -- on top
    const len = entry.distanceTo(end);
    const cyl = new THREE.Mesh(new THREE.CylinderGeometry(plan.radius_mm, plan.radius_mm, len, 24, 1, true),
      new THREE.MeshBasicMaterial({ color: 0x3ddc84, transparent: true, opacity: 0.25, depthTest: false,
        side: THREE.DoubleSide }));
    cyl.position.copy(entry.clone().add(end).multiplyScalar(0.5));
    cyl.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), axis);
    cyl.renderOrder = 5;
    scene.add(cyl);
    scene.add(line([entry.clone().addScaledVector(axis, -8), end.clone().addScaledVector(axis, 3)],
      0x3ddc84, 6, 0));
    for (const p of [entry, end]) {
      const dot = new THREE.Mesh(new THREE.SphereGeometry(0.5, 12, 8),
        new THREE.MeshBasicMaterial({ color: 0x3ddc84, depthTest: false }));
      dot.position.copy(p); dot.renderOrder = 6; scene.add(dot);
    }
    // grids (5 mm) in each 2-D view's plane, and 3-D axes
    for (const [name, def] of Object.entries(VIEW_DEF)) {
      const v = s.views[name], r = v3(v.right), u = v3(v.up);
      const seg = []; // one LineSegments per view: one draw call, not 18 (SwiftShader)
      for (let k = -4; k <= 4; k++) {
        const a = centre.clone().addScaledVector(r, k * GRID_MM), b = centre.clone().addScaledVector(u, k * GRID_MM);
        seg.push(a.clone().addScaledVector(u, -20), a.clone().addScaledVector(u, 20));
        seg.push(b.clone().addScaledVector(r, -20), b.clone().addScaledVector(r, 20));
      }
      const grid = new THREE.LineSegments(new THREE.BufferGeometry().setFromPoints(seg),
        new THREE.LineBasicMaterial({ color: 0x303030, depthTest: false, transparent: true }));
      grid.renderOrder = -5;
      grid.layers.set(def.grid);
      scene.add(grid);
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
      scene.add(line([origin, origin.clone().add(new THREE.Vector3(x, y, z).multiplyScalar(10))], c, 7, 4)));
    const cam3 = new THREE.PerspectiveCamera(40, W / H, 1, 2000);
    cam3.up.set(0, 0, 1);
    cam3.position.copy(centre).add(new THREE.Vector3(1, -1, 0.8).normalize().multiplyScalar(90));
    cam3.lookAt(centre);
    cam3.layers.set(0); [1, 2, 3, 4].forEach((l) => cam3.layers.enable(l));
    cams["3d"] = cam3;
    // the drill: shaft back along the axis (translucent, under the plan), axis ahead, tip
    // the bur: a 1.2 mm rod 25 mm back from the tip, translucent, drawn before the plan
    shaft = new THREE.Mesh(new THREE.CylinderGeometry(0.6, 0.6, 25, 12, 1),
      new THREE.MeshBasicMaterial({ color: 0x4fc3f7, transparent: true, opacity: 0.45,
        depthTest: false }));
    shaft.rotation.x = Math.PI / 2;
    shaft.position.z = -12.5;
    shaft.renderOrder = 3;
    ahead = line([new THREE.Vector3(), new THREE.Vector3(0, 0, 12)], 0x4fc3f7, 3, 0, true);
    tip = new THREE.Mesh(new THREE.SphereGeometry(0.8, 12, 8), new THREE.MeshBasicMaterial({ color: 0x9e9e9e,
      depthTest: false }));
    tip.renderOrder = 4;
    drill.clear(); drill.add(shaft, ahead, tip); drill.visible = false;
    scene.add(drill);
    state.ready = true; dirty = true;
  }

  function setFrame(msg) {
    const g = msg.guidance;
    if (!tip) return;
    if (g.tip_ct_mm && g.axis_ct) {
      drill.position.copy(v3(g.tip_ct_mm));
      drill.quaternion.setFromUnitVectors(new THREE.Vector3(0, 0, 1), v3(g.axis_ct).normalize());
      drill.visible = true;
    }
    const colour = g.valid ? STATE_COLOUR[msg.banner.state] : STATE_COLOUR.tracking_lost;
    tip.material.color.setHex(colour);
    shaft.material.color.setHex(g.valid ? 0x4fc3f7 : 0x9e9e9e);
    dirty = true;
  }

  // ?views_hz=N: draw the views at most N times a second (a weak client: software WebGL
  // must not hold back the figures, which update at every frame); default every frame
  const maxHz = Number(new URLSearchParams(location.search).get("views_hz")) || 0;
  let lastDraw = -Infinity;
  function draw(ts) {
    if (dirty && state.ready && (maxHz <= 0 || ts - lastDraw >= 1000 / maxHz - 2)) {
      dirty = false;
      lastDraw = ts;
      const views = [["top", 0, 1], ["front", 1, 1], ["lateral", 0, 0], ["3d", 1, 0]];
      for (const [name, x, y] of views) {
        renderer.setViewport(x * W, y * H, W, H);
        renderer.setScissor(x * W, y * H, W, H);
        renderer.setClearColor(0x000000, 1);
        renderer.clear();
        if (cams[name]) renderer.render(scene, cams[name]);
      }
      state.drawn += 1;
    }
    requestAnimationFrame(draw);
  }
  requestAnimationFrame(draw);
  return { setScene, setFrame, state, gl };
}
