"""The depth stop's margin from the served depth's predicted uncertainty.

The QP's depth stop (:class:`robot.limits.DepthStopLimit`) holds the *served* depth below
``planned_depth − margin``.  The true tip is off the served one by the served tip's error,
whose predicted covariance in the plan's ``path`` frame (z along the planned axis) the
predictor gives per frame (:class:`robot.served_uncertainty.ServedTipUncertainty`).  A fixed
margin lets the hole overshoot whenever that error, along the axis, exceeds the margin plus
the overshoot the plan tolerates.  :class:`UncertainDepthMargin` sets the margin so that the
overshoot stays within ``allowed_overshoot`` with one-sided probability ``confidence``:

    margin = max(base_margin, z_p · σ_depth − allowed_overshoot)

with ``z_p`` the standard normal quantile of ``confidence`` and ``σ_depth = √Σ_zz`` of the
served tip.  Gaussian and independent of the feed, to first order: the served error is what
the fused optical correction was when the bur entered bone (the correction is held there and
the kinematics carry the tip), so it is the error of the frames while aligning above the entry.

When it is set: from the last ``window`` frames while the arm aligns above the entry (state
``align``, the arm nearly still: the prediction's clock term, large while approaching, has
faded), the largest σ of them (cautious against the frame-to-frame spread), applied through :meth:`robot.loop.DrillLoop.set_depth_margin` before the
feed starts; frozen from then on (a stop that moved during the feed would surprise the
surgeon and the feed profile).  In bone the predictor adds the unobserved deflection under
load, a one-sided error (the thrust pushes the bur back out of the bone, the served tip is
deeper than the true one: the hole ends short, not deep), which is why the margin is not
re-derived there.

Defaults and sources: ``allowed_overshoot`` 0.2 mm (issue 13's goal: no overshoot beyond
0.2 mm); ``confidence`` 0.99 per hole (a 50-trial campaign then expects half an overshoot
if the prediction is calibrated, which the campaign's ``coverage_95`` checks);
``base_margin`` 0.2 mm, the controller's fixed margin (:func:`robot.controller.make_drill_qp`);
``window`` 10 frames (0.2 s at 48 FPS).
Units: m.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from statistics import NormalDist

from navigation.guidance.uncertainty import TipUncertainty
from planning.errors import InputError


@dataclass(frozen=True)
class DepthMarginConfig:
    """The margin's rule (module docstring): ``base_margin`` and ``allowed_overshoot`` [m],
    ``confidence`` (one-sided, 0.5–0.9999), ``window`` (frames, 1–1000)."""

    base_margin: float = 2e-4
    allowed_overshoot: float = 2e-4
    confidence: float = 0.99
    window: int = 10

    def __post_init__(self) -> None:
        for name in ("base_margin", "allowed_overshoot"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 5e-3):
                raise InputError(field=name, value=v, expected="0–0.005 m")
        if not (math.isfinite(self.confidence) and 0.5 <= self.confidence <= 0.9999):
            raise InputError(
                field="confidence", value=self.confidence, expected="a probability 0.5–0.9999"
            )
        if not (isinstance(self.window, int) and 1 <= self.window <= 1000):
            raise InputError(field="window", value=self.window, expected="an integer 1–1000")

    @property
    def z(self) -> float:
        """The one-sided standard normal quantile of ``confidence``."""
        return NormalDist().inv_cdf(self.confidence)

    def margin(self, sigma_depth: float) -> float:
        """The margin [m] for a served depth of standard deviation ``sigma_depth`` [m]."""
        s = float(sigma_depth)
        if not (math.isfinite(s) and s >= 0.0):
            raise InputError(field="sigma_depth", value=s, expected="a finite σ ≥ 0 m")
        return max(self.base_margin, self.z * s - self.allowed_overshoot)


class UncertainDepthMargin:
    """Collects the aligning frames' predictions and gives the margin to set (module
    docstring).  ``update`` per guidance frame while aligning; ``margin`` when the feed
    starts; ``reset`` for a new hole (a retry re-aligns)."""

    def __init__(self, config: DepthMarginConfig | None = None) -> None:
        self.config = config or DepthMarginConfig()
        self._sigmas: deque[float] = deque(maxlen=self.config.window)
        self.frames = 0  # frames folded since the last reset

    def reset(self) -> None:
        self._sigmas.clear()
        self.frames = 0

    @property
    def sigma_depth(self) -> float:
        """The largest σ [m] of the last ``window`` frames (0 before any)."""
        return max(self._sigmas, default=0.0)

    def update(self, uncertainty: TipUncertainty | None) -> None:
        """Fold one aligning frame's served-tip prediction (``None``: no prediction yet)."""
        if uncertainty is None:
            return
        s2 = float(uncertainty.cov[2, 2])
        if not (math.isfinite(s2) and s2 >= 0.0):
            raise InputError(field="cov[2, 2]", value=s2, expected="a finite variance ≥ 0 m²")
        self._sigmas.append(math.sqrt(s2))
        self.frames += 1

    @property
    def margin(self) -> float:
        """The margin [m]: the rule at :attr:`sigma_depth` (the base margin before any)."""
        return self.config.margin(self.sigma_depth)


__all__ = ["DepthMarginConfig", "UncertainDepthMargin"]
