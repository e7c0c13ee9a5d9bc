"""Colour states of the navigation display: on track / off track / near or past depth /
tracking lost (paper III.B.2.c: "depth and orientation of the dentist's tool related to
patient image information", shown so it is read at a glance).

From the guidance figures of :func:`navigation.guidance.guide.figures` (tip in the planned path
frame [m], [rad]) and whether the poses are current, :func:`assess` gives one
:class:`NavState` with priority

    tracking lost  >  past depth  >  near depth  >  off track  >  on track

and the per-figure verdicts the numbers are coloured by.  Thresholds are configurable
(:class:`Thresholds`, SI units): on track when lateral ≤ 0.5 mm and angle ≤ 2°; near depth
when remaining ≤ 1 mm; past depth when remaining < 0 (minus an optional tolerance).

:class:`StatusFilter` adds the live station's hysteresis (:mod:`navigation.guidance.banner`:
enter/exit thresholds, a dwell, and a band on the depth boundaries) to a sequence of frames,
so the banner of a rendered sequence does not flicker between ON TRACK and OFF TRACK; a frame
that does not follow the previous one in time starts afresh.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

from navigation.display import style
from navigation.guidance.banner import Banner, BannerConfig, DepthZone, TrackState, Zone
from navigation.guidance.guide import Figures
from planning.errors import InputError

MM = 1e-3


class NavState(str, enum.Enum):
    """What the display says, one word for the whole frame."""

    ON_TRACK = "on_track"
    OFF_TRACK = "off_track"
    NEAR_DEPTH = "near_depth"
    PAST_DEPTH = "past_depth"
    TRACKING_LOST = "tracking_lost"

    @property
    def colour(self) -> str:
        return style.STATE[self.value]

    @property
    def banner(self) -> str:
        return self.value.replace("_", " ").upper()


class DepthState(str, enum.Enum):
    OK = "ok"
    NEAR = "near"
    PAST = "past"


@dataclass(frozen=True)
class Thresholds:
    """Limits of the colour states [m], [rad].

    Attributes
    ----------
    lateral: on track when the tip is at most this far from the planned axis.
    angle: on track when the drill axis is within this angle of the planned axis.
    near_depth: near depth when the remaining depth is at most this.
    past_depth: past depth when the remaining depth is below ``−past_depth``.
    """

    lateral: float = 0.5 * MM
    angle: float = math.radians(2.0)
    near_depth: float = 1.0 * MM
    past_depth: float = 0.0

    def __post_init__(self) -> None:
        for name, hi, unit in (
            ("lateral", 20 * MM, "m"),
            ("angle", math.radians(45.0), "rad"),
            ("near_depth", 20 * MM, "m"),
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= hi):
                raise InputError(
                    field=f"thresholds.{name}", value=v, expected=f"0 < value ≤ {hi:g} {unit}"
                )
        v = self.past_depth
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 5 * MM):
            raise InputError(field="thresholds.past_depth", value=v, expected="0 – 0.005 m")


class Assessment(NamedTuple):
    """The verdict for one frame.

    ``state`` is the overall colour state; ``lateral_ok``/``angle_ok`` and ``depth``
    colour the individual numbers (``None`` without figures); ``reason`` says why tracking
    is lost (``None`` when it is not).
    """

    state: NavState
    lateral_ok: bool | None
    angle_ok: bool | None
    depth: DepthState | None
    reason: str | None

    @property
    def banner(self) -> str:
        if self.state is NavState.TRACKING_LOST and self.reason:
            return f"TRACKING LOST — {self.reason}"
        return self.state.banner


def assess(
    figures: Figures | None, lost_reason: str | None, thresholds: Thresholds = Thresholds()
) -> Assessment:
    """Classify one frame: ``figures`` (``None`` without a pose) and ``lost_reason``
    (``None`` when the poses are current; any text otherwise, e.g. ``"stale poses"``)."""
    if figures is not None and not isinstance(figures, Figures):
        raise InputError(
            field="figures", value=type(figures).__name__, expected="guidance Figures or None"
        )
    if figures is None:
        return Assessment(NavState.TRACKING_LOST, None, None, None, lost_reason or "no pose")
    lateral_ok = figures.lateral <= thresholds.lateral
    angle_ok = figures.angle <= thresholds.angle
    if figures.remaining < -thresholds.past_depth:
        depth = DepthState.PAST
    elif figures.remaining <= thresholds.near_depth:
        depth = DepthState.NEAR
    else:
        depth = DepthState.OK
    if lost_reason is not None:
        state = NavState.TRACKING_LOST
    elif depth is DepthState.PAST:
        state = NavState.PAST_DEPTH
    elif depth is DepthState.NEAR:
        state = NavState.NEAR_DEPTH
    elif not (lateral_ok and angle_ok):
        state = NavState.OFF_TRACK
    else:
        state = NavState.ON_TRACK
    return Assessment(state, lateral_ok, angle_ok, depth, lost_reason)


@dataclass(frozen=True)
class Hysteresis:
    """The bands and dwell of :class:`StatusFilter` [m], [rad], [s].

    Attributes
    ----------
    lateral_band: ON TRACK is left only when the lateral offset exceeds the threshold by this.
    angle_band: likewise for the angle.
    depth_band: a depth-state boundary is crossed only by this much.
    dwell: a new track state must hold this long before it is shown.
    max_gap: a frame further than this after the previous one (or not after it) starts
        afresh.
    """

    lateral_band: float = 0.3 * MM
    angle_band: float = math.radians(1.0)
    depth_band: float = 0.1 * MM
    dwell: float = 0.15
    max_gap: float = 0.5

    def __post_init__(self) -> None:
        for name in ("lateral_band", "angle_band", "depth_band", "dwell", "max_gap"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(field=f"hysteresis.{name}", value=v, expected="finite and ≥ 0")

    def banner_config(self, thresholds: Thresholds) -> BannerConfig:
        """The station's banner configuration for the display's ``thresholds``."""
        return BannerConfig(
            enter_lateral=thresholds.lateral,
            exit_lateral=thresholds.lateral + self.lateral_band,
            enter_angle=thresholds.angle,
            exit_angle=thresholds.angle + self.angle_band,
            dwell=self.dwell,
            near=max(thresholds.near_depth, 2 * self.depth_band + 1e-9),
            target_zone=0.0,
            depth_band=self.depth_band,
        )


_DEPTH_OF_ZONE = {
    Zone.APPROACH: DepthState.OK,
    Zone.NEAR: DepthState.NEAR,
    Zone.TARGET: DepthState.NEAR,
    Zone.PAST: DepthState.PAST,
}


class StatusFilter:
    """:func:`assess` with hysteresis over a sequence of frames (module docstring).

    The per-number colours (``lateral_ok``, ``angle_ok``) stay those of the frame; the
    overall state and the depth state are held by the bands and the dwell.  Losing tracking
    is shown at once, and the track state resumes from where it was when tracking returns.
    """

    def __init__(self, thresholds: Thresholds = Thresholds(), hysteresis: Hysteresis | None = None):
        self.thresholds = thresholds
        self.hysteresis = hysteresis or Hysteresis()
        self._config = self.hysteresis.banner_config(thresholds)
        self._banner = Banner(self._config)
        self._zone = DepthZone(self._config)
        self._t: float | None = None

    def reset(self, initial: TrackState = TrackState.OFF_TRACK) -> None:
        """Forget the history: the next frame is assessed on its own."""
        self._banner = Banner(self._config, initial)
        self._zone = DepthZone(self._config)
        self._t = None

    def update(self, figures: Figures | None, lost_reason: str | None, t: float) -> Assessment:
        """The verdict of the frame at time ``t`` [s]."""
        if not math.isfinite(t):
            raise InputError(field="t", value=t, expected="a finite time [s]")
        raw = assess(figures, lost_reason, self.thresholds)
        if self._t is None or not 0.0 < t - self._t <= self.hysteresis.max_gap:
            on = bool(raw.lateral_ok and raw.angle_ok)  # a fresh start believes the frame
            self.reset(TrackState.ON_TRACK if on else TrackState.OFF_TRACK)
        self._t = t
        valid = figures is not None and lost_reason is None
        track = self._banner.update(
            t,
            valid,
            None if figures is None else figures.lateral,
            None if figures is None else figures.angle,
        )
        if not valid or figures is None:
            return raw
        zone = self._zone.update(figures.remaining + self.thresholds.past_depth)
        depth = _DEPTH_OF_ZONE[zone] if zone is not None else raw.depth
        if depth is DepthState.PAST:
            state = NavState.PAST_DEPTH
        elif depth is DepthState.NEAR:
            state = NavState.NEAR_DEPTH
        elif track is TrackState.ON_TRACK:
            state = NavState.ON_TRACK
        else:
            state = NavState.OFF_TRACK
        return Assessment(state, raw.lateral_ok, raw.angle_ok, depth, None)
