"""Guidance read at a glance (paper III.B.2.c: "depth and orientation of the dentist's tool"
with respect to the guided path): a bullseye, a depth gauge, big numbers and a state banner.

* :class:`Bullseye` — looking down the planned axis (path frame, horizontal = path x,
  up = −path y so the picture is not mirrored when seen from above), rings in mm (default
  0.5 / 1 / 2 mm, outer edge 3 mm): the tip's lateral offset (dot, reserved tip colour) and
  where the drill axis meets the planned-depth plane (blue ring) — the angle shown as an
  offset at the apex.  Offsets beyond the outer ring are pinned to it as triangles pointing
  outward.  The rim takes the state colour.
* :class:`DepthGauge` — depth drilled from the entry (bar) against the planned drilling
  depth over the whole approach, with the near-depth band, the target zone and the
  past-depth zone; off-scale depths are pinned with an arrow and their value.
* :class:`Readout` — lateral deviation [mm], angle [°], depth and remaining depth [mm],
  each coloured by its own threshold; greyed "(last)" when tracking is lost.
* :class:`Banner` — ON TRACK / OFF TRACK / NEAR DEPTH / PAST DEPTH / TRACKING LOST in the
  state colour, with the timestamp and label.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Rectangle
from numpy.typing import ArrayLike

from navigation.display import style
from navigation.display.panel import Panel
from navigation.display.status import DepthState, NavState
from navigation.guidance.uncertainty import CHI2_95
from planning.errors import InputError
from planning.se3 import Array

if TYPE_CHECKING:  # pragma: no cover
    from navigation.display.scene import DisplayState
    from navigation.display.status import Assessment

MM = 1e-3


def _circle_xy(r: float, n: int = 120) -> tuple[Array, Array]:
    t = np.linspace(0.0, 2.0 * np.pi, n)
    return r * np.cos(t), r * np.sin(t)


class Bullseye(Panel):
    """Target view of the tip and drill axis relative to the planned axis."""

    name = "bullseye"

    def __init__(
        self, ax: Axes, rings: tuple[float, ...] = (0.5 * MM, 1 * MM, 2 * MM), outer: float = 3 * MM
    ) -> None:
        super().__init__(ax)
        if not rings or any(not (0 < r < outer) for r in rings) or not (0 < outer <= 50 * MM):
            raise InputError(
                field="bullseye rings",
                value=(rings, outer),
                expected="radii 0 < r < outer ≤ 50 mm, in metres",
            )
        self.rings = tuple(float(r) for r in rings)
        self.outer = float(outer)
        R = self.outer / MM
        ax.set_facecolor("black")
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(-1.1 * R, 1.1 * R)
        ax.set_ylim(-1.1 * R, 1.1 * R)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title("Target (looking down the planned axis)", color=style.TEXT, fontsize=9)
        for r in self.rings:
            ax.plot(*_circle_xy(r / MM), color=style.DIM_TEXT, lw=0.8)
            ax.text(
                r / MM * 0.707,
                r / MM * 0.707,
                f"{r / MM:g}",
                color=style.DIM_TEXT,
                fontsize=7,
                ha="left",
                va="bottom",
            )
        ax.plot([-R, R], [0, 0], color=style.DIM_TEXT, lw=0.5)
        ax.plot([0, 0], [-R, R], color=style.DIM_TEXT, lw=0.5)
        ax.text(1.05 * R, -0.08 * R, "x", color=style.DIM_TEXT, fontsize=7, ha="right", va="top")
        ax.text(0.98 * R, -1.08 * R, "mm", color=style.DIM_TEXT, fontsize=7, ha="right")
        (self.rim,) = ax.plot(*_circle_xy(R), lw=3.0)
        (self.link,) = ax.plot([], [], "-", color=style.AXIS_AT_APEX, lw=1.0)
        (self.apex,) = ax.plot([], [], "o", mfc="none", mec=style.AXIS_AT_APEX, ms=11, mew=2.0)
        (self.tip,) = ax.plot([], [], "o", ms=style.TIP_MARKER_SIZE + 3, mew=0.8, zorder=12)
        (self.ellipse,) = ax.plot([], [], "--", color=style.TIP, lw=1.0, zorder=11)
        for art in (self.rim, self.link, self.apex, self.tip, self.ellipse):
            self.animated(art)

    def set_scene(self, state: DisplayState) -> None:
        return None

    def path_to_data(self, xy_path: ArrayLike) -> Array:
        """Bullseye data coordinates [mm] of path-frame offsets (x, y) [m]."""
        xy = np.asarray(xy_path, dtype=np.float64)
        return np.stack([xy[..., 0], -xy[..., 1]], axis=-1) / MM

    def path_to_pixel(self, xy_path: ArrayLike) -> Array:
        """Buffer pixel of a path-frame offset (x, y) [m] on the bullseye (unclamped)."""
        return self.data_to_pixel(self.path_to_data(xy_path))

    def _pin(self, p: Array) -> tuple[Array, bool]:
        r = float(np.hypot(*p))
        R = self.outer / MM
        return (p * R / r, True) if r > R else (p, False)

    def _draw_ellipse(self, state: DisplayState, T: Array, show: bool) -> None:
        """The 95 % ellipse of the predicted lateral error about the tip (χ²₂)."""
        u = state.uncertainty
        if u is None or not show:
            self.ellipse.set_data([], [])
            return
        lam, vec = np.linalg.eigh(u.cov[:2, :2])
        k = math.sqrt(CHI2_95[2])
        t = np.linspace(0.0, 2.0 * np.pi, 73)
        pts = (vec * (k * np.sqrt(np.maximum(lam, 0.0)))) @ np.stack([np.cos(t), np.sin(t)])
        xy = self.path_to_data(T[:2, 3][None, :] + pts.T)
        self.ellipse.set_data(xy[:, 0], xy[:, 1])

    def update(self, state: DisplayState, verdict: Assessment) -> None:
        self.rim.set_color(verdict.state.colour)
        T = state.T_path_tip
        if T is None:
            for art in (self.tip, self.apex, self.link, self.ellipse):
                art.set_data([], [])
            return
        current = state.tracking_ok
        tip, pinned = self._pin(self.path_to_data(T[:2, 3]))
        self._draw_ellipse(state, T, current and not pinned)
        marker = (3, 0, math.degrees(math.atan2(tip[1], tip[0])) - 90.0) if pinned else "o"
        self.tip.set_data([tip[0]], [tip[1]])
        self.tip.set_marker(marker)
        self.tip.set_markerfacecolor(style.TIP if current else "none")
        self.tip.set_markeredgecolor("black" if current else style.GHOST)
        axis, depth = T[:3, 2], float(state.implant.drill_depth)
        if axis[2] > 1e-6 and current:
            s = (depth - T[2, 3]) / axis[2]
            at = self.path_to_data(T[:2, 3] + s * axis[:2])
            at, _ = self._pin(at)
            self.apex.set_data([at[0]], [at[1]])
            self.link.set_data([tip[0], at[0]], [tip[1], at[1]])
        else:
            self.apex.set_data([], [])
            self.link.set_data([], [])


class DepthGauge(Panel):
    """Vertical gauge over the whole approach: from :data:`APPROACH` above the entry down past
    the planned depth, with the near-depth band (the approach cue), the target zone (the last
    ``target`` before the stop) and the past-depth zone.  A tip beyond either end is pinned
    there with an arrow and its depth in words, never silently clamped."""

    name = "depth"
    #: How far above the entry [m] the gauge reaches, and below the planned depth.
    APPROACH = 10 * MM
    BELOW = 3 * MM

    def __init__(self, ax: Axes, near: float = 1 * MM, target: float = 0.5 * MM) -> None:
        super().__init__(ax)
        if not 0 < target < near:
            raise InputError(field="target", value=target, expected=f"0 < target < near ({near} m)")
        self.near, self.target = float(near), float(target)
        ax.set_facecolor("black")
        ax.set_xticks([])
        ax.tick_params(colors=style.DIM_TEXT, labelsize=7)
        ax.set_title("Depth [mm]", color=style.TEXT, fontsize=9)
        self._static: list[object] = []
        self.bar = self.animated(ax.add_patch(Rectangle((0.2, 0.0), 0.6, 0.0, zorder=3)))
        (self.level,) = ax.plot([0.05, 0.95], [0, 0], color=style.TIP, lw=2.0, zorder=4)
        self.animated(self.level)
        kw = {"ha": "center", "fontsize": 7, "color": style.TEXT, "zorder": 6,
              "transform": ax.transAxes}  # fmt: skip
        self.off_top = self.animated(ax.text(0.5, 0.99, "", va="top", **kw))
        self.off_bottom = self.animated(ax.text(0.5, 0.01, "", va="bottom", **kw))
        ax.set_xlim(0, 1)

    def set_scene(self, state: DisplayState) -> None:
        for art in self._static:
            art.remove()  # type: ignore[attr-defined]
        D = float(state.implant.drill_depth) / MM
        near, target = self.near / MM, self.target / MM
        ax = self.ax
        self._static = [
            ax.axhspan(D - near, D - target, color=style.STATE["near_depth"], alpha=0.35),
            ax.axhspan(D - target, D, color=style.STATE["on_track"], alpha=0.45),
            ax.axhspan(D, D + self.BELOW / MM, color=style.STATE["past_depth"], alpha=0.35),
            ax.axhline(D, color=style.STATE["past_depth"], lw=1.5),
            ax.axhline(0.0, color=style.DIM_TEXT, lw=1.0),
            self._mark(D - target / 2, "target", "center", style.TEXT),
            self._mark(0.0, "entry", "bottom", style.DIM_TEXT),
        ]
        top = -self.APPROACH / MM
        ax.set_ylim(D + self.BELOW / MM, top)
        ax.set_yticks(np.arange(2.0 * np.ceil(top / 2.0), D + self.BELOW / MM, 2.0))

    def _mark(self, depth_mm: float, text: str, va: str, colour: str) -> object:
        """A small label at the gauge's right edge at ``depth_mm``."""
        return self.ax.text(0.98, depth_mm, text, transform=self.ax.get_yaxis_transform(),
                            ha="right", va=va, fontsize=6, color=colour)  # fmt: skip

    def update(self, state: DisplayState, verdict: Assessment) -> None:
        fig = state.figures
        self.off_top.set_text("")
        self.off_bottom.set_text("")
        if fig is None:
            self.bar.set_height(0.0)
            self.level.set_visible(False)
            return
        lo, hi = self.ax.get_ylim()[1], self.ax.get_ylim()[0]
        d = fig.depth / MM
        depth = float(np.clip(d, lo, hi))
        if d < lo:
            self.off_top.set_text(f"▲ {-d:.1f} mm above")
        elif d > hi:
            self.off_bottom.set_text(f"▼ {d:.1f} mm deep")
        self.bar.set_height(max(depth, 0.0))
        current = state.tracking_ok
        self.bar.set_facecolor(verdict.state.colour if current else (0.6, 0.6, 0.6, 0.3))
        self.level.set_ydata([depth, depth])
        self.level.set_color(style.TIP if current else style.GHOST)
        self.level.set_visible(True)


