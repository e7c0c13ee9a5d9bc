"""Colours and sizes of the navigation display (one place, so tests can find them).

The drill-tip marker (:data:`TIP`) and the digitizer-tip marker (:data:`DTIP`) use
colours reserved for them — nothing else in the display is pure magenta or pure cyan —
so a test can locate a marker in the rendered RGBA buffer by its colour.  Stale poses are
drawn in :data:`GHOST` grey, never in the reserved colours.
"""

from __future__ import annotations

#: Reserved: the tracked drill tip (bullseye dot, views, slices).
TIP = "#ff00ff"
TIP_RGB = (255, 0, 255)
#: Reserved: the tracked digitizer tip.
DTIP = "#00ffff"
DTIP_RGB = (0, 255, 255)
#: The last known pose when tracking is lost (never the reserved colours).
GHOST = "#a0a0a0"
#: Tip projected on a slice it does not lie in (light, not the reserved colour).
TIP_OUT_OF_PLANE = "#f4b6f4"

IMPLANT = "#2fbf2f"
IMPLANT_FILL = (0.18, 0.75, 0.18, 0.22)
PLANNED_AXIS = "#7fff7f"
OTHER_IMPLANT = (0.55, 0.75, 0.55, 0.45)
NERVE = (1.0, 0.84, 0.0, 0.75)
NERVE_MARGIN = (1.0, 0.45, 0.0, 0.30)
ROOT = (0.62, 0.80, 1.0, 0.70)
ROOT_MARGIN = (1.0, 0.45, 0.0, 0.22)
FIDUCIAL = "#ffffff"
BIT = "#3d85c6"
BIT_EDGE = "#0b2f57"
HANDPIECE = (0.80, 0.85, 0.92, 0.55)
HANDPIECE_EDGE = "#2b3a4a"
DRILL_EXTENSION = "#6fa8dc"
DIGITIZER = "#e0e0e0"
DIGITIZER_EDGE = "#202020"
AXIS_AT_APEX = "#2060ff"
LOST_TEXT = "#ff3030"
PANEL_BG = "#111418"
TEXT = "#e8e8e8"
DIM_TEXT = "#8a8a8a"
BONE_CLOUD = "#c8c0b0"
BOX = "#707070"
#: Orientation letters (L/R, A/P, S/I) on the views' edges and the slices' scale bars.
ORIENTATION = "#ffd966"

#: State colours (banner, bullseye rim, depth bar, numbers).
STATE = {
    "on_track": "#1aa31a",
    "off_track": "#ff8000",
    "near_depth": "#e6c300",
    "past_depth": "#d61f1f",
    "tracking_lost": "#5a5a5a",
}
OK_VALUE = "#5ee05e"
BAD_VALUE = "#ff9a30"

#: Bone window of the CT background [HU].
HU_WINDOW = (-300.0, 2500.0)

TIP_MARKER_SIZE = 8.0  #: points
DTIP_MARKER_SIZE = 7.0
