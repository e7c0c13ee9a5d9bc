"""``dentnav campaign``'s parallel options: ``--dask local`` / ``--scheduler`` make the dask
engine the default of robot.sim.parallel.map_trials for the robot campaign; misuse is one
line and exit 2."""

from __future__ import annotations

import json
import sys
import types

import pytest

from dentnav.cli import main
from dentnav.cli._parallel import cores
from robot.sim.parallel import Engine, active_engine


@pytest.fixture
def fake_campaign(monkeypatch):
    seen = {}

    def run_campaign(trials, seed, **options):
        seen["engine"] = active_engine()
        return {"depth_stop_violations": 0, "trials": trials}

    fake = types.ModuleType("robot.sim.campaign")
    fake.run_campaign = run_campaign
    monkeypatch.setitem(sys.modules, "robot.sim.campaign", fake)
    return seen


def test_dask_local_runs_the_robot_campaign_on_a_local_cluster(fake_campaign, capsys):
    argv = ["campaign", "--mode", "robot", "--trials", "2", "--json", "--dask", "local",
            "--workers", "2"]  # fmt: skip
    assert main(argv) == 0
    assert fake_campaign["engine"] == Engine(workers=2, dask_local=True)
    assert json.loads(capsys.readouterr().out)["trials"] == 2
    assert active_engine() is None  # only for the command


def test_a_scheduler_address_is_the_engine(fake_campaign, capsys):
    argv = ["campaign", "--mode", "robot", "--trials", "2", "--json", "--scheduler",
            "tcp://127.0.0.1:8786"]  # fmt: skip
    assert main(argv) == 0
    assert fake_campaign["engine"] == Engine(scheduler="tcp://127.0.0.1:8786")
    capsys.readouterr()


def test_no_dask_option_no_engine(fake_campaign, capsys):
    assert main(["campaign", "--mode", "robot", "--trials", "1", "--json"]) == 0
    assert fake_campaign["engine"] is None and cores() >= 1
    capsys.readouterr()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--dask", "local"], "--dask: got --mode freehand, expected --mode robot"),
        (["--scheduler", "tcp://h:1"], "--scheduler: got --mode freehand, expected --mode robot"),
        (["--mode", "robot", "--dask", "local", "--scheduler", "tcp://h:1"],
         "--dask local: got with --scheduler, expected one dask engine"),
        (["--mode", "robot", "--dask", "local", "--workers", "two"],
         "--workers: got two, expected an integer 1–64"),
        (["--mode", "robot", "--dask", "local", "--workers", "0"],
         "--workers: got 0, expected an integer 1–64"),
    ],
)  # fmt: skip
def test_misuse_is_one_line_and_exit_2(argv, message, capsys, fake_campaign):
    assert main(["campaign", "--trials", "1", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert "engine" not in fake_campaign
