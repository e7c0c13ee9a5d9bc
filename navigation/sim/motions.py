"""Simulated operator motions for the procedure (paper IV, steps 3–10): how a hand holds,
brings in, pivots, spins and rests the tracked instruments in front of the camera.

Everything is pure geometry in the camera frame ``cam`` [m], [rad], [s] and seeded; the
images are rendered from these poses by :class:`navigation.sim.world.SimWorld` and the poses
the procedure uses come back through the tracker, never from here.

* :func:`facing_pose` — an instrument held with its tip at a point and its marker facing
  the camera (the LED normal along the line of sight), rolled so that the instrument points
  along a wanted direction as well as its design allows;
* :class:`Tremor` — physiological tremor (a sum of sinusoids at 8–12 Hz, ≈ 0.1 mm) plus a
  slow drift (≈ 0.3 Hz), as a translation and a small rotation of the hand;
* :class:`BringIn` — the instrument enters the field turned away (LEDs outside their
  emission cone, so not seen) and turns toward the camera: what the recognition steps see;
* :class:`PivotMotion` — pivoting about a divot with the tip fixed (paper eq. 3): a cone
  sweep of ``spread`` [rad] about the neutral shaft with a little roll, optionally with the
  tip slipping out of the divot for a while (a fault the robust solver must reject);
* :class:`SleeveSpin` — the drill bit in a calibration sleeve, the handpiece spun about it:
  all rotations share the drill axis, which the axis calibration recovers;
* :func:`emission_angles` — the angle between each LED's normal and the direction to each
  camera, to check a motion stays inside the LED emission cone;
* :func:`image_margin` — how far inside both images a set of points projects [px], to keep
  an instrument inside the stereo overlap;
* :func:`placement_score` — the worst of margin, separation from other markers and emission
  angle over a set of poses: what an operator instinctively keeps in view;
* :func:`best_hold` — how the operator holds an instrument for a task: the facing pose,
  among candidate tip positions and rolls, whose motion scores best.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.geometry import MarkerGeometry
from navigation.vision.camera import StereoRig
from planning import se3
from planning.errors import InputError
from planning.se3 import Array


def _unit(v: ArrayLike, name: str) -> Array:
    v = se3.as_array(v, (3,), name)
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise InputError(field=name, value=v, expected="a non-zero vector")
    return v / n


def _align(a: Array, b: Array) -> Array:
    """Smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    axis = np.cross(a, b)
    s, c = float(np.linalg.norm(axis)), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, (1.0, 0.0, 0.0) if abs(a[0]) < 0.9 else (0.0, 1.0, 0.0))
        return se3.from_rotvec(perp / np.linalg.norm(perp) * math.pi)[:3, :3]
    return se3.from_rotvec(axis / s * math.atan2(s, c))[:3, :3]


def facing_pose(
    tip_cam: ArrayLike,
    b_tip: ArrayLike,
    point_dir: ArrayLike,
    normal: ArrayLike = (0.0, 0.0, 1.0),
    viewpoint: ArrayLike = (0.06, 0.0, 0.0),
) -> Array:
    """``T_cam_marker`` with the tip (``b_tip`` [m], marker frame) at ``tip_cam`` [m], the
    marker normal pointing at ``viewpoint`` (default: midway between the two cameras of a
    120 mm rig) and the roll about that line chosen so that the marker→tip vector points as
    much as possible along ``point_dir`` (e.g. the planned drilling direction)."""
    tip = se3.as_array(tip_cam, (3,), "tip_cam")
    b = se3.as_array(b_tip, (3,), "b_tip")
    n = _unit(normal, "normal")
    want = _unit(point_dir, "point_dir")
    eye = se3.as_array(viewpoint, (3,), "viewpoint")
    centre = tip.copy()
    R = np.eye(3)
    for _ in range(6):  # the marker position depends on R: a few fixed-point passes
        line = _unit(eye - centre, "line of sight")
        R0 = _align(n, line)
        # roll φ about the line of sight: maximise (Rot(line, φ) R0 b) · want
        v = R0 @ b
        v_par = np.dot(v, line) * line
        v_perp = v - v_par
        w_perp = want - np.dot(want, line) * line
        if np.linalg.norm(v_perp) > 1e-9 and np.linalg.norm(w_perp) > 1e-9:
            a, c = v_perp / np.linalg.norm(v_perp), w_perp / np.linalg.norm(w_perp)
            phi = math.atan2(float(np.dot(np.cross(a, c), line)), float(np.dot(a, c)))
        else:
            phi = 0.0
        R = se3.from_rotvec(line * phi)[:3, :3] @ R0
        centre = tip - R @ b
    return se3.make_transform(R, tip - R @ b)


