"""The station's heavy data, sent once per connection: CT slices, the bone surface, the plan.

Everything is in the CT frame (LPS: +x patient left, +y posterior, +z superior), in
millimetres in the message (SI inside).  The page draws the three orthogonal CT slices
through the planned entry as textured quads (``corners_mm``: the four corners of the pixel
grid in ct, for texture coordinates (0,0), (1,0), (1,1), (0,1)), a point cloud of the bone
surface for the 3-D view, and the planned implant axis (entry → drill end) with its radius.

The view table gives each orthographic view its viewing direction and screen-up vector in
ct and the anatomical letters on its four edges, so orientation letters and axis names are
computed here once, not guessed by the page.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass
from typing import Any

import numpy as np

from navigation.display.orientation import EdgeLetters, letter
from planning.ct import CTVolume, Slice
from planning.errors import InputError
from planning.implant import Implant
from planning.se3 import Array

MM = 1e-3
#: Slice window [m] and pixel pitch [m].
SLICE_EXTENT = 40 * MM
SLICE_PIXEL = 0.25 * MM
#: Display window of the slices [HU].
HU_LOW, HU_HIGH = -500.0, 1500.0
#: Bone threshold [HU] of the surface cloud and its largest number of points.
BONE_HU = 300.0
MAX_SURFACE_POINTS = 6000

#: name → (toward the viewer, screen up) in ct: Top from superior with posterior up, Front
#: from anterior with superior up, Lateral from patient left with superior up.
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "top": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "front": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "lateral": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
}


def view_table() -> dict[str, dict[str, Any]]:
    """Each orthographic view: ``toward``, ``up``, ``right`` (unit vectors in ct) and the
    letters at its ``right``/``left``/``top``/``bottom`` edges with the axis names."""
    out: dict[str, dict[str, Any]] = {}
    for name, (toward, up) in VIEWS.items():
        t, u = np.asarray(toward), np.asarray(up)
        r = np.cross(u, t)
        e = EdgeLetters.of(r, u)
        out[name] = {
            "toward": t.tolist(),
            "up": u.tolist(),
            "right": r.tolist(),
            "letters": {"right": e.right, "left": e.left, "top": e.top, "bottom": e.bottom},
            "x_axis": e.x_axis,
            "y_axis": e.y_axis,
        }
    return out


def _encode_slice(name: str, s: Slice) -> dict[str, Any]:
    img = np.clip((s.image - HU_LOW) / (HU_HIGH - HU_LOW), 0.0, 1.0)
    data = np.ascontiguousarray((img * 255.0 + 0.5).astype(np.uint8))
    H, W = data.shape
    corners = s.pixel_to_ct(np.array([[-0.5, -0.5], [W - 0.5, -0.5], [W - 0.5, H - 0.5],
                                      [-0.5, H - 0.5]]))  # fmt: skip
    return {
        "name": name,
        "width": W,
        "height": H,
        "pixel_mm": s.pixel_size / MM,
        "corners_mm": np.round(corners / MM, 3).tolist(),
        "data_b64": base64.b64encode(data.tobytes()).decode("ascii"),
        "window_hu": [HU_LOW, HU_HIGH],
    }


def surface_points(volume: CTVolume, max_points: int = MAX_SURFACE_POINTS) -> Array:
    """Up to ``max_points`` ct points [m] (N, 3) on the bone surface (voxels ≥ ``BONE_HU``
    with a face neighbour below it), a seeded, deterministic subsample."""
    if not isinstance(volume, CTVolume):
        raise InputError(field="volume", value=type(volume).__name__, expected="a CTVolume")
    bone = volume.hu >= BONE_HU  # (k, j, i)
    inner = bone.copy()
    for axis in range(3):
        for step in (1, -1):
            inner &= np.roll(bone, step, axis=axis)
    ijk = np.argwhere(bone & ~inner)[:, ::-1]  # (k, j, i) → (i, j, k)
    if len(ijk) > max_points:
        rng = np.random.default_rng(0)
        ijk = ijk[np.sort(rng.choice(len(ijk), max_points, replace=False))]
    return volume.voxel_to_ct(ijk.astype(float)) if len(ijk) else np.zeros((0, 3))


@dataclass(frozen=True)
class StationScene:
    """The static scene of a navigation session.

    Attributes:
        volume: the CT (ct frame, metres).
        implant: the planned implant (its entry, axis, drilling depth).
    """

    volume: CTVolume
    implant: Implant

    @property
    def T_ct_path(self) -> Array:
        """The planned path frame in ct [m]."""
        return self.implant.T_ct_path

    def message_body(self) -> dict[str, Any]:
        """The scene in message units (mm): slices, surface cloud, plan, views."""
        imp = self.implant
        e = imp.entry
        slices = [
            _encode_slice("axial", self.volume.axial(e, width=SLICE_EXTENT, height=SLICE_EXTENT,
                                                     pixel_size=SLICE_PIXEL)),
            _encode_slice("coronal", self.volume.coronal(e, width=SLICE_EXTENT,
                                                         height=SLICE_EXTENT,
                                                         pixel_size=SLICE_PIXEL)),
            _encode_slice("sagittal", self.volume.sagittal(e, width=SLICE_EXTENT,
                                                           height=SLICE_EXTENT,
                                                           pixel_size=SLICE_PIXEL)),
        ]  # fmt: skip
        T = self.T_ct_path
        return {
            "frame": "ct (LPS: +x left, +y posterior, +z superior)",
            "plan": {
                "site": int(imp.fdi.code),
                "entry_mm": np.round(e / MM, 3).tolist(),
                "end_mm": np.round(imp.drill_end / MM, 3).tolist(),
                "axis": np.round(imp.axis, 6).tolist(),
                "radius_mm": round(imp.radius / MM, 3),
                "planned_depth_mm": round(float(imp.drill_depth) / MM, 3),
                "path_x_letter": letter(T[:3, 0]),
                "path_y_letter": letter(T[:3, 1]),
                "path_mx_letter": letter(-T[:3, 0]),
                "path_my_letter": letter(-T[:3, 1]),
            },
            "slices": slices,
            "surface_mm": np.round(surface_points(self.volume) / MM, 2).tolist(),
            "views": view_table(),
        }


__all__ = ["VIEWS", "StationScene", "letter", "surface_points", "view_table"]
