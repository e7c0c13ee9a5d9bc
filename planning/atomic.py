"""Atomic file writes: nothing half-written, ever.

Data is written to a temporary file in the destination directory, flushed and
``fsync``-ed, then renamed over the destination with :func:`os.replace` (atomic
on POSIX), and the directory is ``fsync``-ed so the rename survives a crash.
A reader sees either the old file or the new one, never a mix.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from planning.errors import FileAccessError

#: Mode of files holding patient data: readable and writable by the owner only.
PRIVATE = 0o600
#: Mode of ordinary output files.
PUBLIC = 0o644


def _fsync_dir(directory: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, mode: int = PUBLIC) -> Path:
    """Write ``data`` to ``path`` atomically with permission bits ``mode``."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise FileAccessError(
            field="path", value=str(path), expected="a path in an existing directory"
        )
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise FileAccessError(f"cannot write in {directory}: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), mode)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise FileAccessError(f"cannot write {path}: {exc.strerror}") from None
    _fsync_dir(directory)
    return path


def atomic_write_text(path: str | os.PathLike[str], text: str, mode: int = PUBLIC) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"), mode)


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays (recursively) turned into plain JSON types and
    non-finite floats into ``None`` (what :func:`atomic_write_json` accepts)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def atomic_write_json(path: str | os.PathLike[str], obj: Any, mode: int = PUBLIC) -> Path:
    """Serialise ``obj`` as indented JSON and write it atomically (NaN refused)."""
    try:
        text = json.dumps(obj, indent=2, allow_nan=False, sort_keys=False)
    except ValueError as exc:
        raise FileAccessError(f"refusing to write {path}: {exc}") from None
    return atomic_write_text(path, text + "\n", mode)
