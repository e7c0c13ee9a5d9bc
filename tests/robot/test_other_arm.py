"""A second arm driven by configuration only: pybullet_data's Franka Panda (Apache-2.0) with
a drill link added (tests/data/panda_drill: URDF, arm.json, LICENSE.txt, NOTICE).

Nothing in the controller knows this arm: its frame names and acceleration limits come from
``arm.json``, its position and velocity limits from its URDF, and its gripper fingers are off
the chain base → tip, so they are locked and left out of the QP."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from planning.errors import FileFormatError, InputError, RobotModelError
from planning.se3 import from_rotvec
from robot.arm_config import ArmConfig, JointLimits
from robot.controller import make_drill_qp
from robot.model import RobotModel
from robot.reach import check_reachable

DATA = Path(__file__).resolve().parents[1] / "data" / "panda_drill"
CONFIG = DATA / "arm.json"
URDF = DATA / "panda_drill.urdf"
#: Franka's "ready" pose [rad].
Q0 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


@pytest.fixture(scope="module")
def config():
    return ArmConfig.load(CONFIG)


def _target(model, q0):
    """A planned axis 6 cm from the tip at ``q0``, tilted 15° from the drill's axis."""
    T0 = model.forward(q0)
    T = np.eye(4)
    T[:3, :3] = from_rotvec(np.array([math.radians(15.0), 0.0, 0.0]))[:3, :3] @ T0[:3, :3]
    T[:3, 3] = T0[:3, 3] + np.array([0.04, 0.03, -0.03])
    return T


def test_the_panda_from_its_urdf_and_config_only(config):
    model = RobotModel(config=config)
    assert model.urdf_path == URDF
    assert model.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))  # no fingers
    assert model.nv == 7 and set(model.locked_joints) == {
        "panda_finger_joint1", "panda_finger_joint2"
    }  # fmt: skip
    assert (model.base_frame, model.flange_frame, model.tip_frame) == (
        "panda_link0", "panda_link8", "drill_tip"
    )  # fmt: skip
    # position / velocity from the URDF, acceleration from the config
    assert model.q_min[3] == -3.1416 and model.q_max[3] == 0.0 and model.v_max[6] == 2.61
    np.testing.assert_array_equal(model.a_max, [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
    src = model.description.sources["panda_joint4"]
    assert src["velocity"] == "urdf" and src["acceleration"] == "config"
    # the drill tip 170 mm along the flange's z axis (0.06 + 0.11 m)
    T = np.linalg.inv(model.forward(Q0, "panda_link8")) @ model.forward(Q0)
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, 0.17], atol=1e-12)


def test_the_panda_drives_a_drill_axis_to_convergence(config):
    """Tip onto the entry, the drill along the axis (roll free), then to depth: the same
    reachability check (QP, limits, margins, σ) as for the shipped arm."""
    model = RobotModel(config=config)
    T = _target(model, Q0)
    res = check_reachable(model, T, 0.008, Q0)
    Tf = model.forward(res.q_final)
    off = np.linalg.inv(T) @ Tf
    assert np.hypot(off[0, 3], off[1, 3]) < 2e-5  # lateral [m]
    assert math.degrees(math.acos(min(1.0, float(Tf[:3, 2] @ T[:3, 2])))) < 0.02
    assert off[2, 3] == pytest.approx(0.008 - 2e-4, abs=2e-5)  # the depth stop's bound
    assert res.min_joint_margin > 0.05 and res.min_sigma > 0.05


def test_the_panda_converges_in_pybullet_too(config):
    """The same QP closed on PyBullet's joint states (kinematic): PyBullet's tip link ends on
    the axis — the two engines agree on the configured arm."""
    pb = pytest.importorskip("pybullet")
    model = RobotModel(config=config)
    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(URDF), useFixedBase=True, physicsClientId=cid)
        index, links = {}, {}
        for j in range(pb.getNumJoints(body, physicsClientId=cid)):
            info = pb.getJointInfo(body, j, physicsClientId=cid)
            index[info[1].decode()] = j
            links[info[12].decode()] = j
        for name, value in model.locked_joints.items():
            pb.resetJointState(body, index[name], value, physicsClientId=cid)
        joints = [index[n] for n in model.joint_names]
        T = _target(model, Q0)
        q = Q0.copy()
        model.update(q)
        qp = make_drill_qp(model, 0.008, Q0, T_base_path=T)
        qp.target.set(depth_ref=0.0, depth_rate=0.0)
        dq = np.zeros(model.nv)
        for _ in range(2500):
            res = qp.controller.solve(model, dq)
            assert res.ok, res.fault
            dq = res.dq
            for j, v in zip(joints, q + dq * 1e-3):
                pb.resetJointState(body, j, v, physicsClientId=cid)
            q = np.array([s[0] for s in pb.getJointStates(body, joints, physicsClientId=cid)])
            model.update(q)
        st = pb.getLinkState(body, links["drill_tip"], computeForwardKinematics=True,
                             physicsClientId=cid)  # fmt: skip
        p = np.array(st[4])
        R = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
    finally:
        pb.disconnect(cid)
    np.testing.assert_allclose(p, model.p_tip, atol=1e-6)  # the engines agree
    assert np.linalg.norm(p - T[:3, 3]) < 2e-5  # tip on the entry point
    assert math.degrees(math.acos(min(1.0, float(R[:, 2] @ T[:3, 2])))) < 0.02  # axis aligned


