"""One frame of the station: marker poses → guidance → banner, depth zone, marker status.

:class:`StationState` is the station's per-frame logic, free of any server or page: it
takes a :class:`~navigation.tracking.pose_source.PoseFrame` (from the tracker, a replay...)
and gives a :class:`~navigation.station.schema.FrameState` (SI units).  It keeps, per marker,
the time it was last seen with a pose, so a marker that is lost shows how long ago it was
seen and is flagged *stale* once that exceeds the guidance's ``max_age``.  It also measures
the loop rate (:class:`RateMeter`, frames per second of wall-clock time over a window).

The guidance is a :class:`~navigation.guidance.guide.Guide` (eq. 1 on the raw poses) or a
:class:`~navigation.guidance.navigator.Navigator` (filtered poses and the tip's per-frame
uncertainty, which the frame carries as :class:`~navigation.station.schema.TipBounds`:
the 95 % bounds the page shows as ± and as the lateral ellipse on the target view).
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Mapping

import numpy as np

from navigation.guidance.banner import Banner, BannerConfig, DepthZone
from navigation.guidance.guide import DEFAULT_MAX_AGE, Guide
from navigation.guidance.navigator import Navigator
from navigation.guidance.uncertainty import CHI2_95, TipUncertainty
from navigation.markers.pose import MarkerPose
from navigation.station.schema import FrameState, MarkerView, TipBounds
from navigation.tracking.pose_source import PoseFrame
from planning.errors import InputError


class RateMeter:
    """Events per second over the last ``window`` seconds of a monotonic clock."""

    def __init__(self, window: float = 1.0) -> None:
        if not (math.isfinite(window) and window > 0):
            raise InputError(field="window", value=window, expected="> 0 s")
        self.window = float(window)
        self._times: collections.deque[float] = collections.deque()

    def tick(self, now: float | None = None) -> float | None:
        """Count one event at ``now`` [s] (default ``time.monotonic()``); returns the rate
        [Hz], ``None`` until two events are in the window."""
        now = time.monotonic() if now is None else now
        q = self._times
        q.append(now)
        while q and now - q[0] > self.window:
            q.popleft()
        if len(q) < 2 or q[-1] <= q[0]:
            return None
        return (len(q) - 1) / (q[-1] - q[0])


def tip_bounds(u: TipUncertainty) -> TipBounds:
    """The 95 % bounds the page shows from a tip's predicted uncertainty (``path`` frame):
    the lateral ellipse of the (x, y) covariance at χ²₂, the depth at χ²₁."""
    lam, vec = np.linalg.eigh(np.asarray(u.cov, dtype=float)[:2, :2])
    k = math.sqrt(CHI2_95[2])
    major, minor = (k * math.sqrt(max(float(x), 0.0)) for x in (lam[1], lam[0]))
    angle = math.atan2(float(vec[1, 1]), float(vec[0, 1]))
    angle = (angle + math.pi / 2) % math.pi - math.pi / 2  # an axis: ±90°
    return TipBounds(u.lateral_95, u.depth_95, u.rms, (major, minor), angle)


class StationState:
    """Per-frame processing of the station (module docstring).

    Args:
        roles: role (``tool``, ``patient``, optionally ``digitizer``) → marker name.
        guide: the guidance of eq. 1 (a :class:`Guide`, or a :class:`Navigator` for filtered
            poses and the per-frame uncertainty), or ``None`` (markers only: no
            plan/registration).
        banner: thresholds of the banner and depth zone.
        max_age: a marker not seen for longer than this [s] is stale (default: the
            guide's, else 50 ms).
    """

    def __init__(
        self,
        roles: Mapping[str, str],
        guide: Guide | Navigator | None = None,
        banner: BannerConfig | None = None,
        max_age: float | None = None,
    ) -> None:
        for role in ("tool", "patient"):
            if role not in roles:
                raise InputError(field="roles", value=dict(roles), expected=f"a {role!r} role")
        if guide is not None and not isinstance(guide, Guide | Navigator):
            raise InputError(
                field="guide", value=type(guide).__name__, expected="a Guide or a Navigator"
            )
        self.roles = dict(roles)
        self.navigator = guide if isinstance(guide, Navigator) else None
        self.guide: Guide | None = guide.guide if isinstance(guide, Navigator) else guide
        self.banner_config = banner or BannerConfig()
        self.max_age = float(
            max_age
            if max_age is not None
            else (self.guide.max_age if self.guide else DEFAULT_MAX_AGE)
        )
        self.banner = Banner(self.banner_config)
        self.zone = DepthZone(self.banner_config)
        self.rate = RateMeter()
        self.seq = 0
        self._last_seen: dict[str, float] = {}

    def _markers(self, poses: Mapping[str, MarkerPose], now: float) -> tuple[MarkerView, ...]:
        out = []
        for role, name in self.roles.items():
            mp = poses.get(name)
            status = mp.status.value if mp is not None else "missing"
            if mp is not None and mp.has_pose:
                self._last_seen[name] = float(mp.timestamp)
            seen = self._last_seen.get(name)
            age = None if seen is None else max(0.0, now - seen)
            out.append(MarkerView(role, name, status, age, age is None or age > self.max_age))
        return tuple(out)

    def process(
        self,
        pf: PoseFrame,
        step: str | None = None,
        now: float | None = None,
        robot: Mapping[str, object] | None = None,
    ) -> FrameState:
        """The station's state for one pose frame; ``now`` [s, source clock] defaults to
        the frame's timestamp; ``step`` is the procedure step to show; ``robot`` the robot's
        status (:meth:`~navigation.station.control.RobotStatus.to_dict`) in robot mode."""
        if not isinstance(pf, PoseFrame):
            raise InputError(field="frame", value=type(pf).__name__, expected="a PoseFrame")
        t = float(pf.timestamp if now is None else now)
        markers = self._markers(pf.poses, t)
        loop_hz = self.rate.tick()
        status, valid = "no_plan", False
        fig = T = None
        age = bounds = None
        if self.guide is not None:
            patient = pf.poses.get(self.roles["patient"]) or MarkerPose.missing(
                self.roles["patient"]
            )
            tool = pf.poses.get(self.roles["tool"]) or MarkerPose.missing(self.roles["tool"])
            if self.navigator is not None:
                nf = self.navigator.update(patient, tool, t)
                g = nf.guidance
                bounds = None if nf.uncertainty is None else tip_bounds(nf.uncertainty)
            else:
                g = self.guide.update(patient, tool, t)
            status, valid, fig, T, age = g.status.value, g.valid, g.figures, g.T_path_tip, g.age
        banner = self.banner.update(
            t, valid, None if fig is None else fig.lateral, None if fig is None else fig.angle
        )
        zone = self.zone.update(fig.remaining if fig is not None and valid else None)
        tip_path = apex_xy = tip_ct = axis_ct = None
        if T is not None and self.guide is not None:
            tip_path = T[:3, 3].copy()
            axis = T[:3, 2]
            if axis[2] > 1e-9:
                s = (self.guide.planned_depth - tip_path[2]) / axis[2]
                apex_xy = (tip_path + s * axis)[:2]
            T_ct_tip = self.guide.chain.T_ct_path @ T
            tip_ct, axis_ct = T_ct_tip[:3, 3].copy(), T_ct_tip[:3, 2].copy()
        fs = FrameState(
            seq=self.seq,
            t=t,
            loop_hz=loop_hz,
            step=step,
            status=status,
            valid=valid,
            lateral=None if fig is None else fig.lateral,
            angle=None if fig is None else fig.angle,
            depth=None if fig is None else fig.depth,
            remaining=None if fig is None else fig.remaining,
            age=age,
            tip_path=tip_path,
            apex_xy=apex_xy,
            tip_ct=tip_ct,
            axis_ct=axis_ct,
            banner=banner,
            zone=zone,
            markers=markers,
            uncertainty=bounds,
            robot=robot,
        )
        self.seq += 1
        return fs


__all__ = ["RateMeter", "StationState", "tip_bounds"]
