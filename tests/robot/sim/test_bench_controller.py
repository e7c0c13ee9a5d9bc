"""``dentnav bench controller``: JSON keys, same problem for pink, bad input."""

import json

import pytest

from dentnav.cli import main
from planning.errors import InputError
from robot.sim.bench_controller import run_benchmark


def test_cli_json_keys(capsys):
    assert main(["bench", "controller", "--ticks", "150", "--pink-ticks", "20", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in (
        "tick_us_median",
        "tick_us_p95",
        "pink_daqp_us_median",
        "pink_osqp_us_median",
        "pink_daqp_ratio",
        "pink_osqp_ratio",
    ):
        assert out[key] > 0, key
    assert out["tick_us_p95"] >= out["tick_us_median"]
    assert out["pink_daqp_ratio"] == pytest.approx(
        out["pink_daqp_us_median"] / out["tick_us_median"]
    )
    assert out["solver_ok_fraction"] == 1.0
    # pink solves the same problem: its commands stay close to ours (rad/s)
    assert out["pink_daqp_dq_diff_median"] < 0.05


def test_bad_tick_count():
    with pytest.raises(InputError, match="ticks"):
        run_benchmark(10)
    assert main(["bench", "controller", "--ticks", "10"]) == 2