def test_a_base_above_the_urdf_root_is_the_model_world(tmp_path, config):
    """A world link above the arm's base: the model is re-rooted at the configured base."""
    text = URDF.read_text().replace(
        '<link name="panda_link0">',
        '<link name="world"/>\n  <joint name="mount" type="fixed"><parent link="world"/>'
        '<child link="panda_link0"/><origin rpy="0 0 0.7" xyz="0.3 -0.2 0.8"/></joint>\n'
        '  <link name="panda_link0">',
    )
    path = tmp_path / "mounted.urdf"
    path.write_text(text)
    mounted = RobotModel(path, config=config)
    plain = RobotModel(config=config)
    np.testing.assert_allclose(mounted.forward(Q0, "panda_link0"), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(mounted.forward(Q0), plain.forward(Q0), atol=1e-12)
    mounted.update(Q0)
    plain.update(Q0)
    np.testing.assert_allclose(mounted.J_tip, plain.J_tip, atol=1e-12)


def test_a_missing_acceleration_limit_is_named_never_defaulted(config):
    bare = ArmConfig(base="panda_link0", flange="panda_link8", tip="drill_tip")
    with pytest.raises(InputError, match=r"joint 'panda_joint1' limit acceleration: got missing"):
        RobotModel(URDF, config=bare)
    some = dict(config.joints)
    del some["panda_joint5"]
    with pytest.raises(InputError, match=r"panda_joint5' limit acceleration.*panda_drill.urdf"):
        RobotModel(config=ArmConfig(**{**_fields(config), "joints": some}))


def test_a_limit_the_urdf_lacks_comes_from_the_config(tmp_path, config):
    text = re.sub(r'(<joint name="panda_joint6".*?<limit [^>]*?) velocity="[^"]*"', r"\1",
                  URDF.read_text(), count=1, flags=re.S)  # fmt: skip
    path = tmp_path / "no_velocity.urdf"
    path.write_text(text)
    with pytest.raises(InputError, match=r"joint 'panda_joint6' limit velocity: got missing"):
        RobotModel(path, config=config)
    joints = {**config.joints, "panda_joint6": JointLimits(velocity=1.5, acceleration=20.0)}
    model = RobotModel(path, config=ArmConfig(**{**_fields(config), "joints": joints}))
    assert model.v_max[5] == 1.5 and model.description.sources["panda_joint6"]["velocity"] == (
        "config"
    )
    # where both give one, the stricter
    joints["panda_joint2"] = JointLimits(lower=-1.0, velocity=9.0, acceleration=5.0)
    model = RobotModel(path, config=ArmConfig(**{**_fields(config), "joints": joints}))
    assert model.q_min[1] == -1.0 and model.v_max[1] == 2.175 and model.a_max[1] == 5.0


def test_bad_configurations_are_named(tmp_path, config):
    with pytest.raises(InputError, match=r"ArmConfig.base: got panda_leftfinger, expected a link"):
        RobotModel(config=ArmConfig(**{**_fields(config), "base": "panda_leftfinger"}))
    with pytest.raises(RobotModelError, match=r"joints: got none, expected at least one moving"):
        RobotModel(config=ArmConfig(**{**_fields(config), "base": "panda_link8"}))
    with pytest.raises(RobotModelError, match=r"frame 'drill_bur': got missing"):
        RobotModel(config=ArmConfig(**{**_fields(config), "tip": "drill_bur"}))
    with pytest.raises(InputError, match=r"ArmConfig.locked\['panda_joint3'\]"):
        RobotModel(config=ArmConfig(**{**_fields(config), "locked": {"panda_joint3": 0.0}}))
    with pytest.raises(InputError, match=r"JointLimits.velocity: got -1, expected > 0 \[rad/s\]"):
        JointLimits(velocity=-1.0)
    with pytest.raises(InputError, match=r"arm config: got \['tool'\]"):
        ArmConfig.from_dict({"tool": "x"})
    bad = tmp_path / "arm.json"
    bad.write_text("{not json")
    with pytest.raises(FileFormatError, match="not valid JSON"):
        ArmConfig.load(bad)
    bad.write_text(json.dumps({"joints": {"j1": {"acceleration": 1, "jerk": 2}}}))
    with pytest.raises(InputError, match=r"joints\['j1'\]: got \['jerk'\]"):
        ArmConfig.load(bad)


def _fields(config):
    return {k: getattr(config, k) for k in ("urdf", "base", "flange", "tip", "frames", "joints",
                                            "locked")}  # fmt: skip
