"""The simulated arm as built: a perturbed copy of the URDF for PyBullet, drawn per trial.

A real arm is never its nominal model.  :func:`perturbed_arm` writes a copy of the arm URDF in
which, seeded per trial (sources in :data:`navigation.sim.error_model.SOURCES`):

* every revolute joint has a **zero offset**: its origin turned about the joint axis by a
  Gaussian angle of σ ``joint_offset`` [rad] — the encoder reads ``q`` while the link sits
  at ``q + δ``;
* every non-zero component of the arm joints' origins (the link lengths and offsets, up to and
  including the flange) is off by a Gaussian of σ ``link_length_error`` [m];
* the **drill** in the chuck (the ``tip_joint`` origin) is off the URDF's along the drill axis
  by a uniform draw in ± ``bur_length_error`` [m] (bur length and chuck insertion), and its
  axis is tilted by ``tool_axis_error`` [rad] about a random direction across it.

The PyBullet world loads the copy; the controller's Pinocchio model loads the nominal URDF —
the truth of a trial is PyBullet's link state (``getLinkState(...)[4]``), never the model.
:class:`ArmPerturbation` records what was drawn, for the report only.  Units: m, rad.
"""

from __future__ import annotations

import math
import tempfile
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from planning.errors import InputError
from robot.model import DEFAULT_URDF

#: Joints whose origins carry link-length errors (the arm's chain up to the flange).
CHAIN_JOINTS = (
    "joint1",
    "joint2",
    "joint3",
    "joint4",
    "joint5",
    "joint6",
    "joint7",
    "flange_joint",
)
#: The fixed joint that places the drill tip on the handpiece.
TIP_JOINT = "tip_joint"


class ArmPerturbation(NamedTuple):
    """What one arm was built with: the URDF copy loaded by PyBullet, the joint zero offsets
    [rad] by joint, the origin errors [m] by joint, the bur-length error [m] along the drill
    and the drill axis tilt [rad]."""

    urdf: Path
    joint_offsets: dict[str, float]
    origin_errors: dict[str, tuple[float, float, float]]
    bur_length_error: float
    tool_axis_error: float

    def summary(self) -> dict[str, float]:
        """RMS joint offset [deg], RMS origin error [mm], bur error [mm], axis tilt [deg]."""
        offs = np.array(list(self.joint_offsets.values()) or [0.0])
        errs = np.array(list(self.origin_errors.values()) or [(0.0, 0.0, 0.0)])
        return {
            "joint_offset_rms_deg": math.degrees(float(np.sqrt(np.mean(offs**2)))),
            "origin_error_rms_mm": float(np.sqrt(np.mean(errs**2)) * 1e3),
            "bur_length_error_mm": self.bur_length_error * 1e3,
            "tool_axis_error_deg": math.degrees(self.tool_axis_error),
        }


def _floats(text: str | None) -> np.ndarray:
    return np.array([float(v) for v in (text or "0 0 0").split()])


def _fmt(v: np.ndarray) -> str:
    return " ".join(repr(float(x)) for x in v)


def perturbed_arm(
    rng: np.random.Generator,
    *,
    joint_offset: float = 0.0,
    link_length_error: float = 0.0,
    bur_length_error: float = 0.0,
    tool_axis_error: float = 0.0,
    source: str | Path | None = None,
    out_dir: str | Path | None = None,
) -> ArmPerturbation:
    """Write the arm as built (module docstring) and return it; all zero: an exact copy.

    Args:
        rng: the trial's generator.
        joint_offset: σ of each revolute joint's zero offset [rad].
        link_length_error: σ of each non-zero origin component of the chain [m].
        bur_length_error: half-range of the uniform bur-length error [m].
        tool_axis_error: the drill axis tilt [rad].
        source: the nominal URDF (default the shipped arm).
        out_dir: where the copy goes (default a new temporary directory).

    Returns:
        The perturbation, with the path of the URDF copy.

    Raises:
        InputError: a negative or non-finite magnitude.
    """
    for name, v in (
        ("joint_offset", joint_offset), ("link_length_error", link_length_error),
        ("bur_length_error", bur_length_error), ("tool_axis_error", tool_axis_error),
    ):  # fmt: skip
        if not (math.isfinite(v) and v >= 0.0):
            raise InputError(field=name, value=v, expected="a finite value ≥ 0")
    src = Path(source) if source is not None else DEFAULT_URDF
    tree = ET.parse(src)
    offsets: dict[str, float] = {}
    errors: dict[str, tuple[float, float, float]] = {}
    bur = tilt = 0.0
    for joint in tree.getroot().iter("joint"):
        name = joint.get("name", "")
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin", xyz="0 0 0", rpy="0 0 0")
        xyz, rpy = _floats(origin.get("xyz")), _floats(origin.get("rpy"))
        R = Rotation.from_euler("xyz", rpy)
        if name in CHAIN_JOINTS:
            d = np.where(xyz != 0.0, rng.normal(0.0, link_length_error, 3), 0.0)
            xyz = xyz + d
            errors[name] = tuple(float(v) for v in d)
            if joint.get("type") == "revolute":
                axis = _floats(joint.find("axis").get("xyz") if joint.find("axis") is not None
                               else "1 0 0")  # fmt: skip
                delta = float(rng.normal(0.0, joint_offset))
                offsets[name] = delta
                R = R * Rotation.from_rotvec(axis / np.linalg.norm(axis) * delta)
        elif name == TIP_JOINT:
            bur = float(rng.uniform(-bur_length_error, bur_length_error))
            z = R.as_matrix()[:, 2]
            xyz = xyz + bur * z  # the tip further out along the drill (into bone)
            phi = rng.uniform(0.0, 2.0 * math.pi)
            tilt = float(tool_axis_error)
            R = R * Rotation.from_rotvec(tilt * np.array([math.cos(phi), math.sin(phi), 0.0]))
        else:
            continue
        origin.set("xyz", _fmt(xyz))
        with warnings.catch_warnings():  # the tip's pitch of 90°: any exact rpy will do
            warnings.simplefilter("ignore", UserWarning)
            rpy = R.as_euler("xyz")
        origin.set("rpy", _fmt(rpy))
    out = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="dentnav_arm_"))
    out.mkdir(parents=True, exist_ok=True)
    path = out / "dentnav_arm_as_built.urdf"
    tree.write(path, encoding="unicode")
    return ArmPerturbation(path, offsets, errors, bur, tilt)


__all__ = ["CHAIN_JOINTS", "TIP_JOINT", "ArmPerturbation", "perturbed_arm"]
