"""Raster overlays of the safety structures and their margins (paper Fig. 2: the planned
path must keep clear of the nerve canal and the neighbouring roots).

Every structure of :class:`planning.safety.SafetyStructures` is a ball-swept tube: a nerve
canal is its centre polyline with the canal radius, a root or an existing implant a capsule
(segment and radius), exactly as :func:`planning.safety.check` measures clearances.  For a
grid of points (the pixels of a CT slice in 3-D, or of an orthographic view in 2-D after
projecting the structures — the orthographic projection of a ball-swept tube is the 2-D
set within the radius of the projected centre line), :func:`overlay_rgba` colours the
structure itself and, around it, the band out to radius + required margin.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from navigation.display import style
from navigation.display.geometry import Cylinder, in_cylinder, segments_distance
from planning.plan import Implant, ImplantPlan
from planning.se3 import Array

RGBA = tuple[float, float, float, float]


class Tube(NamedTuple):
    """A ball-swept tube: segments ``a[m]–b[m]`` (M, 3) [m, ct], ``radius`` and the required
    ``margin`` [m], and the colours of the structure and of its margin band."""

    name: str
    a: Array
    b: Array
    radius: float
    margin: float
    colour: RGBA
    margin_colour: RGBA


def safety_tubes(plan: ImplantPlan, implant: Implant) -> list[Tube]:
    """The nerve canals, roots / existing implants and the other planned implants of
    ``plan`` as tubes with the plan's margins (the chosen ``implant`` excluded)."""
    m = plan.safety.margins
    out: list[Tube] = []
    for n in plan.safety.nerves:
        pts = n.points
        out.append(
            Tube(n.name, pts[:-1], pts[1:], n.radius, m.nerve, style.NERVE, style.NERVE_MARGIN)
        )
    for ob in plan.safety.obstacles:
        margin = m.for_kind(ob.kind)
        colour = style.ROOT if ob.kind == "root" else style.OTHER_IMPLANT
        out.append(
            Tube(
                ob.name, ob.start[None], ob.end[None], ob.radius, margin, colour, style.ROOT_MARGIN
            )
        )
    for other in plan.implants:
        if other.site == implant.site:
            continue
        end = other.point_at(max(other.length, float(other.drill_depth)))
        out.append(
            Tube(
                f"planned {other.site}",
                other.entry[None],
                end[None],
                other.radius,
                m.implant,
                style.OTHER_IMPLANT,
                style.ROOT_MARGIN,
            )
        )
    return out


def overlay_rgba(
    points: ArrayLike,
    shape: tuple[int, int],
    tubes: Sequence[Tube],
    project: Callable[[Array], Array] | None = None,
    implant: Cylinder | None = None,
) -> NDArray[np.float32]:
    """RGBA image (``shape`` + (4,), float 0–1) over the grid ``points`` ((H·W, d), row-major):
    each tube's core where the distance to its centre line ≤ radius, its margin band where
    ≤ radius + margin; with ``implant`` (3-D grids only), the planned implant's section.
    ``project`` maps the tubes' 3-D points to the grid's space (e.g. a view's (h, v))."""
    P = np.asarray(points, dtype=np.float64)
    out = np.zeros((P.shape[0], 4), dtype=np.float32)
    lo, hi = P.min(axis=0), P.max(axis=0)
    dists = []
    for tube in tubes:  # every margin band first, then every core on top
        a, b = (tube.a, tube.b) if project is None else (project(tube.a), project(tube.b))
        reach = tube.radius + tube.margin
        near = np.all((np.minimum(a, b) - reach <= hi) & (np.maximum(a, b) + reach >= lo), axis=1)
        if not near.any():  # no segment's box reaches the grid's box
            dists.append(np.full(len(P), np.inf))
            continue
        dists.append(dist := segments_distance(P, a[near], b[near]))
        out[dist <= tube.radius + tube.margin] = tube.margin_colour
    for tube, dist in zip(tubes, dists):
        out[dist <= tube.radius] = tube.colour
    if implant is not None:
        out[in_cylinder(P, implant)] = style.IMPLANT_FILL
    return out.reshape(*shape, 4)
