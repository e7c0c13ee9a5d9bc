"""``dentnav campaign``'s parallel options: ``--workers``' default and the dask engine.

``--scheduler ADDRESS`` runs the robot trials on an existing dask.distributed cluster,
``--dask local`` on a local one of ``--workers`` processes (the optional extra
``pip install 'dentnav[dask]'``); :func:`engine_scope` makes that engine the default of
:func:`robot.sim.parallel.map_trials` for the command (``robot`` is imported only then).
"""

from __future__ import annotations

import argparse
import contextlib
import os
from collections.abc import Iterator

from planning.errors import InputError


def cores() -> int:
    """The cores this process may use (``--workers``' default)."""
    try:
        return max(1, min(len(os.sched_getaffinity(0)), 64))
    except AttributeError:  # not on Linux
        return max(1, min(os.cpu_count() or 1, 64))


def add_engine_arguments(parser: argparse.ArgumentParser) -> None:
    """``--scheduler ADDRESS`` and ``--dask local``."""
    parser.add_argument(
        "--scheduler", default=None, metavar="ADDRESS",
        help="robot mode: run the trials on this dask.distributed scheduler "
        "(tcp://host:8786; pip install 'dentnav[dask]')",
    )  # fmt: skip
    parser.add_argument(
        "--dask", default=None, choices=("local",),
        help="robot mode: run the trials on a local dask cluster of --workers processes",
    )  # fmt: skip


@contextlib.contextmanager
def engine_scope(args: argparse.Namespace) -> Iterator[None]:
    """The dask engine of ``--scheduler`` / ``--dask`` for the command, if any.

    With ``--scheduler`` the cluster sets the parallelism: ``--workers`` is raised to its
    maximum so that every trial is handed to the cluster.

    Raises:
        InputError: ``--scheduler`` or ``--dask`` outside robot mode, or both given.
    """
    scheduler, dask = getattr(args, "scheduler", None), getattr(args, "dask", None)
    if scheduler is None and dask is None:
        yield
        return
    if args.mode != "robot":
        flag = "--scheduler" if scheduler is not None else "--dask"
        raise InputError(field=flag, value=f"--mode {args.mode}", expected="--mode robot")
    from robot.sim.parallel import MAX_WORKERS, Engine, use_engine

    workers = None
    if dask is not None:
        try:
            workers = int(args.workers)
        except (TypeError, ValueError):
            raise InputError(
                field="--workers", value=args.workers, expected=f"an integer 1–{MAX_WORKERS}"
            ) from None
    engine = Engine(workers=workers, scheduler=scheduler, dask_local=dask is not None)
    if scheduler is not None:
        args.workers = str(MAX_WORKERS)
    with use_engine(engine):
        yield