def about_tip(T_cam_marker: Array, b_tip: Array, R_delta: Array, shift: ArrayLike = 0.0) -> Array:
    """The pose after rotating by ``R_delta`` (cam frame) about the tip and translating the
    tip by ``shift`` [m]."""
    tip = T_cam_marker[:3, :3] @ b_tip + T_cam_marker[:3, 3]
    R = R_delta @ T_cam_marker[:3, :3]
    return se3.make_transform(R, tip + np.asarray(shift, float) - R @ b_tip)


@dataclass(frozen=True)
class Tremor:
    """Hand tremor and drift, seeded.

    ``amplitude`` [m]: RMS of the tremor translation (three sinusoids per axis at 8–12 Hz);
    ``angle`` [rad]: RMS of the tremor rotation; ``drift`` [m] and ``drift_hz`` [Hz]: a slow
    wander of the hand.  :meth:`offset` gives ``(translation (3,), rotation vector (3,))``.
    """

    amplitude: float = 0.1e-3
    angle: float = math.radians(0.1)
    drift: float = 0.1e-3
    drift_hz: float = 0.3
    seed: int = 0
    _phase: Array = field(init=False, repr=False, compare=False)
    _freq: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("amplitude", "angle", "drift", "drift_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(field=f"Tremor.{name}", value=v, expected="a finite value ≥ 0")
        rng = np.random.default_rng(self.seed)
        # [translation / rotation / drift, component, axis]
        object.__setattr__(self, "_phase", rng.uniform(0, 2 * math.pi, (3, 3, 3)))
        object.__setattr__(self, "_freq", rng.uniform(8.0, 12.0, (3, 3, 3)))

    def _wave(self, t: float, k: int) -> Array:
        """Three tremor sinusoids per axis, scaled to unit RMS per axis."""
        s = np.sin(2 * math.pi * self._freq[k] * t + self._phase[k])  # (3, 3)
        return s.sum(axis=0) * math.sqrt(2.0 / 3.0)

    def offset(self, t: float) -> tuple[Array, Array]:
        """``(translation [m], rotation vector [rad])`` of the hand at time ``t`` [s]; the
        tremor's 3-D RMS is ``amplitude`` / ``angle``, the drift's ``drift``."""
        w = 2 * math.pi * self.drift_hz * t * np.array([1.0, 0.83, 0.71])
        slow = np.sin(w + self._phase[2, 0]) * math.sqrt(2.0 / 3.0)
        return (
            self._wave(t, 0) * self.amplitude / math.sqrt(3.0) + slow * self.drift,
            self._wave(t, 1) * self.angle / math.sqrt(3.0),
        )

    def apply(
        self, T_cam_marker: Array, b_tip: Array, t: float, pivot_fixed: bool = False
    ) -> Array:
        """``T_cam_marker`` shaken by the hand at ``t``; with ``pivot_fixed`` the tip stays put
        (the tremor only rotates the instrument about it, as when resting in a divot)."""
        shift, rotvec = self.offset(t)
        return about_tip(
            T_cam_marker, b_tip, se3.from_rotvec(rotvec)[:3, :3], 0.0 if pivot_fixed else shift
        )


def _smooth(x: float) -> float:
    """Smoothstep on [0, 1]."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class BringIn:
    """The instrument brought into view: from ``start_angle`` [rad] turned away about an axis
    ⊥ the line of sight, and ``start_offset`` [m] aside, to its working pose over
    ``duration`` [s]; then held with tremor."""

    duration: float = 0.5
    start_angle: float = math.radians(100.0)
    start_offset: tuple[float, float, float] = (0.04, 0.03, 0.0)
    tremor: Tremor = field(default_factory=Tremor)

    def pose(self, T_work: Array, b_tip: Array, t: float) -> Array:
        """``T_cam_marker`` at ``t`` [s] after the start (``T_work`` the held pose)."""
        s = 1.0 - _smooth(t / self.duration) if self.duration > 0 else 0.0
        line = -_unit(T_work[:3, 3], "marker position")
        axis = np.cross(line, (0.0, 1.0, 0.0))
        axis /= np.linalg.norm(axis)
        R = se3.from_rotvec(axis * self.start_angle * s)[:3, :3]
        T = about_tip(T_work, b_tip, R, np.asarray(self.start_offset) * s)
        return self.tremor.apply(T, b_tip, t)


@dataclass(frozen=True)
class PivotMotion:
    """Pivoting about a divot with the tip fixed (paper eq. 3).

    The shaft sweeps a cone about its neutral direction: tilt ``spread`` [rad] (rising
    smoothly over the first 15 % of ``duration`` [s], varying ±20 %), ``cycles`` turns of
    azimuth, a roll about the shaft of ±``roll`` × ``spread``.  ``tremor`` shakes the instrument:
    its rotation turns it about the tip, its translation (``tremor.amplitude``, default
    0.03 mm) is the tip's play in the divot.  With
    ``slip`` [m] > 0 the tip leaves the divot by that much during the window ``slip_window``
    (fractions of the duration) — poses a robust solver must reject.
    """

    duration: float = 2.5
    spread: float = math.radians(32.0)
    cycles: float = 2.0
    roll: float = 0.5
    slip: float = 0.0
    slip_window: tuple[float, float] = (0.55, 0.7)
    tremor: Tremor = field(default_factory=lambda: Tremor(amplitude=0.03e-3, drift=0.0))

    def __post_init__(self) -> None:
        if not (0.0 < self.spread < math.radians(60.0)):
            raise InputError(
                field="PivotMotion.spread",
                value=f"{math.degrees(self.spread):.1f}°",
                expected="in (0°, 60°) — the LEDs must stay inside their emission cone",
            )
        if not self.duration > 0:
            raise InputError(field="PivotMotion.duration", value=self.duration, expected="> 0 s")

    def pose(self, T_neutral: Array, b_tip: Array, t: float) -> Array:
        """``T_cam_marker`` at ``t`` [s] (``T_neutral``: tip in the divot, marker facing)."""
        u = t / self.duration
        shaft = _unit(T_neutral[:3, :3] @ b_tip, "shaft")
        e1 = np.cross(shaft, (0.0, 1.0, 0.0) if abs(shaft[1]) < 0.9 else (1.0, 0.0, 0.0))
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(shaft, e1)
        az = 2 * math.pi * self.cycles * u
        tilt = self.spread * _smooth(u / 0.15) * (1.0 + 0.2 * math.sin(5.3 * az))
        R_tilt = se3.from_rotvec((math.cos(az) * e1 + math.sin(az) * e2) * tilt)[:3, :3]
        R_roll = se3.from_rotvec(shaft * self.roll * self.spread * math.sin(0.7 * az))[:3, :3]
        jitter, rotvec = self.tremor.offset(t)
        if self.slip and self.slip_window[0] <= u <= self.slip_window[1]:
            jitter = jitter + e1 * self.slip
        R = se3.from_rotvec(rotvec)[:3, :3] @ R_tilt @ R_roll
        return about_tip(T_neutral, b_tip, R, jitter)


@dataclass(frozen=True)
class SleeveSpin:
    """The drill bit in a calibration sleeve and the handpiece spun about it: rotation about
    the drill axis (``axis_cam``, unit, cam) by ±``angle`` [rad] over ``duration`` [s], the tip
    fixed; tremor wobbles the axis by the sleeve's clearance (``wobble`` [rad])."""

    duration: float = 1.5
    angle: float = math.radians(50.0)
    wobble: float = math.radians(0.05)
    seed: int = 0

    def pose(self, T_neutral: Array, b_tip: Array, axis_cam: Array, t: float) -> Array:
        u = t / self.duration
        theta = self.angle * math.sin(2 * math.pi * u)
        rng = np.random.default_rng((self.seed, int(t * 1e6)))
        wob = rng.normal(size=3) * self.wobble / math.sqrt(3.0)
        R = se3.from_rotvec(axis_cam * theta + wob)[:3, :3]
        return about_tip(T_neutral, b_tip, R)


def emission_angles(
    T_cam_marker: Array, marker: MarkerGeometry, camera_centres: ArrayLike
) -> Array:
    """Angles [rad] (n_cameras, n_leds) between each LED's normal and the direction from it to
    each camera centre (``camera_centres`` (C, 3) [m, cam]).  Omnidirectional markers: 0."""
    centres = np.atleast_2d(np.asarray(camera_centres, dtype=np.float64))
    if marker.normal is None:
        return np.zeros((len(centres), marker.n_leds))
    leds = se3.apply(T_cam_marker, marker.leds)
    n = T_cam_marker[:3, :3] @ marker.normal
    d = centres[:, None, :] - leds[None]
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    return np.arccos(np.clip(d @ n, -1.0, 1.0))


def _margins(rig: StereoRig, pts: Array) -> tuple[Array, tuple[Array, Array]]:
    """Per-point margin [px] to the nearest image border (min over both images; −inf behind)
    and the (left, right) projections of ``pts`` (N, 3)."""
    right = pts @ rig.R.T + rig.T
    behind = (pts[:, 2] <= 1e-3) | (right[:, 2] <= 1e-3)
    proj = rig.project(pts, allow_behind=True)
    m = np.full(len(pts), np.inf)
    for cam, px in zip((rig.left, rig.right), proj):
        w, h = cam.image_size
        m = np.minimum(m, np.minimum.reduce([px[:, 0], px[:, 1], w - px[:, 0], h - px[:, 1]]))
    m[behind] = -np.inf
    return m, proj


def image_margin(rig: StereoRig, points_cam: ArrayLike) -> float:
    """Smallest distance [px] of the projections of ``points_cam`` (N, 3) [m] from the
    borders of both images; negative when a point falls outside one (−inf behind)."""
    pts = np.atleast_2d(np.asarray(points_cam, dtype=np.float64))
    return float(_margins(rig, pts)[0].min())


def placement_score(
    rig: StereoRig,
    marker: MarkerGeometry,
    poses: ArrayLike,
    others_cam: ArrayLike | None = None,
    max_emission: float = math.radians(55.0),
    min_pixels: float = 30.0,
) -> float:
    """How well ``marker`` stays trackable over ``poses`` (K, 4, 4) ``T_cam_marker`` [m]: the
    worst, over the poses, of its image margin [px], of its LEDs' image distance from the
    LEDs ``others_cam`` (M, 3) [m] of other markers minus ``min_pixels`` (overlapping or
    nearby spots merge or confuse the stereo matching) and of ``(max_emission − angle)`` to
    the cameras (5 px per degree).  Positive: comfortably trackable."""
    T = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    k, n = len(T), marker.n_leds
    leds = np.einsum("kij,nj->kni", T[:, :3, :3], marker.leds) + T[:, None, :3, 3]
    margin, proj = _margins(rig, leds.reshape(-1, 3))
    score = margin.reshape(k, n).min(axis=1)
    if marker.normal is not None:
        normals = T[:, :3, :3] @ marker.normal  # (K, 3)
        for c in (np.zeros(3), rig.right_center):
            d = c - leds
            d /= np.linalg.norm(d, axis=2, keepdims=True)
            ang = np.arccos(np.clip(np.einsum("kni,ki->kn", d, normals), -1.0, 1.0)).max(axis=1)
            score = np.minimum(score, 5.0 * np.degrees(max_emission - ang))
    if others_cam is not None:
        others = np.atleast_2d(np.asarray(others_cam, dtype=np.float64))
        if len(others):
            for px, opx in zip(proj, rig.project(others, allow_behind=True)):
                d = np.linalg.norm(px.reshape(k, n, 1, 2) - opx[None, None], axis=3)
                score = np.minimum(score, d.min(axis=(1, 2)) - min_pixels)
    return float(score.min())


def best_hold(
    rig: StereoRig,
    marker: MarkerGeometry,
    b_tip: ArrayLike,
    tips_cam: ArrayLike,
    prefer_dir: ArrayLike,
    others_cam: ArrayLike | None = None,
    motion: Callable[[Array], list[Array]] | None = None,
) -> Array:
    """``T_cam_marker`` of an instrument held for a task: among the tip positions
    ``tips_cam`` (K, 3) [m] and 12 rolls about the line of sight (each a :func:`facing_pose`
    with the marker toward the rig's centre), the one whose poses ``motion(T)`` (default: the
    held pose alone) have the best :func:`placement_score` — inside both images, clear of
    ``others_cam``, inside the LED cone — with a small preference for pointing along
    ``prefer_dir`` and for the first candidate position (0.2 px per mm).  Two stages: the
    held poses of all candidates, then the motion of the 8 best."""
    b = se3.as_array(b_tip, (3,), "b_tip")
    prefer = _unit(prefer_dir, "prefer_dir")
    normal = marker.normal if marker.normal is not None else np.array([0.0, 0.0, 1.0])
    eye = rig.right_center / 2.0
    tips = np.atleast_2d(np.asarray(tips_cam, dtype=np.float64))
    scored = []
    for tip in tips:
        line = _unit(eye - tip, "line of sight")
        bias_far = 200.0 * float(np.linalg.norm(tip - tips[0]))
        for k in range(12):
            phi = 2 * math.pi * k / 12
            want = se3.from_rotvec(line * phi)[:3, :3] @ prefer
            T = facing_pose(tip, b, want, normal, eye)
            bias = 2.0 * (1.0 - math.cos(phi)) + bias_far
            scored.append((placement_score(rig, marker, T[None], others_cam) - bias, bias, T))
    scored.sort(key=lambda c: -c[0])
    if motion is None:
        return scored[0][2]
    finals = [
        (placement_score(rig, marker, np.stack(motion(T)), others_cam) - bias, k, T)
        for k, (_, bias, T) in enumerate(scored[:8])
    ]
    return max(finals, key=lambda c: (c[0], -c[1]))[2]


def divot_candidates(entry_cam: ArrayLike) -> Array:
    """Where a calibration block with its divot may stand (K, 3) [m, cam]: in the field of
    view around the planned entry, at its depth, not on the jaw (> 25 mm away), nearest
    first."""
    e = se3.as_array(entry_cam, (3,), "entry_cam")
    grid = [(x, y) for y in np.arange(-0.06, 0.061, 0.03) for x in np.arange(-0.1, 0.161, 0.02)]
    grid = sorted((g for g in grid if math.hypot(*g) > 0.025), key=lambda g: math.hypot(*g))
    return e + np.array([(x, y, 0.0) for x, y in grid])


__all__ = [
    "BringIn",
    "PivotMotion",
    "SleeveSpin",
    "Tremor",
    "about_tip",
    "best_hold",
    "divot_candidates",
    "emission_angles",
    "facing_pose",
    "image_margin",
    "placement_score",
]
