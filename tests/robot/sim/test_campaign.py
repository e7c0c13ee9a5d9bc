"""The robot accuracy campaign: randomized trials, the summary keys, the JSON and PNG."""

import json
import math

import pytest

from planning.errors import InputError
from planning.trajectory import FeedLimits
from robot.sim.campaign import run_campaign, trial_configs
from robot.supervisor import SupervisorLimits

FAST = FeedLimits(
    feed_rate=6e-3, feed_acceleration=60e-3, feed_jerk=600e-3,
    retract_rate=20e-3, retract_acceleration=200e-3, retract_jerk=2000e-3,
)  # fmt: skip
QUICK = dict(
    drill_depth=3e-3, feed=FAST, standoff=3e-3, handeye_poses=10, handeye_frames=3,
    registration_frames=8, fiducials=3, supervisor=SupervisorLimits(dwell_time=0.05),
)  # fmt: skip

KEYS = [
    f"{m}_{s}"
    for m in ("entry_mm", "apex_mm", "angle_deg", "depth_mm")
    for s in ("mean", "sd", "p95", "max")
] + ["depth_stop_violations", "trials"]


def test_two_trials_give_the_summary_keys_and_files(tmp_path, capsys):
    res = run_campaign(trials=2, seed=3, jerk=False, out=tmp_path, progress_bar=True, **QUICK)
    out, err = capsys.readouterr()
    assert out == "" and "robot trials" in err and "2/2" in err  # progress on stderr only
    for k in KEYS:
        assert k in res, k
    assert res["trials"] == 2 and res["measured"] == 2 and res["completed"] == 2
    assert res["depth_stop_violations"] == 0
    assert 0 < res["entry_mm_mean"] < 0.5 and 0 < res["angle_deg_mean"] < 2.0
    assert res["largest_error_source"] in ("tracking", "registration", "handeye", "control")
    assert res["realtime_factor"] > 0 and res["tick_us_median"] > 0
    assert len(res["per_trial"]) == 2 and res["per_trial"][0]["deviation"]["entry_mm"] > 0
    data = json.loads((tmp_path / "campaign_robot.json").read_text())
    assert data["trials"] == 2 and len(data["per_trial"]) == 2
    png = (tmp_path / "campaign_robot_hist.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_trial_configs_are_seeded_and_randomized():
    a = trial_configs(4, seed=7, jerk=0.5)
    b = trial_configs(4, seed=7, jerk=0.5)
    assert [c.seed for c in a] == [c.seed for c in b]
    assert len({c.seed for c in a}) == 4
    entries = [tuple(c.implant.entry) for c in a]
    assert len(set(entries)) == 4  # perturbed plans
    assert all(math.radians(4) <= c.start_angle <= math.radians(12) for c in a)
    assert all(c.motion is not None and not c.motion.is_still for c in a)
    with pytest.raises(InputError, match="jerk"):
        trial_configs(2, seed=1, jerk=1.5)
    with pytest.raises(InputError, match="trials"):
        trial_configs(0, seed=1)


def test_the_served_tip_is_checked_against_the_truth_over_two_processes():
    """Under the realistic model the campaign reports the served tip against the TRUE tip
    and the 95 % coverage of its predicted uncertainty; trials run in two processes."""
    from navigation.sim.error_model import ErrorModel

    res = run_campaign(trials=2, seed=3, jerk=False, errors=ErrorModel.realistic(), workers=2,
                       **QUICK)  # fmt: skip
    assert res["measured"] + res["refused"] == 2
    assert 0.01 < res["display_error_mm_mean"] < res["display_error_mm_p95"] < 1.5
    assert 0.0 <= res["coverage_95_frames"] <= 1.0 and res["guidance_frames"] > 50
    assert 0.02 < res["predicted_rms_mm_mean"] < 1.0
    rows = [r for r in res["per_trial"] if r.get("guidance")]
    assert rows and all("errors_mm" not in r["guidance"] for r in rows)
    from robot.depth_margin import DepthMarginConfig

    for r in rows:  # the stop's margin from the served depth's σ while aligning
        g = r["guidance"]
        assert 0.05 < g["depth_sigma_mm"] < 0.5
        rule = DepthMarginConfig(base_margin=1e-4).margin(g["depth_sigma_mm"] * 1e-3)
        assert g["depth_margin_mm"] == pytest.approx(rule * 1e3, rel=1e-9)


def test_a_budget_needs_an_error_model_and_workers_are_bounded():
    from robot.sim.campaign import run_trials

    with pytest.raises(InputError, match="--budget"):
        run_campaign(trials=1, seed=1, ablation=True)
    with pytest.raises(InputError, match="workers"):
        run_trials([], workers=0)


def test_the_guidance_summary_pools_frames_and_counts_trials_covered_at_the_entry():
    from types import SimpleNamespace

    from robot.sim.campaign import guidance_summary

    def trial(errs, entry, frames, clock):
        g = {"errors_mm": errs, "entry_covered": entry, "coverage_95_frames": frames,
             "predicted_rms_mm_mean": 0.2, "clock_offset": clock}  # fmt: skip
        return SimpleNamespace(guidance=g)

    obs = {"observable": True, "offset_ms": 2.0, "sigma_ms": 1.0, "true_ms": 3.0}
    s = guidance_summary(
        [
            trial([0.1, 0.3], True, 1.0, obs),
            trial([0.2, 0.2, 0.2], False, 0.5, {**obs, "offset_ms": 4.0}),
            trial([], None, math.nan, {}),
        ]
    )
    assert s["display_error_mm_mean"] == pytest.approx(0.2)
    assert s["coverage_95"] == 0.5 and s["coverage_95_frames"] == 0.75
    assert s["guidance_frames"] == 5
    assert s["clock_offset"] == {
        "true_ms": 3.0, "estimate_ms_mean": 3.0, "sigma_ms_mean": 1.0, "trials": 2
    }  # fmt: skip
