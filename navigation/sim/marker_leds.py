"""Markers' LEDs placed in the camera frame: what the simulated camera is given to render.

A marker (:class:`~navigation.markers.geometry.MarkerGeometry`) at a pose ``T_cam_marker``
puts its LEDs at ``T · leds`` with every LED's emission normal the marker's normal turned by
the pose (a marker without a normal faces its +z).  :func:`posed_leds` places one marker;
:func:`marker_leds` places several by role, with the LEDs an occlusion hides flagged — the
arrays :meth:`navigation.sim.camera.SimulatedStereoCamera.render` takes.  Units: m.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.geometry import MarkerGeometry
from planning import se3
from planning.errors import InputError
from planning.se3 import Array

_PLUS_Z = np.array([0.0, 0.0, 1.0])


def posed_leds(geom: MarkerGeometry, T_cam_marker: Array) -> tuple[Array, Array]:
    """LED positions (n, 3) [m, cam] and normals (n, 3) of ``geom`` at ``T_cam_marker``."""
    T = T_cam_marker
    n = geom.normal if geom.normal is not None else _PLUS_Z
    return geom.leds @ T[:3, :3].T + T[:3, 3], np.repeat((T[:3, :3] @ n)[None], geom.n_leds, 0)


def marker_leds(
    markers: Mapping[str, MarkerGeometry],
    T_cam_marker: Mapping[str, ArrayLike],
    occluded: Mapping[str, list[int]] | None = None,
) -> tuple[Array, Array, np.ndarray]:
    """LED positions (N, 3) [m, cam], normals (N, 3) and hidden flags (N,) of the markers
    (role → geometry) at the poses ``T_cam_marker`` (role → pose), in that dict's order;
    ``occluded``: role → hidden LED indices."""
    pts, nrm, hid = [], [], []
    occluded = occluded or {}
    for role in occluded:
        if role not in T_cam_marker:
            raise InputError(
                field=f"occluded[{role!r}]", value=role, expected=f"one of {list(T_cam_marker)}"
            )
    for role, T in T_cam_marker.items():
        if role not in markers:
            raise InputError(field="T_cam_marker", value=role, expected=" / ".join(markers))
        T = se3.validate_transform(T, f"T_cam_marker[{role!r}]")
        g = markers[role]
        p, n = posed_leds(g, T)
        pts.append(p)
        nrm.append(n)
        h = np.zeros(g.n_leds, bool)
        for i in occluded.get(role, []):
            if not (isinstance(i, (int, np.integer)) and 0 <= i < g.n_leds):
                raise InputError(
                    field=f"occluded[{role!r}]",
                    value=i,
                    expected=f"LED indices 0..{g.n_leds - 1}",
                )
            h[i] = True
        hid.append(h)
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool)
    return np.concatenate(pts), np.concatenate(nrm), np.concatenate(hid)


__all__ = ["marker_leds", "posed_leds"]
