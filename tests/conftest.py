"""Shared fixtures.  Tests are seeded; nothing here reads the network or a display.

The suite runs on pytest-xdist (``-n logical --dist loadgroup`` in pyproject.toml).  A module
whose tests share a module- or class-scoped fixture (a fitted model, a campaign's trials, a
browser) runs on one worker, so the fixture is built once, not once per worker; the rest is
spread test by test.  A test's own ``xdist_group`` mark wins."""

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# the tracker's numpy path everywhere (the spawned workers inherit it), so that no process
# pays numba's compilation; the kernel tests (tests/navigation/vision/test_kernels.py,
# tests/navigation/tracking/test_window_kernels.py) switch to the compiled kernels
# themselves, on one worker (their ``xdist_group``), and compare both paths
os.environ.setdefault("DENTNAV_KERNELS", "numpy")
if os.environ.get("PYTEST_XDIST_WORKER"):
    # one xdist worker per core already: BLAS / OpenMP / torch threads on top only oversubscribe
    # the cores (and spin); set before numpy or torch is imported, inherited by subprocesses
    for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

_SHARED_SCOPES = ("module", "class", "package")


def _uses_a_shared_fixture(item: pytest.Item) -> bool:
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    return any(defs and defs[-1].scope in _SHARED_SCOPES for defs in info.name2fixturedefs.values())


def pytest_configure(config: pytest.Config) -> None:
    # xdist registers the mark itself; this keeps ``-p no:xdist`` runs free of the warning
    config.addinivalue_line("markers", "xdist_group(name): run these tests on one xdist worker")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("xdist_group") is None and _uses_a_shared_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
