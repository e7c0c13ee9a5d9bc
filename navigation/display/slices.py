"""2-D views over the CT: axial, coronal and sagittal slices through the drill tip (or the
planned entry while the tip is not near), and an oblique slice along the planned axis
(paper III.B.2.c: the tool "related to patient image information").

Each slice is resampled from the CT (:meth:`planning.ct.CTVolume.axial` etc.) over a fixed
window centred on the planned entry; only the plane's position along its normal follows the
tip, so the picture does not jump and is resampled only when the plane moves by half a pixel.
On the slice: the safety structures cut by the plane with their margin bands, the planned
implant's section, the planned axis, entry and drilling end (projected along the normal),
the drill axis and the tip — in the reserved tip colour when the tip lies in the slice
(within ``slab``) and tracking is current, light pink when it lies off the plane, a grey
ring when tracking is lost.  Drawing uses :meth:`planning.ct.Slice.ct_to_pixel`; the axes'
data coordinates are slice pixel coordinates (u, v).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from numpy.typing import ArrayLike

from navigation.display import style
from navigation.display.geometry import Cylinder
from navigation.display.orientation import offset_words
from navigation.display.overlay import overlay_rgba, safety_tubes
from navigation.display.panel import Panel
from navigation.display.views import AXIS_AHEAD
from planning.ct import CTVolume, Slice
from planning.errors import InputError
from planning.se3 import Array

if TYPE_CHECKING:  # pragma: no cover
    from navigation.display.scene import DisplayState
    from navigation.display.status import Assessment

MM = 1e-3
#: Normals of the orthogonal slices and whether image rows increase upward on screen
#: (axial is shown from above like the top view; coronal/sagittal superior up).
ORTHO = {
    "axial": ((0.0, 0.0, 1.0), True),
    "coronal": ((0.0, 1.0, 0.0), False),
    "sagittal": ((1.0, 0.0, 0.0), False),
}


#: Length [m] of the scale bar on every slice.
SCALE_BAR = 5 * MM

CAPTION = {
    "color": style.TEXT,
    "fontsize": 6,
    "zorder": 8,
    "bbox": {"facecolor": "black", "alpha": 0.65, "edgecolor": "none", "pad": 1.5},
}


class SlicePanel(Panel):
    """Common drawing of a CT slice, the plan on it and the tip."""

    def __init__(self, ax: Axes, name: str, slab: float = 1.0 * MM, v_up: bool = False) -> None:
        super().__init__(ax)
        self.name = name
        self.slab = float(slab)
        self.v_up = v_up
        self.slice: Slice | None = None
        self.volume: CTVolume | None = None
        self._static: list[object] = []
        self._marks: list = []  # orientation letters and the scale bar
        self._tubes: list = []
        self._implant: Cylinder | None = None
        ax.set_facecolor("black")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(name.capitalize(), color=style.TEXT, fontsize=9, pad=3)
        kw = {"origin": "upper", "interpolation": "bilinear", "zorder": 0}
        self.image = ax.imshow(np.zeros((2, 2)), cmap="gray", **kw)
        self.image.set_clim(*style.HU_WINDOW)
        self.overlay = ax.imshow(
            np.zeros((2, 2, 4)), origin="upper", interpolation="nearest", zorder=1
        )
        self.flip_u = False
        (self.drill,) = ax.plot([], [], "-", color=style.BIT, lw=2.0, zorder=6)
        (self.ahead,) = ax.plot([], [], ":", color=style.DRILL_EXTENSION, lw=1.2, zorder=6)
        (self.tip,) = ax.plot([], [], "o", ms=style.TIP_MARKER_SIZE, mew=0.8, zorder=12)
        for art in (self.drill, self.ahead, self.tip):
            self.animated(art)
        self.caption = ax.text(0.02, 0.02, "", transform=ax.transAxes, **CAPTION)
        self.lost = self.lost_text()

    @property
    def layer_artists(self) -> list:
        arts = [self.image, self.overlay, *self._static, *self._marks, self.caption,
                *self.ax.spines.values()]  # fmt: skip
        return sorted(arts, key=lambda a: a.get_zorder())

    def _caption(self, text: str) -> None:
        if text != self.caption.get_text():
            self.caption.set_text(text)
            self.layer_dirty = True

    # --- helpers ------------------------------------------------------------------------------

    def _uv(self, p_ct: ArrayLike) -> Array:
        assert self.slice is not None
        return self.slice.ct_to_pixel(p_ct)[0]

    def _show(self, sl: Slice) -> None:
        """Put ``sl`` (and the structures it cuts) on screen."""
        self.slice = sl
        H, W = sl.shape
        extent = (-0.5, W - 0.5, H - 0.5, -0.5)
        self.image.set_data(sl.image)
        self.image.set_extent(extent)
        u, v = np.meshgrid(np.arange(W), np.arange(H))
        pts = sl.pixel_to_ct(np.column_stack([u.ravel(), v.ravel()]).astype(np.float64))
        self.overlay.set_data(overlay_rgba(pts, (H, W), self._tubes, implant=self._implant))
        self.overlay.set_extent(extent)
        self.ax.set_xlim((W - 0.5, -0.5) if self.flip_u else (-0.5, W - 0.5))
        self.ax.set_ylim((-0.5, H - 0.5) if self.v_up else (H - 0.5, -0.5))
        self._orient(sl)
        self.layer_dirty = True

    def _orient(self, sl: Slice) -> None:
        """Orientation letters on the edges and a scale bar of :data:`SCALE_BAR`."""
        for art in self._marks:
            art.remove()
        R = sl.T_ct_plane[:3, :3]
        right = -R[:, 0] if self.flip_u else R[:, 0]
        up = R[:, 1] if self.v_up else -R[:, 1]
        self._marks = self.edge_letters(right, up)
        H, W = sl.shape
        n = SCALE_BAR / sl.pixel_size  # bar length in pixels
        # bottom right on screen, whatever the flips: 4 % in from the corner
        x1 = -0.5 + 0.04 * W if self.flip_u else W - 0.5 - 0.04 * W
        x0 = x1 + n if self.flip_u else x1 - n
        y = (-0.5 + 0.06 * H) if self.v_up else (H - 0.5 - 0.06 * H)
        dy = 0.035 * H * (1 if self.v_up else -1)
        self._marks += self.ax.plot([x0, x1], [y, y], "-", color=style.ORIENTATION, lw=2.0,
                                    solid_capstyle="butt", zorder=9)  # fmt: skip
        self._marks.append(
            self.ax.text((x0 + x1) / 2, y + dy, f"{SCALE_BAR / MM:.0f} mm", ha="center",
                         va="center", color=style.ORIENTATION, fontsize=6, zorder=9)
        )  # fmt: skip

    def _static_plan(self, state: DisplayState) -> None:
        for art in self._static:
            art.remove()  # type: ignore[attr-defined]
        imp = state.implant
        axis = self._uv(np.stack([imp.point_at(-8 * MM), imp.point_at(imp.drill_depth + 3 * MM)]))
        self._static = self.ax.plot(*axis.T, "--", color=style.PLANNED_AXIS, lw=0.8, zorder=3)
        self._static += self.ax.plot(
            *self._uv(imp.entry), "o", mfc="none", mec=style.IMPLANT, ms=6, zorder=4
        )
        self._static += self.ax.plot(
            *self._uv(imp.drill_end), "x", color=style.IMPLANT, ms=6, mew=1.2, zorder=4
        )

    def _scene_common(self, state: DisplayState) -> bool:
        """Structures of the plan; ``False`` (and the panel blank) without a CT."""
        self.volume = state.volume
        imp = state.implant
        self._tubes = safety_tubes(state.plan, imp)
        self._implant = Cylinder(imp.entry, imp.apex, imp.radius)
        has_ct = state.volume is not None
        self.image.set_visible(has_ct)
        self.overlay.set_visible(has_ct)
        if not has_ct:
            self.slice = None
            for art in self._static:
                art.remove()  # type: ignore[attr-defined]
            self._static = []
            self._caption("no CT")
        return has_ct

    def _draw_tip(self, state: DisplayState) -> None:
        T, current = state.T_ct_tip, state.tracking_ok
        if T is None or self.slice is None:
            for art in (self.drill, self.ahead, self.tip):
                art.set_data([], [])
            self.lost.set_visible(not current)
            return
        o, z = T[:3, 3], T[:3, 2]
        (uv, dist) = self.slice.ct_to_pixel(o)
        back = self._uv(np.stack([o, o - 16 * MM * z]))
        ahead = self._uv(np.stack([o, o + AXIS_AHEAD * z]))
        self.drill.set_data(back[:, 0], back[:, 1])
        self.drill.set_color(style.BIT if current else style.GHOST)
        self.ahead.set_data(ahead[:, 0], ahead[:, 1])
        self.ahead.set_visible(current)
        self.tip.set_data([uv[0]], [uv[1]])
        in_plane = abs(float(dist)) <= self.slab
        if current and in_plane:
            self.tip.set(marker="o", mfc=style.TIP, mec="black")
        elif current:
            self.tip.set(marker="o", mfc=style.TIP_OUT_OF_PLANE, mec="black")
        else:
            self.tip.set(marker="o", mfc="none", mec=style.GHOST)
        self.lost.set_visible(not current)

    def ct_to_pixel(self, p_ct: ArrayLike) -> Array:
        """Buffer pixel of the ct point(s) projected along the normal onto the current slice."""
        if self.slice is None:
            raise InputError(field="slice", value=None, expected="a rendered slice (set a CT)")
        return self.data_to_pixel(self._uv(p_ct))


class OrthoSlice(SlicePanel):
    """Axial, coronal or sagittal slice through the tip (or the entry)."""

    def __init__(
        self,
        ax: Axes,
        kind: str,
        size: float = 40 * MM,
        follow_distance: float = 15 * MM,
        slab: float = 1.0 * MM,
    ) -> None:
        if kind not in ORTHO:
            raise InputError(field="slice kind", value=kind, expected=" / ".join(ORTHO))
        normal, v_up = ORTHO[kind]
        super().__init__(ax, kind, slab, v_up)
        self.kind = kind
        self.normal = np.asarray(normal)
        self.size = float(size)
        self.follow_distance = float(follow_distance)
        self._entry = np.zeros(3)
        self._offset: float | None = None
        self._where = "entry"

    def _resample(self, offset: float) -> None:
        assert self.volume is not None
        centre = self._entry + offset * self.normal
        make = getattr(self.volume, self.kind)
        px = float(np.min(self.volume.spacing))
        self._show(make(centre, width=self.size, height=self.size, pixel_size=px))
        self._offset = offset

    def set_scene(self, state: DisplayState) -> None:
        # the sagittal slice is seen from the implant's side, like the lateral view
        self.flip_u = self.kind == "sagittal" and state.implant.fdi.side == "right"
        self._entry = state.implant.entry.copy()
        self._offset = None
        self._where = "entry"
        if self._scene_common(state):
            self._resample(0.0)
            self._static_plan(state)

    def offset_for(self, state: DisplayState) -> tuple[float | None, bool]:
        """(plane position along the normal [m] from the entry, through the tip?); the
        position is ``None`` to keep the current plane (tracking lost)."""
        T = state.T_ct_tip
        if not state.tracking_ok or T is None:
            return (None if self._offset is not None else 0.0), False
        d = T[:3, 3] - self._entry
        if np.linalg.norm(d) > self.follow_distance:
            return 0.0, False
        return float(d @ self.normal), True

    def update(self, state: DisplayState, verdict: Assessment) -> None:
        if self.volume is not None:
            offset, through_tip = self.offset_for(state)
            px = float(np.min(self.volume.spacing))
            if offset is not None and (
                self._offset is None or abs(offset - self._offset) >= px / 2
            ):
                self._resample(offset)
            if offset is not None:
                self._where = "tip" if through_tip else "entry"
            where = self._where if offset is not None else f"last {self._where} position"
            off = offset_words(self._offset or 0.0, self.normal)
            self._caption(f"through {where}\n{off} of the entry")
        self._draw_tip(state)


class ObliqueSlice(SlicePanel):
    """The oblique slice containing the planned axis (:meth:`CTVolume.along_axis`),
    its horizontal the path x axis turned by ``angle`` [rad] about the planned axis."""

    def __init__(
        self,
        ax: Axes,
        angle: float = 0.0,
        width: float = 24 * MM,
        slab: float = 1.0 * MM,
        name: str = "oblique",
    ) -> None:
        super().__init__(ax, name, slab, v_up=False)
        self.angle = float(angle)
        self.width = float(width)
        title = f"Along the planned axis ({np.degrees(self.angle):.0f}° from path x)"
        ax.set_title(title, color=style.TEXT, fontsize=9, pad=3)
        self.offplane = self.animated(ax.text(0.02, 0.02, "", transform=ax.transAxes, **CAPTION))

    def set_scene(self, state: DisplayState) -> None:
        if not self._scene_common(state):
            return
        imp = state.implant
        assert self.volume is not None
        sl = self.volume.along_axis(
            imp.T_ct_path, self.angle, self.width, 8 * MM, float(imp.drill_depth) + 6 * MM
        )
        self._show(sl)
        self._static_plan(state)

    def update(self, state: DisplayState, verdict: Assessment) -> None:
        T = state.T_ct_tip
        if T is not None and self.slice is not None:
            dist = float(self.slice.ct_to_pixel(T[:3, 3])[1])
            normal = self.slice.T_ct_plane[:3, 2]
            self.offplane.set_text(f"tip {offset_words(dist, normal)}\nof this plane")
        else:
            self.offplane.set_text("")
        self._draw_tip(state)
