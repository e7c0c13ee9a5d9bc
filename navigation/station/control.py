"""The station's robot controls: what the page may ask of a robot, and what it shows of it.

The station is navigation-layer code and never imports the robot; in robot mode the command
line gives it an object implementing :class:`RobotControl` (``dentnav navigate --mode robot``
implements it with the robot's drilling loop and supervisor).  The page shows
:meth:`RobotControl.status` in every frame (the supervisor's state and its cause) and has
five buttons, sent as WebSocket ``command`` messages and each answered with the supervisor's
state *after* the command (:class:`CommandResult`):

* ``hold`` — an operator hold: the arm stops and stays still until acknowledged;
* ``estop`` — an emergency stop: the supervisor goes to its fault state (a terminal stop);
* ``abort`` — the supervisor's abort: from a working state or a hold (whatever holds it, a
  latched monitor included) the bur retracts straight out along the drill's axis to the
  standoff (the way out of a hold that will not resume with the bur in bone);
* ``ack`` — the operator's acknowledgement: it releases an operator hold, resets a fault,
  or retries after a retraction, whichever applies now;
* ``start`` — begin the procedure from idle.

An implementation must be thread-safe: :meth:`RobotControl.command` is called from the
server's worker threads while the robot steps in the tracking thread.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

from planning.errors import InputError

#: The commands a page may send.
COMMANDS = ("hold", "estop", "abort", "ack", "start")


@dataclass(frozen=True)
class RobotStatus:
    """The robot as the page shows it: the supervisor's ``state`` (its value, e.g.
    ``drill``, ``hold``, ``fault``), the ``cause`` of the current hold / fault / abort (text,
    or ``None``), whether an ``operator_hold`` is engaged, the robot's clock ``t`` [s] and
    what ``ack`` would do now (``ack_action``: ``release hold``, ``reset fault``, ``retry``,
    or ``None`` when there is nothing to acknowledge)."""

    state: str
    cause: str | None
    operator_hold: bool
    t: float
    ack_action: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The message form (the frame's ``robot`` field)."""
        return {
            "state": self.state,
            "cause": self.cause,
            "operator_hold": bool(self.operator_hold),
            "t_s": round(float(self.t), 4),
            "ack_action": self.ack_action,
            "commands": list(COMMANDS),
        }


@dataclass(frozen=True)
class CommandResult:
    """The answer to one command: ``ok`` when it acted, ``message`` saying what happened
    (or why not), and the ``status`` after it."""

    command: str
    ok: bool
    message: str
    status: RobotStatus


class RobotControl(abc.ABC):
    """What the station needs of a robot (module docstring)."""

    @abc.abstractmethod
    def status(self) -> RobotStatus:
        """The robot's state now."""

    @abc.abstractmethod
    def command(self, name: str) -> CommandResult:
        """Apply one of :data:`COMMANDS` (validated by :func:`check_command` first)."""


def check_command(name: object) -> str:
    """``name`` if it is one of :data:`COMMANDS`, else :class:`~planning.errors.InputError`."""
    if not isinstance(name, str) or name not in COMMANDS:
        raise InputError(field="command", value=name, expected=" | ".join(COMMANDS))
    return name


__all__ = ["COMMANDS", "CommandResult", "RobotControl", "RobotStatus", "check_command"]
