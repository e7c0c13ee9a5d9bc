"""The marker design check's configuration and result types (:mod:`navigation.markers.design`
computes them, :mod:`navigation.markers.congruence` searches with the configuration,
:mod:`navigation.markers.design_report` formats the result)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from planning.errors import InputError
from planning.se3 import Array


@dataclass(frozen=True)
class DesignCheckConfig:
    """Thresholds of the design check (SI units).

    confusable_rms_m: a view that fits another design (or pose) better than this is
        confused by geometric identification (≈ triangulation noise at 0.5–0.8 m).
    safe_rms_m: below this a match is reported as *marginal* (noise at the far end of
        the working volume, or a worse camera, could still confuse it).
    segment_gap_m: the commercial rule: distinct segment lengths at least this apart.
    max_hidden: analyse views with up to this many hidden LEDs (≥ 3 LEDs left).
    max_normal_angle_deg: a match counts only when the other design's normal is within
        this angle of the observed one (90° + the LEDs' emission half-angle of 70°).
    """

    confusable_rms_m: float = 1.0e-3
    safe_rms_m: float = 3.0e-3
    segment_gap_m: float = 5.0e-3
    max_hidden: int = 2
    max_normal_angle_deg: float = 160.0

    def __post_init__(self) -> None:
        if not 0 < self.confusable_rms_m <= self.safe_rms_m:
            raise InputError(
                field="confusable_rms_m",
                value=self.confusable_rms_m,
                expected=f"0 < confusable_rms_m ≤ safe_rms_m ({self.safe_rms_m})",
            )
        if self.segment_gap_m < 0:
            raise InputError(field="segment_gap_m", value=self.segment_gap_m, expected="≥ 0")
        if not 0 <= self.max_hidden <= 5:
            raise InputError(field="max_hidden", value=self.max_hidden, expected="0 to 5")
        if not 0 < self.max_normal_angle_deg <= 180:
            raise InputError(
                field="max_normal_angle_deg",
                value=self.max_normal_angle_deg,
                expected="an angle in (0, 180] deg",
            )


class Match(NamedTuple):
    """Best fit of a view of ``design`` (LEDs ``hidden`` removed) onto ``other``.

    ``rms`` [m] respects LED facing, ``rms_any`` [m] ignores it (``inf`` = nothing under
    ``safe_rms_m``); ``mapping`` gives, for each visible LED, the LED of ``other`` it
    lands on (for ``rms``).
    """

    design: str
    hidden: tuple[int, ...]
    other: str
    rms: float
    rms_any: float
    mapping: tuple[int, ...]


class DesignReport(NamedTuple):
    """Analysis of one design.

    planar: all LEDs in one plane (its mirror image is then its 180° flip).
    mirror_poses: symmetries that flip the normal: the same points in two poses,
        resolved only by LED facing (the T and the Seven have one).
    unresolved_poses: symmetries that keep the normal (or any symmetry with
        omnidirectional LEDs): poses geometric identification can never tell apart.
    min_segment_gap: smallest difference [m] between two of its segment lengths.
    duplicate_segments: segment pairs closer than ``segment_gap_m``.
    views: per number of hidden LEDs 0..max_hidden, ``(identifiable, total)`` views.
    degenerate: views whose visible LEDs are collinear (no pose at all).
    fragile: non-degenerate views of ≥ 4 LEDs whose pose hinges on one LED (without it
        the others are collinear: a stray point on the circle around that line fits as
        well as that LED).
    confusions: the views that are not identifiable and why.
    verdict: one line.
    """

    name: str
    n_leds: int
    planar: bool
    mirror_poses: int
    unresolved_poses: int
    segments: Array
    min_segment_gap: float
    duplicate_segments: int
    views: tuple[tuple[int, int], ...]
    degenerate: tuple[tuple[int, ...], ...]
    fragile: tuple[tuple[int, ...], ...]
    confusions: tuple[Match, ...]
    verdict: str


class PairReport(NamedTuple):
    """How two designs ``a`` and ``b`` are told apart.

    signature_gap: closest segment-length signature match [m]: the largest difference
        between the sorted segment lengths of the smaller design and those of the best
        same-size LED subset of the other.
    full_rms / full_rms_any: best rigid fit [m] of one fully visible design onto (a
        subset of) the other, with / without the facing constraint.
    hidden_rms: per number of hidden LEDs 1..max_hidden, the best fit [m] of any such
        view of either design onto the other (facing respected).
    confusable_views: per number of hidden LEDs 0..max_hidden, how many views of either
        design fit the other better than ``confusable_rms_m``.
    verdict: one line.
    """

    a: str
    b: str
    signature_gap: float
    full_rms: float
    full_rms_any: float
    hidden_rms: tuple[float, ...]
    confusable_views: tuple[int, ...]
    verdict: str


class DesignCheck(NamedTuple):
    """Result of :func:`check_designs`: per design, per pair, and an overall verdict."""

    designs: tuple[DesignReport, ...]
    pairs: tuple[PairReport, ...]
    ambiguous: bool
    verdict: str
    config: DesignCheckConfig
