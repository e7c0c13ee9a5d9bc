"""Campaign trials in parallel: over local processes, or on a dask.distributed cluster.

:func:`map_trials` runs ``fn(item)`` for every item and returns the results **in the items'
order**, whatever ran where and finished when.  Campaigns seed each trial from ``(seed,
index)`` alone when they draw its config (:func:`robot.sim.campaign.trial_configs`,
:func:`robot.sim.fault_campaign.draw_scenarios`), and a trial reads nothing else random, so
a campaign's per-trial results are the same with 1 worker, N workers or a cluster.

Engines (:class:`Engine`):

- ``workers = 1`` — in this process, one after the other (no pickling);
- ``workers > 1`` — a :class:`concurrent.futures.ProcessPoolExecutor` of that many processes
  (``spawn``: a fresh interpreter each, nothing inherited from the caller — no PyBullet
  connection, no solver state);
- ``scheduler = "tcp://host:8786"`` — an existing dask.distributed cluster (the optional
  extra ``pip install dentnav[dask]``; the workers need dentnav installed too);
- ``dask_local = True`` — a :class:`distributed.LocalCluster` of ``workers`` processes, one
  thread each, started for the call and closed after it.

``workers = None`` means all cores (:func:`default_workers`).  The engine is passed
explicitly, or set for a block with :func:`use_engine` (how ``dentnav campaign --dask`` /
``--scheduler`` reach the campaigns' own calls of :func:`map_trials`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TypeVar

from planning.errors import DentnavError, InputError

T = TypeVar("T")
R = TypeVar("R")

#: The most local worker processes accepted.
MAX_WORKERS = 64


def default_workers() -> int:
    """All cores this process may use (``os.sched_getaffinity`` where it exists)."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(n, MAX_WORKERS))


@dataclasses.dataclass(frozen=True)
class Engine:
    """Where trials run (module docstring).

    workers: local processes (``None``: all cores); with ``dask_local`` the cluster's size;
        ignored with ``scheduler``.
    scheduler: address of a running dask.distributed scheduler.
    dask_local: start a local dask cluster of ``workers`` processes for each call.
    """

    workers: int | None = None
    scheduler: str | None = None
    dask_local: bool = False

    def __post_init__(self) -> None:
        w = self.workers
        if w is not None and (
            isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= MAX_WORKERS
        ):
            raise InputError(field="--workers", value=w, expected=f"an integer 1–{MAX_WORKERS}")
        if self.scheduler is not None and (
            not isinstance(self.scheduler, str) or not self.scheduler
        ):
            raise InputError(
                field="--scheduler",
                value=self.scheduler,
                expected="an address such as tcp://host:8786",
            )
        if self.scheduler is not None and self.dask_local:
            raise InputError(
                field="--dask local", value="with --scheduler", expected="one dask engine"
            )

    @property
    def uses_dask(self) -> bool:
        return self.scheduler is not None or self.dask_local

    @property
    def n_workers(self) -> int:
        """The local process count (all cores for ``None``)."""
        return default_workers() if self.workers is None else self.workers

    def describe(self) -> str:
        """``"processes:2"``, ``"dask-local:2"`` or ``"dask:tcp://..."`` (for reports)."""
        if self.scheduler is not None:
            return f"dask:{self.scheduler}"
        if self.dask_local:
            return f"dask-local:{self.n_workers}"
        return f"processes:{self.n_workers}"


_ACTIVE: list[Engine] = []


@contextlib.contextmanager
def use_engine(engine: Engine) -> Iterator[Engine]:
    """Make ``engine`` the default of :func:`map_trials` inside the block."""
    _ACTIVE.append(engine)
    try:
        yield engine
    finally:
        _ACTIVE.pop()


def active_engine() -> Engine | None:
    """The engine set by the innermost :func:`use_engine`, or ``None``."""
    return _ACTIVE[-1] if _ACTIVE else None


def map_trials(
    fn: Callable[[T], R],
    items: Sequence[T],
    workers: int | None = None,
    *,
    engine: Engine | None = None,
    on_result: Callable[[int, R], None] | None = None,
) -> list[R]:
    """``[fn(item) for item in items]``, run on ``engine`` (default: the :func:`use_engine`
    block's, else local processes — ``workers`` of them, all cores for ``None``).

    ``fn`` and the items must pickle (a module-level function; for a remote cluster the
    workers must import it).  ``on_result(index, result)`` is called in this process as each
    trial finishes (progress), in completion order; the returned list is in item order.

    Raises:
        InputError: a bad worker count or engine.
        DentnavError: dask requested but not installed.
        Any exception ``fn`` raises (the first to finish; the queued trials are cancelled).
    """
    items = list(items)
    if engine is None:
        engine = active_engine()
        if engine is None:
            engine = Engine(workers=workers)
        elif not engine.uses_dask and workers is not None and engine.workers is None:
            engine = dataclasses.replace(engine, workers=workers)
    if not items:
        return []
    if engine.uses_dask:
        return _map_dask(fn, items, engine, on_result)
    n = min(engine.n_workers, len(items))
    if n <= 1:
        out = []
        for i, item in enumerate(items):
            out.append(fn(item))
            if on_result is not None:
                on_result(i, out[-1])
        return out
    results: dict[int, R] = {}
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(n, mp_context=ctx) as ex:
        futures = {ex.submit(fn, item): i for i, item in enumerate(items)}
        try:
            for fut in as_completed(futures):
                i = futures[fut]
                results[i] = fut.result()
                if on_result is not None:
                    on_result(i, results[i])
        except BaseException:
            for fut in futures:  # a failed trial: do not wait for the queued ones
                fut.cancel()
            raise
    return [results[i] for i in range(len(items))]


def _map_dask(
    fn: Callable[[T], R], items: list[T], engine: Engine, on_result: Callable[[int, R], None] | None
) -> list[R]:
    try:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
    except ImportError as exc:
        raise DentnavError(
            f"dask.distributed is not installed ({exc}): pip install 'dentnav[dask]'"
        ) from None
    with contextlib.ExitStack() as stack:
        if engine.dask_local:
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=engine.n_workers, threads_per_worker=1, processes=True,
                    dashboard_address=None,
                )
            )  # fmt: skip
            client = stack.enter_context(Client(cluster))
        else:
            client = stack.enter_context(Client(engine.scheduler))
        futures = client.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        results: dict[int, R] = {}
        for fut in dask_completed(futures):
            i = index[fut.key]
            results[i] = fut.result()
            if on_result is not None:
                on_result(i, results[i])
    return [results[i] for i in range(len(items))]


__all__ = [
    "MAX_WORKERS",
    "Engine",
    "active_engine",
    "default_workers",
    "map_trials",
    "use_engine",
]
