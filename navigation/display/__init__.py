"""The navigation display (paper III.B.2.c, IV, Fig. 11): the four views (top, front,
lateral, 3D), CT slices through the tip and along the planned axis, and guidance read at a
glance (bullseye, depth gauge, numbers, colour states), rendered headless with matplotlib's
Agg canvas.

Modules: :mod:`.scene` (what one frame shows), :mod:`.status` (colour states),
:mod:`.geometry` and :mod:`.projection` (shapes, view directions, CT backgrounds),
:mod:`.overlay` (safety structures with margins), :mod:`.panel` (panel base), :mod:`.views`,
:mod:`.slices`, :mod:`.guidance_view` (the panels), :mod:`.render` (the dashboard) and
:mod:`.writer` (PNG frames and video).
"""

from navigation.display.geometry import InstrumentModel
from navigation.display.render import Dashboard, DashboardConfig, encode_png
from navigation.display.scene import DisplayState
from navigation.display.status import Assessment, NavState, Thresholds, assess
from navigation.display.writer import FrameWriter, SessionRender, WrittenFrames, render_session

__all__ = [
    "Assessment",
    "Dashboard",
    "DashboardConfig",
    "DisplayState",
    "FrameWriter",
    "InstrumentModel",
    "NavState",
    "SessionRender",
    "Thresholds",
    "WrittenFrames",
    "assess",
    "encode_png",
    "render_session",
]