class Readout(Panel):
    """The numbers: lateral [mm], angle [°], depth and remaining [mm]."""

    name = "numbers"
    ROWS = ("LATERAL", "ANGLE", "DEPTH", "REMAINING")

    def __init__(self, ax: Axes) -> None:
        super().__init__(ax)
        ax.set_axis_off()
        self.note = self.animated(
            ax.text(
                0.98,
                0.0,
                "",
                transform=ax.transAxes,
                ha="right",
                va="bottom",
                fontsize=7,
                color=style.DIM_TEXT,
            )
        )
        self.values = {}
        for i, label in enumerate(self.ROWS):
            y = 0.88 - i * 0.24
            ax.text(
                0.02,
                y,
                label,
                transform=ax.transAxes,
                color=style.DIM_TEXT,
                fontsize=9,
                va="center",
            )
            self.values[label] = self.animated(
                ax.text(
                    0.98,
                    y,
                    "—",
                    transform=ax.transAxes,
                    ha="right",
                    va="center",
                    fontsize=20,
                    fontweight="bold",
                    color=style.TEXT,
                )
            )

    def set_scene(self, state: DisplayState) -> None:
        return None

    def update(self, state: DisplayState, verdict: Assessment) -> None:
        self.note.set_text("± predicted 95 % bound" if state.uncertainty is not None else "")
        fig = state.figures
        if fig is None:
            for t in self.values.values():
                t.set_text("—")
                t.set_color(style.DIM_TEXT)
            return
        suffix = "" if state.tracking_ok else " (last)"
        depth_col = {
            DepthState.OK: style.TEXT,
            DepthState.NEAR: style.STATE["near_depth"],
            DepthState.PAST: style.STATE["past_depth"],
        }
        u = state.uncertainty
        lat_pm = f" ± {u.lateral_95 / MM:.2f}" if u is not None else ""
        depth_pm = f" ± {u.depth_95 / MM:.2f}" if u is not None else ""
        texts = {
            "LATERAL": (
                f"{fig.lateral / MM:.2f}{lat_pm} mm",
                style.OK_VALUE if verdict.lateral_ok else style.BAD_VALUE,
            ),
            "ANGLE": (
                f"{math.degrees(fig.angle):.1f}°",
                style.OK_VALUE if verdict.angle_ok else style.BAD_VALUE,
            ),
            "DEPTH": (
                f"{fig.depth / MM:.2f}{depth_pm} mm",
                depth_col[verdict.depth or DepthState.OK],
            ),
            "REMAINING": (
                f"{fig.remaining / MM:.2f}{depth_pm} mm",
                depth_col[verdict.depth or DepthState.OK],
            ),
        }
        for key, (text, colour) in texts.items():
            self.values[key].set_text(text + suffix)
            self.values[key].set_fontsize(20 if u is None else 15)
            self.values[key].set_color(colour if state.tracking_ok else style.DIM_TEXT)


