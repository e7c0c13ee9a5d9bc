"""Campaign trials in parallel (robot.sim.parallel): the same seed gives the same per-trial
results with 1 and 2 worker processes and on a dask.distributed LocalCluster."""

import math

import pytest

from planning.errors import InputError
from robot.sim.campaign import trial_configs
from robot.sim.closed_loop import ClosedLoopTrial
from robot.sim.parallel import Engine, active_engine, default_workers, map_trials, use_engine

#: The cheapest closed-loop trial that still drills: a 2 mm hole in a still jaw, minimal
#: calibration effort, no error budget.
CHEAP = {
    "drill_depth": 2e-3, "motion": False, "jerk": False, "budget": False, "handeye_poses": 10,
    "handeye_frames": 3, "registration_frames": 10, "fiducials": 4, "max_time": 4.0,
}  # fmt: skip


def _square(x: int) -> int:
    return x * x


def _refuse_three(x: int) -> int:
    if x == 3:
        raise InputError(field="trial", value=x, expected="not 3")
    return x


def _figures(cfg) -> dict:
    """A trial's seeded figures (wall-clock timings left out)."""
    res = ClosedLoopTrial(cfg).run()
    d = res.to_dict()
    for key in ("wall_time", "loop_wall_time", "realtime_factor", "tick_us_median"):
        d.pop(key, None)
    return d


def _same(a, b) -> bool:
    """Equal, NaN equal to NaN."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    return a == b


@pytest.fixture(scope="module")
def configs():
    return trial_configs(2, 7, **CHEAP)


@pytest.fixture(scope="module")
def serial(configs):
    return map_trials(_figures, configs, 1)


def test_results_come_back_in_item_order_and_progress_sees_each():
    seen = []
    out = map_trials(_square, list(range(7)), 2, on_result=lambda i, r: seen.append((i, r)))
    assert out == [i * i for i in range(7)]
    assert sorted(seen) == [(i, i * i) for i in range(7)]
    assert map_trials(_square, [], 2) == []
    with pytest.raises(InputError, match=r"trial: got 3, expected not 3"):
        map_trials(_refuse_three, list(range(6)), 2)  # a worker's exception, re-raised here


def test_the_same_seed_gives_the_same_trials_on_one_or_two_processes(configs, serial):
    assert serial[0]["deviation"] is not None  # the trials drilled
    assert not _same(serial[0], serial[1])  # two different trials
    two = map_trials(_figures, configs, 2)
    assert _same(two, serial)


def test_the_same_seed_gives_the_same_trials_on_a_dask_cluster(configs, serial):
    distributed = pytest.importorskip(
        "distributed", reason="dask.distributed not installed (pip install 'dentnav[dask]')"
    )
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with use_engine(Engine(scheduler=cluster.scheduler_address)):
            out = map_trials(_figures, configs)
    assert _same(out, serial)
    # the engine map_trials starts itself (``--dask local``)
    assert map_trials(_square, [1, 2, 3], engine=Engine(workers=2, dask_local=True)) == [1, 4, 9]


def test_engines_and_their_errors():
    assert Engine().n_workers == default_workers() >= 1
    assert Engine(workers=2, dask_local=True).describe() == "dask-local:2"
    assert Engine(scheduler="tcp://h:8786").describe() == "dask:tcp://h:8786"
    with use_engine(Engine(workers=1)) as e:
        assert active_engine() is e
    assert active_engine() is None
    with pytest.raises(InputError, match=r"--workers: got 0, expected an integer 1–64"):
        Engine(workers=0)
    with pytest.raises(InputError, match=r"--scheduler: got , expected an address"):
        Engine(scheduler="")
    with pytest.raises(InputError, match=r"--dask local: got with --scheduler"):
        Engine(scheduler="tcp://h:8786", dask_local=True)
