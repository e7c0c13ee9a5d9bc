"""An append-only journal of checksummed JSON entries, one file each (the case's storage).

Entry ``n`` is the file ``000n-<step>.json`` holding ``seq``, ``step``, ``time``,
``result``, ``revisions`` and the SHA-256 of the canonical JSON of those fields.
Appending writes the next file atomically (temp file, fsync, rename —
:mod:`planning.atomic`) under an exclusive ``flock`` and refuses when another process
appended meanwhile; an existing entry is never rewritten.  A SIGKILL at any point
leaves the journal with every entry whose append returned, plus at worst a hidden
temp file, which is ignored (and reported).

Loading verifies numbering, names and checksums; the first bad file raises a
:class:`CaseError` naming it.  Only an explicit ``recover=True`` moves the bad file
and every later one into ``quarantine/<time>/`` (never deleted) and returns the
entries before it.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import os
import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from planning.atomic import PRIVATE, atomic_write_json
from planning.errors import CaseError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

DIR_MODE = 0o700
LOCK = ".lock"
_NAME = re.compile(r"^(\d{6})-([a-z0-9_]+)\.json$")
_KEYS = ("seq", "step", "time", "result", "revisions", "sha256")


def digest(body: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON (sorted keys, no spaces) of ``body``."""
    canon = json.dumps(
        body, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    )
    return hashlib.sha256(canon.encode("utf-8")).hexdigest()


def now() -> str:
    """UTC time stamp, ISO 8601 with milliseconds."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def mkdir_private(path: Path) -> None:
    """Create ``path`` (and parents) readable by the owner only (0700, whatever the umask)."""
    path.mkdir(mode=DIR_MODE, parents=True, exist_ok=True)
    os.chmod(path, DIR_MODE)


def read_json(path: Path) -> Any:
    """Parse a JSON file; unreadable or truncated files raise :class:`CaseError` naming it."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CaseError(f"cannot read {path}: {exc.strerror}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CaseError(
            field=str(path),
            value=f"truncated or corrupted ({exc})",
            expected="valid JSON (the file was left untouched)",
        ) from None


@dataclass(frozen=True)
class Entry:
    """One journal entry: a completed step (or a record) and its result."""

    seq: int
    step: str
    time: str
    result: dict[str, Any]
    revisions: dict[str, int]
    file: Path


class Journal:
    """The entries in ``directory`` (created 0700 by :meth:`create`)."""

    def __init__(self, directory: Path, lock_dir: Path | None = None) -> None:
        self.directory = Path(directory)
        self.lock_path = (lock_dir or self.directory) / LOCK
        self.entries: list[Entry] = []
        self.warnings: list[str] = []

    def create(self) -> None:
        mkdir_private(self.directory)

    def _scan(self) -> list[tuple[int, str, Path]]:
        if not self.directory.is_dir():
            raise CaseError(
                field=str(self.directory), value="missing", expected="the case's journal directory"
            )
        out = []
        for p in sorted(self.directory.iterdir()):
            m = _NAME.match(p.name)
            if m:
                out.append((int(m.group(1)), m.group(2), p))
            elif p.name.startswith("."):
                self.warnings.append(
                    f"leftover temporary file {p.name} ignored (interrupted write)"
                )
            else:
                self.warnings.append(f"unexpected file {p.name} in the journal ignored")
        return out

    def load(self, apply: Callable[[Entry], None], recover: bool = False) -> list[str]:
        """Read every entry in order, passing each to ``apply`` (which may raise
        :class:`CaseError` when it does not fit the ones before).  Returns the
        quarantine messages (empty unless ``recover`` set something aside)."""
        files = self._scan()
        for n, (seq, step, path) in enumerate(files):
            try:
                if seq != n + 1:
                    raise CaseError(
                        field=str(path),
                        value=f"entry {seq}",
                        expected=f"entry {n + 1} (journal entries missing or duplicated)",
                    )
                entry = self._read(path, seq, step)
                apply(entry)
            except CaseError as exc:
                if not recover:
                    raise CaseError(
                        f"{exc}; the case was left untouched: restore the file or reopen "
                        "with recover=True to set it and later entries aside"
                    ) from None
                return [self._quarantine([p for _, _, p in files[n:]], str(exc))]
            self.entries.append(entry)
        return []

    @staticmethod
    def _read(path: Path, seq: int, step: str) -> Entry:
        doc = read_json(path)
        if not isinstance(doc, dict) or sorted(doc) != sorted(_KEYS):
            raise CaseError(field=str(path), value="wrong fields", expected=", ".join(_KEYS))
        body = {k: doc[k] for k in _KEYS if k != "sha256"}
        if digest(body) != doc["sha256"]:
            raise CaseError(
                field=str(path),
                value="checksum mismatch",
                expected="an intact journal entry (file altered or damaged)",
            )
        if doc["seq"] != seq or doc["step"] != step:
            raise CaseError(
                field=str(path),
                value=(doc["seq"], doc["step"]),
                expected=f"entry {seq} of step {step} as its name says",
            )
        return Entry(seq, step, doc["time"], doc["result"], doc["revisions"], path)

    def _quarantine(self, paths: list[Path], reason: str) -> str:
        target = self.directory.parent / "quarantine" / now().replace(":", "")
        mkdir_private(target)
        for p in paths:
            os.rename(p, target / p.name)
        return (
            f"{len(paths)} journal file(s) from {paths[0].name} set aside in "
            f"{target.relative_to(self.directory.parent)} ({reason})"
        )

    @contextlib.contextmanager
    def locked(self) -> Iterator[None]:
        """Exclusive lock; refuses when the journal on disk differs from the loaded one."""
        fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, PRIVATE)
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX)
            on_disk = sum(1 for f in os.listdir(self.directory) if _NAME.match(f))
            if on_disk != len(self.entries):
                raise CaseError(
                    field=str(self.directory),
                    value=f"{on_disk} entries on disk, {len(self.entries)} loaded",
                    expected="no other process writing this case (reopen it)",
                )
            yield
        finally:
            os.close(fd)

    def append(self, step: str, result: dict[str, Any], revisions: dict[str, int]) -> Entry:
        """Write the next entry atomically and return it (on disk when this returns).
        Temp files left by an interrupted earlier write are removed (under the lock no
        other write can be in progress; they were never entries)."""
        with self.locked():
            for p in self.directory.glob(".*.json.*.tmp"):
                if _NAME.match(p.name[1:].split(".json.")[0] + ".json"):
                    p.unlink()
            seq = len(self.entries) + 1
            body = {
                "seq": seq,
                "step": step,
                "time": now(),
                "result": result,
                "revisions": revisions,
            }
            path = self.directory / f"{seq:06d}-{step}.json"
            atomic_write_json(path, {**body, "sha256": digest(body)}, PRIVATE)
        entry = Entry(seq, step, body["time"], result, revisions, path)
        self.entries.append(entry)
        return entry