class Banner(Panel):
    """The state banner, the timestamp and the label."""

    name = "banner"

    def __init__(self, ax: Axes) -> None:
        super().__init__(ax)
        ax.set_axis_off()
        self.box = self.animated(
            ax.add_patch(Rectangle((0, 0), 1, 1, transform=ax.transAxes, zorder=0))
        )
        self.text = self.animated(
            ax.text(
                0.5,
                0.6,
                "",
                transform=ax.transAxes,
                ha="center",
                va="center",
                fontsize=18,
                fontweight="bold",
                color="white",
            )
        )
        self.info = self.animated(
            ax.text(
                0.5,
                0.16,
                "",
                transform=ax.transAxes,
                ha="center",
                va="center",
                fontsize=8,
                color="white",
            )
        )

    def set_scene(self, state: DisplayState) -> None:
        return None

    def update(self, state: DisplayState, verdict: Assessment) -> None:
        self.box.set_facecolor(verdict.state.colour)
        banner = verdict.banner
        self.text.set_text(banner)
        self.text.set_fontsize(18 if len(banner) <= 14 else 11)
        site = state.implant.fdi.label
        extra = f" · {state.label}" if state.label else ""
        self.info.set_text(f"t = {state.timestamp:.2f} s · implant {site}{extra}")
        self.text.set_color("white" if verdict.state is not NavState.NEAR_DEPTH else "black")
