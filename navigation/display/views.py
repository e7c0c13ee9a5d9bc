"""The paper's four views of the scene — top, front, lateral and 3D (III.B.2.c, Fig. 11).

Each view shows the jaw (CT maximum-intensity projection behind the 2-D views, a sparse
bone-surface cloud in 3-D), the planned implant (cylinder of its diameter and length, its
entry and apex and the planned axis), the safety structures with their margin bands (nerve
canal, roots, other implants), the stent fiducials PLM1..n, the drill (handpiece and bit at
the tracked tip pose, the drill axis continued ahead of the tip) and the digitizer when
present.  When tracking is lost the last pose is drawn ghosted (grey, dashed) — never in
the reserved tip colour — and the view says TRACKING LOST.

2-D views draw in millimetres along the view's right/up axes; the 3-D view in ct mm.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon
from mpl_toolkits.mplot3d import proj3d
from mpl_toolkits.mplot3d.art3d import Line3D
from numpy.typing import ArrayLike

from navigation.display import style
from navigation.display.geometry import (
    Cylinder,
    InstrumentModel,
    circle,
    convex_hull_2d,
    cylinder_points,
)
from navigation.display.orientation import EdgeLetters
from navigation.display.overlay import overlay_rgba, safety_tubes
from navigation.display.panel import Panel
from navigation.display.projection import ViewSpec, Window, mip, surface_points
from planning.se3 import Array

if TYPE_CHECKING:  # pragma: no cover
    from navigation.display.scene import DisplayState
    from navigation.display.status import Assessment

MM = 1e-3
#: Pitch [m] of the safety-structure raster of the 2-D views.
OVERLAY_PITCH = 0.25 * MM
#: How far [m] the drill axis is drawn ahead of the tip.
AXIS_AHEAD = 12 * MM


def _style_tip(line: Line2D, current: bool, colour: str) -> None:
    if current:
        line.set_markerfacecolor(colour)
        line.set_markeredgecolor("black")
    else:
        line.set_markerfacecolor("none")
        line.set_markeredgecolor(style.GHOST)


class OrthoView(Panel):
    """A 2-D orthographic view (top, front or lateral) of the window."""

    def __init__(
        self,
        ax: Axes,
        spec: ViewSpec,
        instrument: InstrumentModel,
        view_size: float,
    ) -> None:
        super().__init__(ax)
        self.name = spec.name
        self.spec = spec
        self.instrument = instrument
        self.view_size = view_size
        ax.set_facecolor("black")
        ax.set_aspect("equal", adjustable="box")
        ax.tick_params(colors=style.DIM_TEXT, labelsize=6, length=2)
        ax.set_title(spec.name.capitalize(), color=style.TEXT, fontsize=9, pad=3)
        self._static: list[object] = []
        self.bit = self.animated(Polygon(np.zeros((3, 2)), closed=True, zorder=6))
        self.head = self.animated(Polygon(np.zeros((3, 2)), closed=True, zorder=5))
        self.body = self.animated(Polygon(np.zeros((3, 2)), closed=True, zorder=5))
        self.stylus = self.animated(Polygon(np.zeros((3, 2)), closed=True, zorder=5))
        for p in (self.bit, self.head, self.body, self.stylus):
            ax.add_patch(p)
        # the plan's outline and axis again, over the instrument: a handpiece seen from
        # above must never hide where to drill (issue 15)
        (self.plan_over,) = ax.plot([], [], "-", color=style.IMPLANT, lw=1.0, zorder=7)
        (self.axis_over,) = ax.plot([], [], "--", color=style.PLANNED_AXIS, lw=0.8, zorder=7)
        self.animated(self.plan_over)
        self.animated(self.axis_over)
        (self.ahead,) = ax.plot([], [], ":", color=style.DRILL_EXTENSION, lw=1.2, zorder=6)
        self.animated(self.ahead)
        (self.dtip,) = ax.plot([], [], "o", ms=style.DTIP_MARKER_SIZE, mew=0.8, zorder=11)
        (self.tip,) = ax.plot([], [], "o", ms=style.TIP_MARKER_SIZE, mew=0.8, zorder=12)
        self.animated(self.dtip)
        self.animated(self.tip)
        self.lost = self.lost_text()

    # --- static -------------------------------------------------------------------------------

    def _mm(self, p_ct: ArrayLike) -> Array:
        return self.spec.project(p_ct) / MM

    def set_scene(self, state: DisplayState) -> None:
        for art in self._static:
            art.remove()  # type: ignore[attr-defined]
        self._static = []
        ax, implant = self.ax, state.implant
        window = Window.around(implant, self.view_size)
        (h0, h1), (v0, v1) = window.limits(self.spec)
        if state.volume is not None:
            bg = mip(state.volume, self.spec, window)
            self._static.append(
                ax.imshow(
                    bg.image,
                    origin="lower",
                    extent=tuple(e / MM for e in bg.extent),
                    cmap="gray",
                    vmin=style.HU_WINDOW[0],
                    vmax=style.HU_WINDOW[1],
                    interpolation="bilinear",
                    zorder=0,
                )
            )
        n = max(2, round((h1 - h0) / OVERLAY_PITCH))
        hs = np.linspace(h0, h1, n)
        vs = np.linspace(v0, v1, n)
        H, V = np.meshgrid(hs, vs)
        rgba = overlay_rgba(
            np.column_stack([H.ravel(), V.ravel()]),
            H.shape,
            safety_tubes(state.plan, implant),
            project=self.spec.project,
        )
        self._static.append(
            ax.imshow(
                rgba,
                origin="lower",
                extent=(h0 / MM, h1 / MM, v0 / MM, v1 / MM),
                interpolation="nearest",
                zorder=1,
            )
        )
        ax.set_xlim(h0 / MM, h1 / MM)
        ax.set_ylim(v0 / MM, v1 / MM)
        letters = EdgeLetters.of(self.spec.right, self.spec.up)
        ax.set_xlabel(letters.x_axis, color=style.DIM_TEXT, fontsize=6, labelpad=1)
        ax.set_ylabel(letters.y_axis, color=style.DIM_TEXT, fontsize=6, labelpad=1)
        self._static += self.edge_letters(self.spec.right, self.spec.up)
        cyl = Cylinder(implant.entry, implant.apex, implant.radius)
        hull = convex_hull_2d(self._mm(cylinder_points(cyl, 24)))
        self._static.append(
            ax.add_patch(
                Polygon(
                    hull, closed=True, fc=style.IMPLANT_FILL, ec=style.IMPLANT, lw=1.2, zorder=3
                )
            )
        )
        axis = self._mm([implant.point_at(-8 * MM), implant.point_at(implant.drill_depth + 3 * MM)])
        self._static += ax.plot(*axis.T, "--", color=style.PLANNED_AXIS, lw=0.8, zorder=3)
        self.plan_over.set_data(*np.vstack([hull, hull[:1]]).T)
        self.axis_over.set_data(*axis.T)
        entry, end = self._mm(implant.entry), self._mm(implant.drill_end)
        self._static += ax.plot(*entry, "o", mfc="none", mec=style.IMPLANT, ms=6, zorder=4)
        self._static += ax.plot(*end, "_", color=style.IMPLANT, ms=10, mew=1.5, zorder=4)
        fids = self._mm(state.plan.fiducial_points())
        self._static += ax.plot(*fids.T, "+", color=style.FIDUCIAL, ms=6, zorder=4)

    # --- per frame ----------------------------------------------------------------------------

    def _silhouette(self, patch: Polygon, cyl: Cylinder | None) -> None:
        if cyl is None:
            patch.set_visible(False)
            return
        patch.set_xy(convex_hull_2d(self._mm(cylinder_points(cyl, 12))))
        patch.set_visible(True)

    def update(self, state: DisplayState, verdict: Assessment) -> None:
        current = state.tracking_ok
        T = state.T_ct_tip
        parts = (None, None, None) if T is None else self.instrument.drill(T, state.bit_diameter)
        for patch, cyl in zip((self.bit, self.head, self.body), parts):
            self._silhouette(patch, cyl)
        if current:
            self.bit.set(fc=style.BIT, ec=style.BIT_EDGE, lw=0.8, ls="-", alpha=1.0)
            for p in (self.head, self.body):
                p.set(fc=style.HANDPIECE, ec=style.HANDPIECE_EDGE, lw=0.8, ls="-", alpha=None)
        else:
            for p in (self.bit, self.head, self.body):
                p.set(fc=(0.6, 0.6, 0.6, 0.25), ec=style.GHOST, lw=0.8, ls="--", alpha=None)
        if T is None:
            self.tip.set_data([], [])
            self.ahead.set_data([], [])
        else:
            tip = self._mm(T[:3, 3])
            self.tip.set_data([tip[0]], [tip[1]])
            _style_tip(self.tip, current, style.TIP)
            ahead = self._mm([T[:3, 3], T[:3, 3] + AXIS_AHEAD * T[:3, 2]])
            self.ahead.set_data(ahead[:, 0], ahead[:, 1])
            self.ahead.set_visible(current)
        D = state.T_ct_dtip
        self._silhouette(self.stylus, None if D is None else self.instrument.digitizer(D))
        if D is None:
            self.dtip.set_data([], [])
        else:
            d = self._mm(D[:3, 3])
            self.dtip.set_data([d[0]], [d[1]])
            _style_tip(self.dtip, not state.digitizer_stale, style.DTIP)
            ghost = state.digitizer_stale
            self.stylus.set(
                fc=(0.6, 0.6, 0.6, 0.25) if ghost else style.DIGITIZER,
                ec=style.GHOST if ghost else style.DIGITIZER_EDGE,
                ls="--" if ghost else "-",
                lw=0.8,
            )
        self.lost.set_visible(not current)

    def ct_to_pixel(self, p_ct: ArrayLike) -> Array:
        return self.data_to_pixel(self._mm(p_ct))


#: The colour legend: (label, line style keywords) — one entry per colour the views use.
LEGEND = (
    ("planned implant", {"color": style.IMPLANT, "lw": 2.0}),
    ("planned axis", {"color": style.PLANNED_AXIS, "lw": 1.0, "ls": "--"}),
    ("drill", {"color": style.BIT, "lw": 3.0}),
    ("drill tip", {"color": "black", "marker": "o", "mfc": style.TIP, "ls": "none"}),
    ("digitizer tip", {"color": "black", "marker": "o", "mfc": style.DTIP, "ls": "none"}),
    ("nerve canal", {"color": style.NERVE[:3], "lw": 3.0}),
    ("roots", {"color": style.ROOT[:3], "lw": 3.0}),
    ("safety margin", {"color": style.NERVE_MARGIN[:3], "lw": 3.0, "alpha": 0.6}),
    ("fiducial", {"color": style.FIDUCIAL, "marker": "+", "ls": "none"}),
    ("last pose (lost)", {"color": style.GHOST, "lw": 1.0, "ls": "--"}),
)


class Legend(Panel):
    """The colour legend of the views and slices (one entry per colour, :data:`LEGEND`), in
    its own panel so that no reserved colour appears inside a view but the tip itself."""

    name = "legend"

    def __init__(self, ax: Axes, columns: int = 1) -> None:
        super().__init__(ax)
        ax.set_axis_off()
        handles = [Line2D([], [], label=label, **kw) for label, kw in LEGEND]
        ax.legend(
            handles=handles, loc="center", ncol=columns, fontsize=7, frameon=True,
            facecolor="black", edgecolor=style.BOX, labelcolor=style.TEXT, handlelength=1.8,
        )  # fmt: skip

    def set_scene(self, state: DisplayState) -> None:
        return None

    def update(self, state: DisplayState, verdict: Assessment) -> None:
        return None


def _wire(cyl: Cylinder, n: int = 16, generators: int = 4) -> Array:
    """NaN-separated polyline [m] of a cylinder wireframe: both end circles and generators."""
    pts = cylinder_points(cyl, n)
    c0, c1 = pts[:n], pts[n:]
    nan = np.full((1, 3), np.nan)
    parts = [c0, c0[:1], nan, c1, c1[:1], nan]
    for g in range(0, n, max(1, n // generators)):
        parts += [c0[g : g + 1], c1[g : g + 1], nan]
    return np.vstack(parts)


class View3D(Panel):
    """The 3-D view (mplot3d, orthographic-looking perspective of the window)."""

    name = "3d"

    def __init__(
        self,
        ax: Axes,
        instrument: InstrumentModel,
        view_size: float,
        elev: float = 22.0,
        azim: float = -58.0,
    ) -> None:
        super().__init__(ax)
        self.instrument = instrument
        self.view_size = view_size
        ax.set_facecolor("black")
        ax.view_init(elev=elev, azim=azim)
        ax.set_proj_type("ortho")
        ax.set_box_aspect((1, 1, 1))
        ax.set_axis_off()
        ax.set_title("3D", color=style.TEXT, fontsize=9, pad=0)
        self._static: list[object] = []

        def line(**kw: object) -> Line3D:
            (art,) = ax.plot([], [], [], **kw)
            return self.animated(art)

        self.bit = line(color=style.BIT, lw=2.5)
        self.head = line(color=style.HANDPIECE_EDGE, lw=0.8)
        self.body = line(color=style.HANDPIECE_EDGE, lw=0.8)
        self.stylus = line(color=style.DIGITIZER, lw=1.5)
        self.dtip = line(marker="o", ms=style.DTIP_MARKER_SIZE, mew=0.8, ls="none")
        self.tip = line(marker="o", ms=style.TIP_MARKER_SIZE, mew=0.8, ls="none")
        self.lost = self.lost_text(three_d=True)

    def set_scene(self, state: DisplayState) -> None:
        for art in self._static:
            art.remove()  # type: ignore[attr-defined]
        self._static = []
        ax, implant = self.ax, state.implant
        window = Window.around(implant, self.view_size)
        lo, hi = (window.center - window.half) / MM, (window.center + window.half) / MM
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        c = window.corners / MM
        for i in range(8):
            for j in range(i + 1, 8):
                if np.count_nonzero(np.abs(c[i] - c[j]) > 1e-9) == 1:
                    self._static += ax.plot(*np.stack([c[i], c[j]]).T, color=style.BOX, lw=0.5)
        if state.volume is not None:
            pts = surface_points(state.volume, window) / MM
            if len(pts):
                self._static.append(
                    ax.scatter(*pts.T, s=0.6, c=style.BONE_CLOUD, alpha=0.35, depthshade=False)
                )
        wire = _wire(Cylinder(implant.entry, implant.apex, implant.radius), 24, 8) / MM
        self._static += ax.plot(*wire.T, color=style.IMPLANT, lw=1.0)
        axis = np.stack([implant.point_at(-8 * MM), implant.point_at(implant.drill_depth)]) / MM
        self._static += ax.plot(*axis.T, "--", color=style.PLANNED_AXIS, lw=0.8)
        m = state.plan.safety.margins
        for nerve in state.plan.safety.nerves:
            self._static += ax.plot(*(nerve.points / MM).T, color=style.NERVE[:3], lw=2.0)
            pts = nerve.points
            for k in range(0, len(pts) - 1, 3):
                ring = circle(pts[k], pts[k + 1] - pts[k], nerve.radius + m.nerve, 20) / MM
                ring = np.vstack([ring, ring[:1]])
                self._static += ax.plot(*ring.T, color=style.NERVE_MARGIN[:3], lw=0.5, alpha=0.6)
        for ob in state.plan.safety.obstacles:
            if ob.is_point:
                self._static += ax.plot(*(ob.start / MM)[:, None], "o", color=style.ROOT[:3], ms=3)
                continue
            wire = _wire(Cylinder(ob.start, ob.end, ob.radius), 16, 4) / MM
            self._static += ax.plot(*wire.T, color=style.ROOT[:3], lw=0.7)
        fids = state.plan.fiducial_points() / MM
        self._static += ax.plot(*fids.T, "+", color=style.FIDUCIAL, ms=6, ls="none")

    def update(self, state: DisplayState, verdict: Assessment) -> None:
        current = state.tracking_ok
        T = state.T_ct_tip
        if T is None:
            for art in (self.bit, self.head, self.body, self.tip):
                art.set_data_3d([], [], [])
        else:
            bit, head, body = self.instrument.drill(T, state.bit_diameter)
            self.bit.set_data_3d(*(np.stack([bit.p0, bit.p1]) / MM).T)
            self.head.set_data_3d(*(_wire(head, 12, 4) / MM).T)
            self.body.set_data_3d(*(_wire(body, 12, 4) / MM).T)
            self.tip.set_data_3d(*(T[:3, 3:4] / MM))
            _style_tip(self.tip, current, style.TIP)
            self.bit.set_color(style.BIT if current else style.GHOST)
            self.bit.set_linestyle("-" if current else "--")
            for art in (self.head, self.body):
                art.set_color(style.HANDPIECE_EDGE if current else style.GHOST)
        D = state.T_ct_dtip
        if D is None:
            self.stylus.set_data_3d([], [], [])
            self.dtip.set_data_3d([], [], [])
        else:
            st = self.instrument.digitizer(D)
            self.stylus.set_data_3d(*(np.stack([st.p0, st.p1]) / MM).T)
            self.stylus.set_color(style.GHOST if state.digitizer_stale else style.DIGITIZER)
            self.dtip.set_data_3d(*(D[:3, 3:4] / MM))
            _style_tip(self.dtip, not state.digitizer_stale, style.DTIP)
        self.lost.set_visible(not current)

    def ct_to_pixel(self, p_ct: ArrayLike) -> Array:
        p = np.asarray(p_ct, dtype=np.float64) / MM
        flat = p.reshape(-1, 3)
        x, y, _ = proj3d.proj_transform(flat[:, 0], flat[:, 1], flat[:, 2], self.ax.get_proj())
        return self.data_to_pixel(np.column_stack([x, y])).reshape(*p.shape[:-1], 2)
