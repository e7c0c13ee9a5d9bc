"""The guidance banner and depth zone, with hysteresis so they do not flicker (the live
station and the offline display both use them).

A threshold test on noisy figures flips every frame when the drill hovers at the limit
(issue 15: "the banner flickers between ON TRACK and OFF TRACK frame by frame").  The
:class:`Banner` therefore uses two thresholds per figure and a dwell time:

* it *enters* ON TRACK only when ``lateral ≤ enter_lateral`` **and** ``angle ≤ enter_angle``;
* it *leaves* ON TRACK only when ``lateral > exit_lateral`` **or** ``angle > exit_angle``
  (the exit thresholds are larger: a band in which the state is kept);
* either change is applied only after the new condition has held for ``dwell`` seconds
  without interruption.

Losing valid guidance is a safety matter and is shown at once (TRACKING LOST, no dwell);
when guidance comes back the banner resumes from its last track state, so a single lost
frame does not reset the hysteresis.

:class:`DepthZone` classifies the depth the same way (approach → near → target → past) with
a band of ``depth_band`` on each boundary.  SI units: metres, radians, seconds.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from planning.errors import InputError

MM = 1e-3


class TrackState(str, enum.Enum):
    """What the banner says."""

    ON_TRACK = "on_track"
    OFF_TRACK = "off_track"
    TRACKING_LOST = "tracking_lost"

    @property
    def text(self) -> str:
        """The banner text (``ON TRACK``...)."""
        return self.value.replace("_", " ").upper()


class Zone(str, enum.Enum):
    """Where the tip is along the approach: far above the stop, near it, in the target
    zone (the last ``target_zone`` before the planned depth) or past the planned depth."""

    APPROACH = "approach"
    NEAR = "near"
    TARGET = "target"
    PAST = "past"


@dataclass(frozen=True)
class BannerConfig:
    """Thresholds [m], [rad] and dwell [s] of the banner and the depth zone.

    Attributes:
        enter_lateral: lateral offset at or below which ON TRACK may be entered.
        exit_lateral: lateral offset above which ON TRACK is left (≥ ``enter_lateral``).
        enter_angle: angle at or below which ON TRACK may be entered.
        exit_angle: angle above which ON TRACK is left (≥ ``enter_angle``).
        dwell: how long a new track state must hold before it is shown.
        near: remaining depth at or below which the zone is NEAR.
        target_zone: remaining depth at or below which the zone is TARGET.
        depth_band: hysteresis band on each depth-zone boundary.
    """

    enter_lateral: float = 0.5 * MM
    exit_lateral: float = 0.8 * MM
    enter_angle: float = math.radians(2.0)
    exit_angle: float = math.radians(3.0)
    dwell: float = 0.15
    near: float = 3.0 * MM
    target_zone: float = 0.5 * MM
    depth_band: float = 0.1 * MM

    def __post_init__(self) -> None:
        for name in ("enter_lateral", "exit_lateral", "enter_angle", "exit_angle", "dwell",
                     "near", "target_zone", "depth_band"):  # fmt: skip
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(field=name, value=v, expected="a finite value ≥ 0 (SI units)")
        if self.exit_lateral < self.enter_lateral or self.exit_angle < self.enter_angle:
            raise InputError(
                field="exit_lateral/exit_angle",
                value=(self.exit_lateral, self.exit_angle),
                expected="exit thresholds ≥ the enter thresholds",
            )
        if not self.near > self.target_zone + self.depth_band:
            raise InputError(field="near", value=self.near, expected="> target_zone + depth_band")


class Banner:
    """The ON TRACK / OFF TRACK / TRACKING LOST state with hysteresis (module docstring)."""

    def __init__(
        self, config: BannerConfig | None = None, initial: TrackState = TrackState.OFF_TRACK
    ) -> None:
        """``initial``: the track state assumed before the first valid frame (ON_TRACK or
        OFF_TRACK; a display that starts mid-sequence believes its first frame)."""
        if initial is TrackState.TRACKING_LOST or not isinstance(initial, TrackState):
            raise InputError(field="initial", value=initial, expected="ON_TRACK or OFF_TRACK")
        self.config = config or BannerConfig()
        self._track = initial  # last state while guidance was valid
        self._candidate: TrackState | None = None
        self._since: float | None = None
        self.state = TrackState.TRACKING_LOST

    def update(
        self, t: float, valid: bool, lateral: float | None, angle: float | None
    ) -> TrackState:
        """The banner at time ``t`` [s] for this frame's guidance (``lateral`` [m], ``angle``
        [rad]; ignored when not ``valid``)."""
        if not math.isfinite(t):
            raise InputError(field="t", value=t, expected="a finite time [s]")
        if not valid or lateral is None or angle is None:
            self._candidate, self._since = None, None
            self.state = TrackState.TRACKING_LOST
            return self.state
        c = self.config
        if self._track is TrackState.ON_TRACK:
            want = (
                TrackState.OFF_TRACK
                if lateral > c.exit_lateral or angle > c.exit_angle
                else TrackState.ON_TRACK
            )
        else:
            want = (
                TrackState.ON_TRACK
                if lateral <= c.enter_lateral and angle <= c.enter_angle
                else TrackState.OFF_TRACK
            )
        if want is self._track:
            self._candidate, self._since = None, None
        elif want is not self._candidate or self._since is None or t < self._since:
            self._candidate, self._since = want, t
        if self._candidate is not None and self._since is not None and t - self._since >= c.dwell:
            self._track, self._candidate, self._since = self._candidate, None, None
        self.state = self._track
        return self.state


class DepthZone:
    """The depth zone with a hysteresis band on each boundary (module docstring)."""

    ORDER = (Zone.APPROACH, Zone.NEAR, Zone.TARGET, Zone.PAST)

    def __init__(self, config: BannerConfig | None = None) -> None:
        self.config = config or BannerConfig()
        self.zone: Zone | None = None

    def _raw(self, remaining: float, shift: float) -> Zone:
        c = self.config
        if remaining < 0.0 - shift:
            return Zone.PAST
        if remaining <= c.target_zone - shift:
            return Zone.TARGET
        if remaining <= c.near - shift:
            return Zone.NEAR
        return Zone.APPROACH

    def update(self, remaining: float | None) -> Zone | None:
        """The zone for ``remaining`` [m] (``None``: unknown, the zone is kept)."""
        if remaining is None:
            return self.zone
        if not math.isfinite(remaining):
            raise InputError(field="remaining", value=remaining, expected="a finite depth [m]")
        if self.zone is None:
            self.zone = self._raw(remaining, 0.0)
            return self.zone
        band = self.config.depth_band
        deeper = self._raw(remaining, band)  # going deeper: cross a boundary by `band`
        shallower = self._raw(remaining, -band)  # going back up: cross it by `band` too
        cur = self.ORDER.index(self.zone)
        if self.ORDER.index(deeper) > cur:
            self.zone = deeper
        elif self.ORDER.index(shallower) < cur:
            self.zone = shallower
        return self.zone


__all__ = ["Banner", "BannerConfig", "DepthZone", "TrackState", "Zone"]
