"""The QP's structure, built once: typed pieces and the fixed sparsity pattern."""

import numpy as np
import pytest

from robot.controller import make_drill_qp
from robot.model import RobotModel
from robot.qp_build import INF, build_qp, build_sparsity
from robot.tasks import DampingTask, PostureTask


@pytest.fixture
def model():
    """A fresh model per test."""
    return RobotModel()


def test_the_sparsity_pattern_is_dense_upper_P_and_A_identity_over_rows():
    S = build_sparsity(3, 2)
    assert S.P0.shape == (3, 3) and S.A0.shape == (5, 3)
    np.testing.assert_array_equal(S.P0.toarray(), np.triu(np.ones((3, 3))))
    A = S.A0.toarray()
    np.testing.assert_array_equal(A[:3], np.eye(3))
    assert np.all(A[3:] == 1.0)  # the rows' structural nonzeros
    assert S.Px.size == 6 and S.Ax.size == 3 * 3
    assert np.all(S.l == -INF) and np.all(S.u == INF)
    S.hi[:] = 1.0  # the box part is a view of u
    np.testing.assert_array_equal(S.u[:3], 1.0)


def test_build_qp_gives_typed_pieces_with_constant_rows_filled_once(model):
    q_ref = model.neutral()
    post, damp = PostureTask(q_ref), DampingTask(model.nv)
    qp = build_qp(model, [post, damp], [], 1e-3)
    assert qp.nv == model.nv and qp.m_rows == 0 and qp.last_integration == []
    st = qp.stack
    assert st.J.shape == (2 * model.nv, model.nv)
    np.testing.assert_array_equal(st.J[: model.nv], np.eye(model.nv))  # constant: filled
    assert st.varying == [] and [t for t, _ in st.rate_only] == [post]
    assert st.cost_scale == 1.0
    H, c = qp.objective
    assert H.shape == (model.nv, model.nv) and c.shape == (model.nv,)


def test_the_drill_qp_structure(model):
    drill = make_drill_qp(model, 0.010, model.neutral(), T_base_path=np.eye(4))
    qp = drill.controller.qp
    assert qp.m_rows == 1 and qp.rows.views[0][0] is drill.depth_stop
    assert [lim.name for lim in qp.boxes.varying] == [
        "joint_position", "joint_acceleration", "singularity_guard"
    ]  # fmt: skip
    # the constant velocity box is intersected once
    np.testing.assert_array_equal(qp.boxes.U0[0], model.v_max)
