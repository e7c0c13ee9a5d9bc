"""The procedure's predicted TRE against the TRUE target error over seeded simulated worlds.

Each world (the realistic error model: markers as manufactured, the tracker's rig from its own
stereo calibration, 0.1 px centroid noise, CT-segmented beads, the stent reseated, the spread
stent PLM1..4) runs the registration's steps through the product's ProcedureSession on rendered
frames (:mod:`navigation.sim.world_registration`); the truth comes from the world
(:mod:`navigation.sim.procedure_truth`), which the prediction never sees.  The patient frame's
stated bias was measured on other seeds (100–123, :mod:`navigation.sim.world_frame_bias`).
"""

from __future__ import annotations

import numpy as np
import pytest

from navigation.sim.error_model import ErrorModel
from navigation.sim.world import SimWorld
from navigation.sim.world_registration import registration_check
from planning.phantom import PhantomSpec, make_phantom

SEEDS = range(1, 17)


@pytest.fixture(scope="module")
def checks(tmp_path_factory):
    phantom = make_phantom(PhantomSpec(stent="spread", n_fiducials=4, voxel=1e-3))
    out = []
    for seed in SEEDS:
        world = SimWorld.default(seed=seed, phantom=phantom, errors=ErrorModel())
        out.append(registration_check(world, tmp_path_factory.mktemp(f"w{seed}") / "c", seed=seed))
    return out


def test_true_tre_lies_inside_the_predicted_95_bound(checks) -> None:
    inside, inside_fle, true2, pred2 = [], [], [], []
    for c in checks:
        p, t = c["predicted"], c["true"]
        for key in ("entry", "apex"):
            inside.append(t[f"tre_{key}_mm"] <= p[f"tre_{key}_95_mm"])
            # the independent-FLE prediction alone, its 95 % radius at the same ratio
            ratio = p[f"tre_{key}_95_mm"] / p[f"tre_{key}_mm"]
            inside_fle.append(t[f"tre_{key}_mm"] <= ratio * p[f"tre_{key}_fle_mm"])
            true2.append(t[f"tre_{key}_mm"] ** 2)
            pred2.append(p[f"tre_{key}_mm"] ** 2)
    coverage = float(np.mean(inside))
    # 16 worlds × entry and apex (correlated within a world): 90–98 % expected; at most three
    # of the 32 outside, and not all inside with a bound far above the errors (below)
    assert 0.88 <= coverage <= 1.0, coverage
    # the predicted mean square is the true one's order: not over-cautious by more than 2×
    # in RMS, nor short of it (the former prediction was 2–3× short)
    ratio = float(np.mean(true2) / np.mean(pred2))
    assert 0.25 <= ratio <= 1.5, ratio
    # what the shared terms mend: Fitzpatrick's independent-FLE bound misses most of them
    assert float(np.mean(inside_fle)) < 0.5


def test_the_shared_terms_are_reported_and_sum_with_fitzpatrick(checks) -> None:
    for c in checks:
        p = c["predicted"]
        assert set(p["tre_shared"]) == {"digitizer_tip", "patient_marker", "stent_reseat"}
        for key in ("entry", "apex"):
            parts = p[f"tre_{key}_fle_mm"] ** 2 + sum(
                v[f"{key}_mm"] ** 2 for v in p["tre_shared"].values()
            )
            assert p[f"tre_{key}_mm"] == pytest.approx(np.sqrt(parts), rel=1e-9)
            cov = np.asarray(p[f"tre_{key}_cov_mm2"])
            assert np.trace(cov) == pytest.approx(p[f"tre_{key}_mm"] ** 2, rel=1e-9)
            # the 95 % radius of a 3-D error: between 1.96 and 2.80 RMS-per-axis multiples
            assert p[f"tre_{key}_mm"] < p[f"tre_{key}_95_mm"] < 2.0 * p[f"tre_{key}_mm"]
