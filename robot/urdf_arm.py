"""An arm's URDF checked against its :class:`~robot.arm_config.ArmConfig`, and the
Pinocchio model of its chain.

:func:`describe_arm` finds the arm chain (the moving joints on the path ``base → tip``),
resolves each chain joint's limits from the URDF and the config (the stricter where both give
one; :class:`~planning.errors.InputError` naming the joint where neither gives a needed one)
and the positions of the joints off the chain; :func:`build_chain_model` builds the Pinocchio
model with those locked (``pin.buildReducedModel``) and rooted at ``base``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import pinocchio as pin

from planning.errors import FileAccessError, FileFormatError, InputError, RobotModelError
from robot.arm_config import DEFAULT_ARM, LIMIT_UNITS, ArmConfig

#: Frames every dentnav arm URDF must define (the shipped arm's; validate_urdf's default).
EXPECTED_FRAMES: tuple[str, ...] = ("flange", "tool", "tip")

_MOVING = ("revolute", "prismatic")


class ArmDescription(NamedTuple):
    """A URDF checked against an :class:`ArmConfig`: the arm chain and its limits.

    xml: the URDF text for Pinocchio (limits the URDF lacks filled in from the config).
    chain: the moving joints on the path ``base → tip``, root first.
    locked: every other moving joint with the position it is locked at [rad or m].
    limits: per chain joint ``{lower, upper, velocity, acceleration, effort}`` (acceleration
        ``nan`` when not required; effort ``inf`` when given nowhere).
    sources: per chain joint and limit, ``"urdf"``, ``"config"`` or ``"urdf+config"``
        (both: the stricter).
    """

    xml: str
    chain: tuple[str, ...]
    locked: dict[str, float]
    limits: dict[str, dict[str, float]]
    sources: dict[str, dict[str, str]]


def _parse(path: Path) -> ET.Element:
    if not path.is_file():
        raise FileAccessError(f"URDF not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise FileFormatError(f"not valid XML ({exc})", path=path) from None
    if root.tag != "robot":
        raise FileFormatError(field="root element", value=root.tag, expected="<robot>", path=path)
    return root


def _chain(root: ET.Element, base: str, tip: str, path: Path) -> list[ET.Element]:
    """The joints (fixed included) on the path ``base → tip``, root first."""
    parent_joint = {}
    for joint in root.iter("joint"):
        child = joint.find("child")
        if child is not None:
            parent_joint[child.get("link")] = joint
    out: list[ET.Element] = []
    link, seen = tip, set()
    while link != base:
        joint = parent_joint.get(link)
        if joint is None or link in seen:
            raise InputError(
                field="ArmConfig.base",
                value=base,
                expected=f"a link above the tip '{tip}' in {path.name} (the arm chain runs "
                "base → tip)",
            )
        seen.add(link)
        out.append(joint)
        link = joint.find("parent").get("link")  # type: ignore[union-attr]
    return out[::-1]


def _urdf_limit(joint: ET.Element, key: str) -> float | None:
    """The URDF's ``<limit key=...>`` of ``joint`` (``None`` when absent);
    :class:`RobotModelError` when malformed."""
    limit = joint.find("limit")
    text = None if limit is None else limit.get(key)
    if text is None:
        return None
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise RobotModelError(
            field=f"joint '{joint.get('name')}' limit {key}", value=text, expected="a finite number"
        )
    return v


def describe_arm(
    path: str | Path,
    config: ArmConfig = DEFAULT_ARM,
    frames: Sequence[str] | None = None,
    *,
    need_acceleration: bool = True,
) -> ArmDescription:
    """Check a URDF against ``config`` (:mod:`robot.arm_config`): the frames exist, the arm
    chain ``base → tip`` has only revolute / prismatic / fixed joints, and each chain joint
    has every limit the controller needs, from the URDF or the config.

    Raises:
        FileAccessError, FileFormatError: no such file / not a URDF.
        RobotModelError: a missing frame, a continuous/floating chain joint, a malformed or
            inconsistent URDF limit (named).
        InputError: a limit needed and given neither by the URDF nor by the config, or a base
            that is not above the tip (named).
    """
    path = Path(path)
    root = _parse(path)
    links = {link.get("name") for link in root.iter("link")}
    for name in (*(config.required_frames if frames is None else frames), config.base, config.tip):
        if name not in links:
            raise RobotModelError(
                field=f"frame '{name}'",
                value="missing",
                expected=f'a <link name="{name}"> in {path.name}',
            )
    chain_joints = _chain(root, config.base, config.tip, path)
    on_chain = {id(j) for j in chain_joints}
    limits: dict[str, dict[str, float]] = {}
    sources: dict[str, dict[str, str]] = {}
    chain: list[str] = []
    for joint in chain_joints:
        name, kind = joint.get("name", "?"), joint.get("type", "?")
        if kind == "fixed":
            continue
        if kind not in _MOVING:
            raise RobotModelError(
                field=f"joint '{name}' type",
                value=kind,
                expected="revolute, prismatic or fixed on the arm chain (position limits "
                "are required)",
            )
        lim, src = {}, {}
        for key in ("lower", "upper", "velocity", "acceleration", "effort"):
            u, c = _urdf_limit(joint, key), config.limit(name, key)
            if u is not None and key in ("velocity", "effort") and u <= 0.0:
                raise RobotModelError(field=f"joint '{name}' limit {key}", value=u, expected="> 0")
            if u is None and c is None:
                if key == "effort" or (key == "acceleration" and not need_acceleration):
                    lim[key] = math.inf if key == "effort" else math.nan
                    src[key] = "none"
                    continue
                raise InputError(
                    field=f"joint '{name}' limit {key}",
                    value="missing",
                    expected=f"a <limit {key}=...> in {path.name} or "
                    f"ArmConfig.joints['{name}'].{key} [{LIMIT_UNITS[key]}]",
                )
            vals = [v for v in (u, c) if v is not None]
            lim[key] = max(vals) if key == "lower" else min(vals)
            src[key] = "urdf+config" if len(vals) == 2 else ("urdf" if u is not None else "config")
        if not lim["lower"] < lim["upper"]:
            raise RobotModelError(
                field=f"joint '{name}' limit lower/upper",
                value=f"[{lim['lower']}, {lim['upper']}]",
                expected="lower < upper",
            )
        _fill_limit(joint, lim)
        limits[name], sources[name] = lim, src
        chain.append(name)
    if not chain:
        raise RobotModelError(
            field="joints", value="none", expected="at least one moving joint base → tip"
        )
    locked: dict[str, float] = {}
    for joint in root.iter("joint"):
        name, kind = joint.get("name", "?"), joint.get("type", "?")
        if kind == "fixed" or id(joint) in on_chain:
            continue
        lo, hi = _urdf_limit(joint, "lower"), _urdf_limit(joint, "upper")
        if kind in _MOVING and joint.find("limit") is None:  # urdfdom needs one
            ET.SubElement(joint, "limit", lower="0", upper="0", velocity="0", effort="0")
        q = config.locked.get(name, 0.0)
        if name not in config.locked and lo is not None and hi is not None and lo <= hi:
            q = min(max(q, lo), hi)
        locked[name] = q
    for name in config.locked:
        if name not in locked:
            raise InputError(
                field=f"ArmConfig.locked['{name}']",
                value="not a joint off the arm chain",
                expected=f"one of {sorted(locked)}",
            )
    return ArmDescription(ET.tostring(root, encoding="unicode"), tuple(chain), locked, limits,
                          sources)  # fmt: skip


def _fill_limit(joint: ET.Element, lim: dict[str, float]) -> None:
    """Write the limits Pinocchio reads that the URDF lacks (``effort`` 0 if unknown)."""
    el = joint.find("limit")
    if el is None:
        el = ET.SubElement(joint, "limit")
    for key in ("lower", "upper", "velocity", "effort"):
        if el.get(key) is None:
            v = lim[key]
            el.set(key, repr(v) if math.isfinite(v) else "0")


def validate_urdf(
    path: str | Path, frames: Sequence[str] = EXPECTED_FRAMES, config: ArmConfig = DEFAULT_ARM
) -> list[str]:
    """Check a URDF for the frames and limits the controller needs; return the arm chain's
    moving joints (:func:`describe_arm`; acceleration limits are not required here)."""
    return list(describe_arm(path, config, frames, need_acceleration=False).chain)


def build_chain_model(arm: ArmDescription, base: str) -> pin.Model:
    """The Pinocchio model of the arm chain: the others locked, rooted at ``base``."""
    full = pin.buildModelFromXML(arm.xml)
    q_ref = pin.neutral(full)
    lock = []
    for name, value in arm.locked.items():
        jid = full.getJointId(name)
        j = full.joints[jid]
        if j.nq == 1:
            q_ref[j.idx_q] = value
        elif j.nq == 2:  # continuous: (cos, sin)
            q_ref[j.idx_q : j.idx_q + 2] = (math.cos(value), math.sin(value))
        lock.append(jid)
    model = pin.buildReducedModel(full, lock, q_ref) if lock else full
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    fid = model.getFrameId(base)
    if model.frames[fid].parentJoint != 0:
        raise RobotModelError(
            field="base frame", value=base, expected="a link not moved by the arm chain"
        )
    T_root_base = data.oMf[fid]
    if not T_root_base.isIdentity(1e-15):  # re-root at base: poses in base
        inv = T_root_base.inverse()
        for j in range(1, model.njoints):
            if model.parents[j] == 0:
                model.jointPlacements[j] = inv * model.jointPlacements[j]
        for f in model.frames:
            if f.parentJoint == 0:
                f.placement = inv * f.placement
    return model


__all__ = [
    "EXPECTED_FRAMES",
    "ArmDescription",
    "build_chain_model",
    "describe_arm",
    "validate_urdf",
]
