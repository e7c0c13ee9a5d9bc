"""The base of every display panel: one matplotlib ``Axes``, static artists drawn once and
animated artists redrawn per frame (blitting), and the mapping from data to buffer pixels.

A panel is built once.  :meth:`Panel.set_scene` (re)builds what depends only on the plan
and the CT (backgrounds, planned implant, safety structures); :meth:`Panel.update` moves the
per-frame artists (drill, tip, numbers) with ``set_data`` / ``set_xy`` / ``set_text`` /
``set_color``.  Artists made with :meth:`Panel.animated` are skipped by the static draw
and drawn every frame by :class:`navigation.display.render.Dashboard`; artists in
:attr:`Panel.layer_artists` belong to the background but are redrawn into it when the
panel sets :attr:`Panel.layer_dirty` (a CT slice that moved with the tip).

Pixel coordinates are those of the rendered RGBA buffer (``canvas.buffer_rgba()``): column
to the right, row down, origin at the top-left corner of the figure, continuous (the
centre of pixel ``(c, r)`` is ``(c + 0.5, r + 0.5)``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, TypeVar

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from numpy.typing import ArrayLike

from navigation.display import style
from navigation.display.orientation import EdgeLetters
from planning.errors import InputError
from planning.se3 import Array

if TYPE_CHECKING:  # pragma: no cover
    from navigation.display.scene import DisplayState
    from navigation.display.status import Assessment

A = TypeVar("A", bound=Artist)


class Panel(ABC):
    """One axes of the dashboard."""

    #: Short name used by :meth:`Dashboard.panel` ("top", "axial", "bullseye"...).
    name: str = "panel"

    def __init__(self, ax: Axes) -> None:
        self.ax = ax
        self._animated: list[Artist] = []
        #: Set when the panel's layer (see :attr:`layer_artists`) must be redrawn into the
        #: dashboard's background before the next frame.
        self.layer_dirty = False

    def animated(self, artist: A) -> A:
        """Register ``artist`` as per-frame (drawn after the static background)."""
        artist.set_animated(True)
        self._animated.append(artist)
        return artist

    def lost_text(self, three_d: bool = False) -> Artist:
        """The per-frame "TRACKING LOST" label at the top of the panel (hidden by default)."""
        make = self.ax.text2D if three_d else self.ax.text  # type: ignore[attr-defined]
        text = make(
            0.5,
            0.93,
            "TRACKING LOST",
            transform=self.ax.transAxes,
            ha="center",
            va="top",
            color=style.LOST_TEXT,
            fontsize=11,
            fontweight="bold",
            zorder=20,
            bbox={"facecolor": "black", "alpha": 0.6, "edgecolor": "none"},
        )
        text.set_visible(False)
        return self.animated(text)

    def edge_letters(self, right: ArrayLike, up: ArrayLike) -> list[Artist]:
        """The anatomical letters on the panel's four edges, for a panel that shows the ct
        direction ``right`` to the screen's right and ``up`` upward (static artists; the
        caller keeps them to remove them)."""
        e = EdgeLetters.of(right, up)
        kw = {"transform": self.ax.transAxes, "color": style.ORIENTATION, "fontsize": 7,
              "fontweight": "bold", "zorder": 9}  # fmt: skip
        return [
            self.ax.text(0.985, 0.5, e.right, ha="right", va="center", **kw),
            self.ax.text(0.015, 0.5, e.left, ha="left", va="center", **kw),
            self.ax.text(0.5, 0.985, e.top, ha="center", va="top", **kw),
            self.ax.text(0.5, 0.015, e.bottom, ha="center", va="bottom", **kw),
        ]

    @property
    def animated_artists(self) -> list[Artist]:
        return list(self._animated)

    @property
    def layer_artists(self) -> list[Artist]:
        """Artists that change now and then (a resampled CT slice): part of the background,
        redrawn into it (in z-order) only when :attr:`layer_dirty` is set.  They must cover
        everything they overdraw (e.g. an image filling the axes)."""
        return []

    @abstractmethod
    def set_scene(self, state: DisplayState) -> None:
        """Rebuild the static content for ``state``'s plan, implant and volume."""

    @abstractmethod
    def update(self, state: DisplayState, verdict: Assessment) -> None:
        """Move the per-frame artists to ``state``."""

    # --- pixels ------------------------------------------------------------------------------

    def ct_to_pixel(self, p_ct: ArrayLike) -> Array:
        """Buffer pixel (column, row) where the ct point(s) ``p_ct`` [m] are drawn (valid
        after the dashboard has been rendered once: axes positions settle at the first draw)."""
        raise InputError(
            field="panel", value=self.name, expected="a view or slice panel (ct_to_pixel)"
        )

    def data_to_pixel(self, xy: ArrayLike) -> Array:
        """Buffer pixel coordinates (column, row) of data points (shape (2,) or (N, 2))."""
        xy = np.asarray(xy, dtype=np.float64)
        disp = self.ax.transData.transform(xy.reshape(-1, 2))
        height = self.ax.figure.bbox.height
        out = np.column_stack([disp[:, 0], height - disp[:, 1]])
        return out.reshape(xy.shape)

    def bbox_pixels(self) -> tuple[int, int, int, int]:
        """(col0, row0, col1, row1) of the axes in the buffer (row0 < row1)."""
        bb = self.ax.bbox
        height = self.ax.figure.bbox.height
        return (
            int(np.floor(bb.x0)),
            int(np.floor(height - bb.y1)),
            int(np.ceil(bb.x1)),
            int(np.ceil(height - bb.y0)),
        )
