"""Anatomical orientation of a view: the LPS letter of a ct direction and the letters on a
view's edges (issue 15: "axis names with mm, and orientation letters").

``ct`` is the DICOM patient frame (:mod:`planning.ct`: +x patient left, +y posterior,
+z superior).  A view that shows the ct direction ``right`` to the screen's right and ``up``
to the screen's top carries ``letter(right)`` on its right edge, ``letter(-right)`` on its
left edge, and so on; its axes are named by the anatomical directions they run between.
Both the offline display (matplotlib) and the live station (the page) use these, so the two
never disagree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import InputError

#: LPS letter of each ct axis direction (+ and −).
LETTERS = {0: ("L", "R"), 1: ("P", "A"), 2: ("S", "I")}
#: The anatomical name of each letter.
NAMES = {"L": "patient left", "R": "patient right", "P": "posterior", "A": "anterior",
         "S": "superior", "I": "inferior"}  # fmt: skip


def letter(direction: ArrayLike) -> str:
    """The LPS letter of the ct axis ``direction`` is closest to (``L``, ``R``, ``P``...)."""
    d = np.asarray(direction, dtype=float)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.any(d):
        raise InputError(field="direction", value=d, expected="a finite non-zero 3-vector")
    i = int(np.argmax(np.abs(d)))
    return LETTERS[i][0 if d[i] > 0 else 1]


@dataclass(frozen=True)
class EdgeLetters:
    """The letters on a view's four edges and the names of its two axes (with mm)."""

    right: str
    left: str
    top: str
    bottom: str

    @classmethod
    def of(cls, right: ArrayLike, up: ArrayLike) -> EdgeLetters:
        """For a view showing ct ``right`` to the screen's right and ct ``up`` upward."""
        r, u = np.asarray(right, dtype=float), np.asarray(up, dtype=float)
        return cls(letter(r), letter(-r), letter(u), letter(-u))

    @property
    def x_axis(self) -> str:
        """E.g. ``patient right ← mm → patient left``."""
        return f"{NAMES[self.left]} ← mm → {NAMES[self.right]}"

    @property
    def y_axis(self) -> str:
        """E.g. ``anterior ← mm → posterior``."""
        return f"{NAMES[self.bottom]} ← mm → {NAMES[self.top]}"


def offset_words(offset: float, normal: ArrayLike) -> str:
    """A signed distance along ``normal`` [m] in words, e.g. ``10.1 mm I`` (never a bare
    sign, which reads against DEPTH's sign on a slice through a downward drill)."""
    if not np.isfinite(offset):
        raise InputError(field="offset", value=offset, expected="a finite distance [m]")
    mm = round(abs(float(offset)) * 1e3, 1)
    if mm == 0.0:
        return "0.0 mm"
    n = np.asarray(normal, dtype=float)
    return f"{mm:.1f} mm {letter(n if offset > 0 else -n)}"


__all__ = ["LETTERS", "NAMES", "EdgeLetters", "letter", "offset_words"]
