"""Lazy access to the optional ``torch`` dependency (the ``neural`` extra).

Only the modules that run the network (:mod:`navigation.neural.model`,
:mod:`~navigation.neural.train`, :mod:`~navigation.neural.modelfile`) import torch, and they do it
through :func:`require_torch`, so the rest of ``navigation`` — including the data generator and
the monocular PnP — works without it.
"""

from __future__ import annotations

from types import ModuleType

from planning.errors import DeviceError

INSTALL_HINT = "install the neural extra: pip install 'dentnav[neural]' (CPU torch is enough)"


def require_torch() -> ModuleType:
    """Return the ``torch`` module, or raise :class:`DeviceError` with an install hint."""
    try:
        import torch
    except ImportError as exc:  # pragma: no cover - torch is installed in the test env
        raise DeviceError(
            f"the neural marker recognizer needs torch, which is not installed ({exc}); "
            + INSTALL_HINT
        ) from None
    return torch
