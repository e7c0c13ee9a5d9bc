"""Ruckig's online interface for the motion profiles: re-targeting every control period.

:class:`OnlineTrajectory` advances one control period per
:meth:`~OnlineTrajectory.step`; changing the target (the patient moved) keeps the
current position/velocity/acceleration, so velocity stays continuous.  Units: metres
(or radians for joints), seconds; errors are :class:`TrajectoryError`.
"""

from __future__ import annotations

import numpy as np
import ruckig
from numpy.typing import ArrayLike

from planning.errors import TrajectoryError
from planning.motion import Limits, State, _vec


class OnlineTrajectory:
    """Ruckig's online interface: one control period ``dt`` [s] per :meth:`step`.

    ``step(new_target)`` re-targets from the current state (position, velocity,
    acceleration are kept), so a moving target never makes the velocity jump.
    """

    def __init__(
        self,
        start: ArrayLike,
        limits: Limits,
        dt: float,
        target: ArrayLike | None = None,
        start_velocity: ArrayLike | None = None,
    ) -> None:
        if not (np.isfinite(dt) and 1e-5 <= dt <= 1.0):
            raise TrajectoryError(field="dt", value=dt, expected="a control period 10 µs – 1 s")
        n = limits.dofs
        self.limits, self.dt, self.time = limits, float(dt), 0.0
        self._otg = ruckig.Ruckig(n, self.dt)
        self._inp = ruckig.InputParameter(n)
        self._out = ruckig.OutputParameter(n)
        p0 = _vec(start, n, "start")
        limits.check_position(p0, "start")
        self._inp.current_position = p0.tolist()
        self._inp.current_velocity = (
            np.zeros(n) if start_velocity is None else _vec(start_velocity, n, "start_velocity")
        ).tolist()
        self._inp.current_acceleration = [0.0] * n
        limits._fill(self._inp)
        self.set_target(p0 if target is None else target)
        self._finished = False

    def set_target(
        self,
        target: ArrayLike,
        target_velocity: ArrayLike | None = None,
        target_acceleration: ArrayLike | None = None,
    ) -> None:
        """Move the target; for a moving target give its velocity and acceleration too
        (ruckig then plans to meet it in motion instead of chasing a standing point)."""
        n = self.limits.dofs
        p = _vec(target, n, "target")
        self.limits.check_position(p, "target")
        self._inp.target_position = p.tolist()
        for name, value in (
            ("target_velocity", target_velocity),
            ("target_acceleration", target_acceleration),
        ):
            setattr(self._inp, name, [0.0] * n if value is None else _vec(value, n, name).tolist())
        self._finished = False

    def step(
        self,
        new_target: ArrayLike | None = None,
        new_target_velocity: ArrayLike | None = None,
        new_target_acceleration: ArrayLike | None = None,
    ) -> State:
        """Advance one period (re-targeting first when ``new_target`` is given)."""
        if new_target is not None:
            self.set_target(new_target, new_target_velocity, new_target_acceleration)
        try:
            result = self._otg.update(self._inp, self._out)
        except (ruckig.RuckigError, RuntimeError) as exc:
            raise TrajectoryError(
                str(exc).strip(),
                field="online update",
                value="ruckig refused the input",
                expected="valid limits",
            ) from None
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise TrajectoryError(
                field="online update", value=str(result), expected="a computable trajectory"
            )
        self._finished = result == ruckig.Result.Finished
        self._out.pass_to_input(self._inp)
        self.time += self.dt
        return self.state

    @property
    def state(self) -> State:
        return State(
            np.asarray(self._inp.current_position),
            np.asarray(self._inp.current_velocity),
            np.asarray(self._inp.current_acceleration),
            "online",
        )

    @property
    def finished(self) -> bool:
        """True once the target is reached at rest (until the target moves again)."""
        return self._finished
