"""Compiled kernels of the tracker's per-pair hot path (numba), and the switch between
them and the numpy path.

The windowed tracker (:mod:`navigation.tracking.windowed`) pays a few hundred small numpy
calls per stereo pair, each a microsecond or two of dispatch: the arithmetic is a few
thousand pixels and a few dozen spots.  With numba installed (the ``speed`` extra) compiled
kernels do the same work in one call each:

* the spot detection inside windows and the full frame's per-component sums
  (:mod:`navigation.vision.blob_kernels`; the full frame's threshold and labelling stay
  with ``cv2``);
* the tracking mode's prediction, association and pairs
  (:mod:`navigation.tracking.window_kernels`) and its fits, gates and refit
  (:mod:`navigation.tracking.fit_kernels`).

This module is the switch between them and the numpy path, and their decorator
(:func:`jit`).

Same numbers.  Each kernel is its numpy twin's arithmetic: the spots to the last bit,
points and poses to rounding (the tests assert 1e-9 px, 1e-12 m and 1e-9); only the
order of the windows' blobs differs (it is unspecified).

Switch.  ``DENTNAV_KERNELS=numpy`` (environment, read at import) forces the numpy path,
``numba`` requires the kernels (an :class:`ImportError` without numba); unset, the
kernels are used when numba imports.  :func:`set_backend` switches at run time (tests
run both paths), :func:`backend` says which is in use, :func:`warm_up` compiles every
kernel (``cache=True``: once per machine, then loaded from ``__pycache__``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from planning.errors import InputError

try:
    import numba

    HAVE_NUMBA = True
except ImportError:  # the numpy path
    numba = None
    HAVE_NUMBA = False

_BACKENDS = ("numpy", "numba")
_WARMERS: list[Callable[[], None]] = []


def _initial() -> str:
    want = os.environ.get("DENTNAV_KERNELS", "").strip().lower()
    if want not in ("", *_BACKENDS):
        raise InputError(field="DENTNAV_KERNELS", value=want, expected="'numpy' or 'numba'")
    if want == "numba" and not HAVE_NUMBA:
        raise ImportError(
            "DENTNAV_KERNELS=numba but numba is not installed (pip install dentnav[speed])"
        )
    if want == "numpy":
        return "numpy"
    return "numba" if HAVE_NUMBA else "numpy"


_STATE = {"numba": _initial() == "numba"}


def backend() -> str:
    """``"numba"`` when the compiled kernels are in use, else ``"numpy"``."""
    return "numba" if _STATE["numba"] else "numpy"


def enabled() -> bool:
    """Whether the compiled kernels are in use (read on every call: cheap)."""
    return _STATE["numba"]


def set_backend(name: str) -> str:
    """Use the ``"numba"`` kernels or the ``"numpy"`` path from now on; returns the previous
    backend.  Raises :class:`ImportError` for ``"numba"`` without numba."""
    if name not in _BACKENDS:
        raise InputError(field="backend", value=name, expected="'numpy' or 'numba'")
    if name == "numba" and not HAVE_NUMBA:
        raise ImportError("numba is not installed (pip install dentnav[speed])")
    before = backend()
    _STATE["numba"] = name == "numba"
    return before


def jit(fn: Callable[..., Any] | None = None, *, inline: bool = False) -> Any:
    """``numba.njit(cache=True, error_model="numpy")`` when numba imports (``inline``: inlined into its callers,
    for the small helpers called per pixel); the plain function otherwise (never called
    then: the callers take the numpy path)."""
    if fn is None:
        return lambda f: jit(f, inline=inline)
    if numba is None:
        return fn
    # error_model="numpy": a division by zero gives inf / NaN as numpy's, not an exception
    return numba.njit(cache=True, error_model="numpy", inline="always" if inline else "never")(fn)


def register_warm_up(fn: Callable[[], None]) -> Callable[[], None]:
    """Register a function that calls kernels once on small inputs (:func:`warm_up`)."""
    _WARMERS.append(fn)
    return fn


def warm_up() -> str:
    """Compile (or load from the cache) every kernel when they are in use, so that no
    timing counts the JIT (the kernels of the modules imported so far: the tracker's
    register theirs on import); returns :func:`backend`."""
    if enabled():
        for fn in _WARMERS:
            fn()
    return backend()


__all__ = [
    "HAVE_NUMBA",
    "backend",
    "enabled",
    "jit",
    "register_warm_up",
    "set_backend",
    "warm_up",
]
