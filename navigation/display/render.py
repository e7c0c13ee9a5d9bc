"""The navigation dashboard: the four views, the CT slices and the guidance in one figure,
rendered headless (matplotlib ``Figure`` + Agg canvas, no pyplot state) — the GUI of the
integrated system (paper III.B.2.c, Fig. 11).

The figure and every artist are built once.  Per frame, :meth:`Dashboard.update` moves the
per-frame artists to a :class:`~navigation.display.scene.DisplayState` and
:meth:`Dashboard.render` blits: the static background (CT, plan, axes) is drawn once and
restored, and only the per-frame artists are drawn on it.  The background is redrawn only
when the plan, the implant or the CT changes.  ``render(full=True)`` draws everything from
scratch (the reference the blitted frames are tested against)::

    dash = Dashboard()                       # DashboardConfig() for size, layout, thresholds
    dash.update(DisplayState.from_guidance(plan, guidance, volume=ct, timestamp=t))
    rgba = dash.render()                     # (H, W, 4) uint8
    dash.save_png("frame.png")

Layouts: ``"dashboard"`` (views, slices and guidance, 16:9) and ``"views"`` (the paper's
four views 2×2 under the state banner).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the "3d" projection)
from numpy.typing import ArrayLike, NDArray

from navigation.display import style
from navigation.display.geometry import InstrumentModel
from navigation.display.guidance_view import Banner, Bullseye, DepthGauge, Readout
from navigation.display.panel import Panel
from navigation.display.projection import FRONT, LATERAL_LEFT, TOP, views_for
from navigation.display.scene import DisplayState
from navigation.display.slices import ObliqueSlice, OrthoSlice
from navigation.display.status import Assessment, Hysteresis, StatusFilter, Thresholds
from navigation.display.views import Legend, OrthoView, View3D
from planning.atomic import atomic_write_bytes
from planning.errors import InputError
from planning.se3 import Array

MM = 1e-3
LAYOUTS = ("dashboard", "views")


@dataclass(frozen=True)
class DashboardConfig:
    """Size, layout and behaviour of the dashboard (lengths [m], angles [rad])."""

    layout: str = "dashboard"
    width_px: int = 1600
    height_px: int = 900
    dpi: int = 100
    view_size: float = 70 * MM  #: edge of the cube the four views show
    slice_size: float = 40 * MM  #: width and height of the orthogonal slices
    follow_distance: float = 15 * MM  #: slices go through the tip within this of the entry
    slab: float = 1.0 * MM  #: the tip counts as in a slice within this distance
    oblique_angle: float = 0.0  #: horizontal of the oblique slice: path x turned by this
    bullseye_rings: tuple[float, ...] = (0.5 * MM, 1.0 * MM, 2.0 * MM)
    bullseye_outer: float = 3.0 * MM
    elev: float = 22.0  #: 3-D view elevation [deg] (matplotlib convention)
    azim: float = -58.0  #: 3-D view azimuth [deg]
    thresholds: Thresholds = field(default_factory=Thresholds)
    #: Banner hysteresis over consecutive frames (``None``: each frame on its own).
    hysteresis: Hysteresis | None = field(default_factory=Hysteresis)
    instrument: InstrumentModel = field(default_factory=InstrumentModel)
    blit: bool = True

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise InputError(field="layout", value=self.layout, expected=" or ".join(LAYOUTS))
        for name, lo, hi in (("width_px", 320, 7680), ("height_px", 240, 4320), ("dpi", 30, 600)):
            v = getattr(self, name)
            if not (isinstance(v, int) and lo <= v <= hi):
                raise InputError(field=name, value=v, expected=f"an integer {lo}–{hi}")
        for name, lo, hi in (
            ("view_size", 10 * MM, 500 * MM),
            ("slice_size", 5 * MM, 300 * MM),
            ("follow_distance", 0.0, 200 * MM),
            ("slab", 0.01 * MM, 20 * MM),
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise InputError(field=name, value=v, expected=f"{lo:g}–{hi:g} m (metres)")


class Dashboard:
    """The navigation display; see the module docstring."""

    def __init__(self, config: DashboardConfig | None = None) -> None:
        self.config = cfg = config or DashboardConfig()
        self.figure = Figure(
            figsize=(cfg.width_px / cfg.dpi, cfg.height_px / cfg.dpi),
            dpi=cfg.dpi,
            facecolor=style.PANEL_BG,
        )
        self.canvas = FigureCanvasAgg(self.figure)
        self.panels: dict[str, Panel] = {}
        self._build()
        self._scene_key: tuple[int, int, int] | None = None
        self._state: DisplayState | None = None
        self._verdict: Assessment | None = None
        self._background: object | None = None
        self._status = StatusFilter(cfg.thresholds, cfg.hysteresis or Hysteresis())
        self._status_on = cfg.hysteresis is not None

    # --- layout -------------------------------------------------------------------------------

    def _add(self, panel: Panel) -> None:
        self.panels[panel.name] = panel

    def _build(self) -> None:
        """Dashboard: a 3×3 block — top / front / lateral, the axial / coronal / sagittal
        slices under the views they match, then 3-D and the two oblique slices — beside the
        guidance column.  Views: the four views 2×2 under the banner."""
        cfg, fig = self.config, self.figure
        ins, size = cfg.instrument, cfg.view_size
        if cfg.layout == "dashboard":
            w, h = cfg.width_px, cfg.height_px
            block = min(0.62, 0.93 * h / w)  # the 3×3 block is square
            outer = fig.add_gridspec(
                1,
                2,
                width_ratios=(block, 0.975 - block),
                left=0.02,
                right=0.99,
                bottom=0.02,
                top=0.96,
                wspace=0.04,
            )
            grid = outer[0].subgridspec(3, 3, wspace=0.18, hspace=0.16)
            view_slots = [grid[0, 0], grid[0, 1], grid[0, 2], grid[2, 0]]
        else:
            gs = fig.add_gridspec(
                4,
                2,
                height_ratios=(1, 8, 8, 1.2),
                left=0.05,
                right=0.98,
                bottom=0.04,
                top=0.97,
                hspace=0.24,
                wspace=0.1,
            )
            view_slots = [gs[1, 0], gs[1, 1], gs[2, 0], gs[2, 1]]
            self._add(Banner(fig.add_subplot(gs[0, :])))
            self._add(Legend(fig.add_subplot(gs[3, :]), columns=5))
        # the lateral view's side is set per implant in update()
        for spec, slot in zip((TOP, FRONT, LATERAL_LEFT), view_slots[:3]):
            self._add(OrthoView(fig.add_subplot(slot), spec, ins, size))
        ax3 = fig.add_subplot(view_slots[3], projection="3d")
        self._add(View3D(ax3, ins, size, cfg.elev, cfg.azim))
        if cfg.layout == "dashboard":
            for i, kind in enumerate(("axial", "coronal", "sagittal")):
                ax = fig.add_subplot(grid[1, i])
                self._add(OrthoSlice(ax, kind, cfg.slice_size, cfg.follow_distance, cfg.slab))
            for i, (name, angle) in enumerate(
                (("oblique", cfg.oblique_angle), ("oblique90", cfg.oblique_angle + np.pi / 2))
            ):
                ax = fig.add_subplot(grid[2, 1 + i])
                self._add(ObliqueSlice(ax, angle, slab=cfg.slab, name=name))
            right = outer[1].subgridspec(
                3, 2, height_ratios=(1.2, 5, 3.6), hspace=0.18, wspace=0.1, width_ratios=(3, 1)
            )
            self._add(Banner(fig.add_subplot(right[0, :])))
            middle = right[1, :].subgridspec(1, 2, width_ratios=(1, 3), wspace=0.02)
            self._add(Legend(fig.add_subplot(middle[0, 0])))
            self._add(
                Bullseye(fig.add_subplot(middle[0, 1]), cfg.bullseye_rings, cfg.bullseye_outer)
            )
            self._add(Readout(fig.add_subplot(right[2, 0])))
            near = cfg.thresholds.near_depth
            self._add(DepthGauge(fig.add_subplot(right[2, 1]), near, min(0.5 * MM, near / 2)))

    # --- per frame ----------------------------------------------------------------------------

    def panel(self, name: str) -> Panel:
        """The panel called ``name`` (top, front, lateral, 3d, axial, coronal, sagittal,
        oblique, bullseye, depth, numbers, banner)."""
        if name not in self.panels:
            raise InputError(field="panel", value=name, expected=" / ".join(self.panels))
        return self.panels[name]

    def update(self, state: DisplayState) -> Assessment:
        """Move the display to ``state``; returns its colour-state verdict."""
        if not isinstance(state, DisplayState):
            raise InputError(field="state", value=type(state).__name__, expected="a DisplayState")
        key = (id(state.plan), state.implant.site, id(state.volume))
        if key != self._scene_key:
            lateral = self.panels["lateral"]
            assert isinstance(lateral, OrthoView)
            lateral.spec = views_for(state.implant)[2]
            for p in self.panels.values():
                p.set_scene(state)
            self._scene_key = key
            self._background = None
        if not self._status_on:
            self._status.reset()
        verdict = self._status.update(state.figures, state.lost_reason, state.timestamp)
        for p in self.panels.values():
            p.update(state, verdict)
        self._state, self._verdict = state, verdict
        return verdict

    @property
    def verdict(self) -> Assessment | None:
        """The verdict of the last update."""
        return self._verdict

    def _animated(self) -> list:
        return [a for p in self.panels.values() for a in p.animated_artists]

    def render(self, full: bool = False, copy: bool = True) -> NDArray[np.uint8]:
        """Draw the current state and return the RGBA buffer (H, W, 4).  Blits unless
        ``full`` (or ``config.blit`` is off)."""
        if self._state is None:
            raise InputError(field="state", value=None, expected="update(state) before render()")
        anims = self._animated()
        if full or not self.config.blit:
            for a in anims:
                a.set_animated(False)
            try:
                self.canvas.draw()
            finally:
                for a in anims:
                    a.set_animated(True)
            self._background = None
        else:
            if self._background is None:
                self.canvas.draw()
                self._background = self.canvas.copy_from_bbox(self.figure.bbox)
                for p in self.panels.values():
                    p.layer_dirty = False
            else:
                self.canvas.restore_region(self._background)
                dirty = [p for p in self.panels.values() if p.layer_dirty]
                for p in dirty:  # moved slices: redraw them into the background
                    for a in p.layer_artists:
                        if a.get_visible():
                            self.figure.draw_artist(a)
                    p.layer_dirty = False
                if dirty:
                    self._background = self.canvas.copy_from_bbox(self.figure.bbox)
            for a in anims:
                if a.get_visible():
                    self.figure.draw_artist(a)
        buf = np.asarray(self.canvas.buffer_rgba())
        return buf.copy() if copy else buf

    # --- output -------------------------------------------------------------------------------

    def png_bytes(self, compression: int = 1) -> bytes:
        """The current frame as PNG (renders it)."""
        return encode_png(self.render(copy=False), compression)

    def save_png(self, path: str | os.PathLike[str], compression: int = 3) -> Path:
        """Render and write the frame to ``path`` atomically."""
        return atomic_write_bytes(path, self.png_bytes(compression))

    def ct_to_pixel(self, panel: str, p_ct: ArrayLike) -> Array:
        """Buffer pixel (column, row) where ct point(s) ``p_ct`` [m] are drawn in ``panel``
        (renders once first if nothing was rendered yet)."""
        if self._background is None and self._state is not None:
            self.render(copy=False)
        return self.panel(panel).ct_to_pixel(p_ct)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) [px] of a frame."""
        w, h = self.canvas.get_width_height()
        return int(w), int(h)


def encode_png(rgba: NDArray[np.uint8], compression: int = 1) -> bytes:
    """PNG bytes of an RGBA (or RGB) uint8 image (OpenCV encoder; alpha dropped).  Levels
    ≤ 3 use the run-length strategy with the "up" filter: lossless like any PNG, about twice
    as fast as zlib's default on dashboard frames (large flat areas) for a similar size."""
    img = np.asarray(rgba)
    if img.ndim != 3 or img.shape[2] not in (3, 4) or img.dtype != np.uint8:
        raise InputError(
            field="frame", value=f"shape {img.shape}, {img.dtype}", expected="(H, W, 3|4) uint8"
        )
    code = cv2.COLOR_RGBA2BGR if img.shape[2] == 4 else cv2.COLOR_RGB2BGR
    params = [cv2.IMWRITE_PNG_COMPRESSION, int(compression)]
    if compression <= 3:
        params += [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
        params += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]
    ok, data = cv2.imencode(".png", cv2.cvtColor(img, code), params)
    if not ok:  # pragma: no cover - OpenCV failure
        raise InputError(field="frame", value="encoder failed", expected="an encodable image")
    return data.tobytes()
