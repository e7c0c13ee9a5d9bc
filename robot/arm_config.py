"""An arm's configuration: its frame names and the joint limits its URDF does not carry.

The controller drives any serial arm whose URDF and :class:`ArmConfig` are given — nothing
is looked up by a joint's or a link's name in code:

- **frames**: ``base`` (the model's world: every pose is ``T_base_<frame>``), ``flange``
  (where a calibrated tip is placed, :meth:`robot.model.RobotModel.set_tip`), ``tip`` (the
  drill tip: the frame the path tasks and the depth stop read) and any further ``frames``
  that must exist (the shipped arm's ``tool`` marker);
- **the arm chain** is the joints on the path ``base → tip`` in the URDF's tree; every other
  joint (gripper fingers, other branches, joints above ``base``) is locked at its
  :attr:`ArmConfig.locked` position (default: 0 clipped into its range) and left out of the
  QP, the joint margins and the singularity guard;
- **limits** per chain joint (:class:`JointLimits`): position ``lower``/``upper`` [rad or m],
  ``velocity`` [rad/s], ``acceleration`` [rad/s²] and optional ``effort`` [N·m]; each from
  the URDF's ``<limit>`` where it has it (``acceleration`` is no URDF field; a non-standard
  ``acceleration=`` attribute is read when present) and from this configuration otherwise;
  where both give one, the stricter is used.  A limit the controller needs and neither gives
  raises :class:`~planning.errors.InputError` naming the joint — there is no default.

:data:`DEFAULT_ARM` is the shipped ``dentnav_arm.urdf``'s configuration (Panda-parameter
acceleration limits, Franka's datasheet).  A configuration can be written as JSON
(:meth:`ArmConfig.load`), e.g. ``{"urdf": "panda_drill.urdf", "base": "panda_link0",
"flange": "panda_link8", "tip": "drill_tip", "joints": {"panda_joint1": {"acceleration":
15.0}, ...}}`` with the ``urdf`` path relative to the JSON file.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from planning.errors import FileAccessError, FileFormatError, InputError

#: The limits the controller needs for every chain joint (effort is optional).
REQUIRED_LIMITS: tuple[str, ...] = ("lower", "upper", "velocity", "acceleration")

LIMIT_UNITS = {
    "lower": "rad or m",
    "upper": "rad or m",
    "velocity": "rad/s",
    "acceleration": "rad/s²",
    "effort": "N·m or N",
}


@dataclasses.dataclass(frozen=True)
class JointLimits:
    """One joint's limits; ``None`` = not given here (then the URDF's)."""

    lower: float | None = None
    upper: float | None = None
    velocity: float | None = None
    acceleration: float | None = None
    effort: float | None = None

    def __post_init__(self) -> None:
        for key in LIMIT_UNITS:
            v = getattr(self, key)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(field=f"JointLimits.{key}", value=v, expected="a finite number")
            if key in ("velocity", "acceleration", "effort") and v <= 0:
                raise InputError(
                    field=f"JointLimits.{key}", value=v, expected=f"> 0 [{LIMIT_UNITS[key]}]"
                )
            object.__setattr__(self, key, float(v))


@dataclasses.dataclass(frozen=True)
class ArmConfig:
    """Frame names, per-joint limits and locked joints of an arm (module docstring).

    urdf: the arm's URDF (``None``: given to :class:`~robot.model.RobotModel` separately).
    base, flange, tip: frame (link) names.
    frames: further links that must exist.
    joints: limits by joint name (filling or tightening the URDF's).
    locked: positions [rad or m] of joints off the chain (default 0 clipped to the range).
    """

    urdf: Path | None = None
    base: str = "base"
    flange: str = "flange"
    tip: str = "tip"
    frames: tuple[str, ...] = ()
    joints: Mapping[str, JointLimits] = dataclasses.field(default_factory=dict)
    locked: Mapping[str, float] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        for key in ("base", "flange", "tip"):
            v = getattr(self, key)
            if not isinstance(v, str) or not v:
                raise InputError(field=f"ArmConfig.{key}", value=v, expected="a link name")
        object.__setattr__(self, "frames", tuple(self.frames))
        joints = {}
        for name, lim in dict(self.joints).items():
            if isinstance(lim, Mapping):
                lim = _limits_from_dict(lim, f"ArmConfig.joints['{name}']")
            if not isinstance(lim, JointLimits):
                raise InputError(
                    field=f"ArmConfig.joints['{name}']", value=lim, expected="JointLimits"
                )
            joints[str(name)] = lim
        object.__setattr__(self, "joints", joints)
        locked = {}
        for name, v in dict(self.locked).items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(
                    field=f"ArmConfig.locked['{name}']", value=v, expected="a finite number"
                )
            locked[str(name)] = float(v)
        object.__setattr__(self, "locked", locked)
        if self.urdf is not None:
            object.__setattr__(self, "urdf", Path(self.urdf))

    @property
    def required_frames(self) -> tuple[str, ...]:
        """Every frame that must exist: base, flange, tip and :attr:`frames` (no repeats)."""
        return tuple(dict.fromkeys((self.base, self.flange, *self.frames, self.tip)))

    def limit(self, joint: str, key: str) -> float | None:
        """The configured ``key`` limit of ``joint``, or ``None``."""
        lim = self.joints.get(joint)
        return None if lim is None else getattr(lim, key)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], root: Path | None = None) -> ArmConfig:
        """From JSON-like data (module docstring); a relative ``urdf`` is taken from ``root``.

        Raises:
            InputError: an unknown key or a malformed value (named).
        """
        if not isinstance(data, Mapping):
            raise InputError(field="arm config", value=type(data).__name__, expected="an object")
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - fields)
        if unknown:
            raise InputError(
                field="arm config", value=unknown, expected=f"only the keys {sorted(fields)}"
            )
        kw = dict(data)
        if kw.get("urdf") is not None:
            p = Path(kw["urdf"])
            kw["urdf"] = p if p.is_absolute() or root is None else root / p
        joints = kw.get("joints", {})
        if not isinstance(joints, Mapping):
            raise InputError(field="arm config joints", value=joints, expected="an object")
        kw["joints"] = {
            n: _limits_from_dict(v, f"arm config joints['{n}']") for n, v in joints.items()
        }
        return cls(**kw)

    @classmethod
    def load(cls, path: str | Path) -> ArmConfig:
        """An arm configuration from a JSON file (module docstring).

        Raises:
            FileAccessError: the file does not exist.  FileFormatError: not JSON.
            InputError: a malformed entry.
        """
        path = Path(path)
        if not path.is_file():
            raise FileAccessError(field="arm config", value=str(path), expected="a JSON file")
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise FileFormatError(f"not valid JSON ({exc})", path=path) from None
        return cls.from_dict(data, path.parent)


def _limits_from_dict(data: Any, field: str) -> JointLimits:
    if isinstance(data, JointLimits):
        return data
    if not isinstance(data, Mapping):
        raise InputError(field=field, value=data, expected="an object of limits")
    unknown = sorted(set(data) - set(LIMIT_UNITS))
    if unknown:
        raise InputError(field=field, value=unknown, expected=f"only the keys {list(LIMIT_UNITS)}")
    return JointLimits(**data)


#: Joint acceleration limits [rad/s²] of the shipped (Panda-parameter) arm: Franka Emika's
#: published values (URDF has no acceleration field).
_PANDA_ACCELERATION = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)

#: The shipped ``dentnav_arm.urdf``'s configuration.
DEFAULT_ARM = ArmConfig(
    base="base",
    flange="flange",
    tip="tip",
    frames=("tool",),
    joints={
        f"joint{i + 1}": JointLimits(acceleration=a) for i, a in enumerate(_PANDA_ACCELERATION)
    },
)


__all__ = ["DEFAULT_ARM", "LIMIT_UNITS", "REQUIRED_LIMITS", "ArmConfig", "JointLimits"]
