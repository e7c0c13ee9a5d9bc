"""Paired-point registration of the CT plan to the patient marker (paper F_reg with F_PLM1).

Fiducials PLM1..PLMn are picked in the CT (``ct`` frame) and digitized on the patient
(``patient`` marker frame, eq. 2).  The rigid ``T_ct_patient`` minimising
``Σ ‖p_ct,i − T_ct_patient p_patient,i‖²`` comes from :func:`navigation.markers.rigid.rigid_fit`
(SVD with the reflection guard; Arun 1987, Umeyama 1991).

Figures (SI units):

* FRE of fiducial i: ``‖p_ct,i − T_ct_patient p_patient,i‖`` [m]; ``fre`` is their RMS.
* Predicted TRE (Fitzpatrick, West & Maurer 1998, eq. 46): the RMS target error at ``r``,
  ``TRE²(r) ≈ FLE²/N · (1 + 1/3 Σ_k d_k²/f_k²)``, where ``FLE`` [m] is the RMS (3-D)
  fiducial localisation error, ``d_k`` the distance of ``r`` from the k-th principal axis of
  the CT fiducials (through their centroid) and ``f_k`` the RMS distance of the fiducials
  from that axis.
* ``condition`` = σ₁/σ₂ of the centred CT fiducials: large when they are nearly collinear
  (then the rotation about their line is undetermined).  Three fiducials are always planar,
  which is fine.

:class:`Registration` keeps its inputs, so one misplaced digitization can be replaced
(:meth:`Registration.replace`) without redoing the others.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.rigid import rigid_fit
from planning import se3
from planning.errors import (
    FileAccessError,
    FileFormatError,
    GeometryError,
    InputError,
    RegistrationError,
    ShapeError,
    UnitsError,
)
from planning.se3 import Array

#: Default largest accepted σ₁/σ₂ of the centred fiducials.
DEFAULT_MAX_CONDITION = 50.0
#: Default smallest distance [m] between two fiducials of one set.
DEFAULT_MIN_SEPARATION = 1e-3
#: Coordinates beyond this [m] are taken as a units mistake (mm given where m is expected).
MAX_PLAUSIBLE_COORDINATE = 5.0
#: The largest RMS FRE [m] a registration may have to be used: the procedure's gate
#: (``max_fre`` of ``navigation.procedure.config``) and ``dentnav register``'s default.
DEFAULT_MAX_FRE = 1.0e-3


def collinearity(points: Array) -> float:
    """σ₁/σ₂ of the centred points (N, 3): ∞ for collinear points."""
    sv = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return float(sv[0] / sv[1]) if sv[1] > 0 else math.inf


def predict_tre(fiducials: ArrayLike, target: ArrayLike, fle: float) -> float:
    """Fitzpatrick's predicted RMS TRE [m] at ``target`` (3,) for ``fiducials`` (N, 3) [m]
    and RMS fiducial localisation error ``fle`` [m] (module docstring)."""
    F = se3.as_array(fiducials, (None, 3), "fiducials")
    r = se3.as_array(target, (3,), "target")
    if not (math.isfinite(fle) and fle >= 0):
        raise InputError(field="fle", value=fle, expected="a finite RMS FLE ≥ 0 m")
    n = len(F)
    if n < 3:
        raise GeometryError(field="fiducials", value=f"{n} points", expected="at least 3")
    c = F.mean(axis=0)
    Q = F - c
    _, _, Vt = np.linalg.svd(Q, full_matrices=False)  # rows: principal axes
    # squared distance from axis k: |q|² − (q·v_k)²
    proj = Q @ Vt.T
    f2 = np.mean(np.sum(Q**2, axis=1)[:, None] - proj**2, axis=0)
    if np.any(f2 <= 0):
        raise GeometryError(
            field="fiducials", value="collinear", expected="fiducials spanning a plane"
        )
    q = r - c
    d2 = q @ q - (Vt @ q) ** 2
    return float(fle * math.sqrt((1.0 + np.sum(d2 / f2) / 3.0) / n))


def _check_set(points: Array, name: str, min_separation: float) -> None:
    far = float(np.abs(points).max())
    if far > MAX_PLAUSIBLE_COORDINATE:
        raise UnitsError(
            field=name,
            value=f"coordinate {far:.4g} m",
            expected=f"metres (|x| ≤ {MAX_PLAUSIBLE_COORDINATE:g} m); were mm given?",
        )
    diff = points[:, None] - points[None]
    d2 = np.einsum("ijk,ijk->ij", diff, diff)
    d2[np.diag_indices(len(points))] = np.inf
    k = int(np.argmin(d2))
    i, j = divmod(k, len(points))
    if d2[i, j] < min_separation**2:
        raise GeometryError(
            field=f"{name}[{min(i, j)}] and {name}[{max(i, j)}]",
            value=f"{math.sqrt(d2[i, j]) * 1e3:.3f} mm apart",
            expected=f"distinct fiducials ≥ {min_separation * 1e3:g} mm apart",
        )


def _collinear_error(name: str, cond: float, max_condition: float) -> GeometryError:
    return GeometryError(
        "nearly collinear fiducials",
        field=name,
        value=f"condition σ1/σ2 = {cond:.3g}",
        expected=f"≤ {max_condition:.3g}",
    )


@dataclass(frozen=True)
class Registration:
    """A paired-point registration ``T_ct_patient`` and its quality figures.

    Build with :meth:`fit`.  ``fre_per_fiducial`` [m] and ``fre`` [m] as in the module
    docstring; ``names`` label the fiducials (default ``PLM1``..``PLMn``).
    """

    T_ct_patient: Array
    fre: float
    fre_per_fiducial: Array
    condition: float
    points_ct: Array
    points_patient: Array
    names: tuple[str, ...]
    max_condition: float = DEFAULT_MAX_CONDITION
    min_separation: float = DEFAULT_MIN_SEPARATION
    max_fre: float | None = None

    @classmethod
    def fit(
        cls,
        points_ct: ArrayLike,
        points_patient: ArrayLike,
        names: Sequence[str] | None = None,
        *,
        max_condition: float = DEFAULT_MAX_CONDITION,
        min_separation: float = DEFAULT_MIN_SEPARATION,
        max_fre: float | None = None,
    ) -> Registration:
        """Register CT fiducials (N, 3) [m] to digitized points (N, 3) [m], N ≥ 3.

        Raises :class:`ShapeError` (malformed or mismatched counts), :class:`UnitsError`
        (coordinates look like mm), :class:`GeometryError` (N < 3, duplicate fiducials,
        nearly collinear configuration) and :class:`RegistrationError` when ``max_fre``
        [m] is given and the RMS FRE exceeds it (the worst fiducial is named).
        """
        ct = se3.as_array(points_ct, (None, 3), "points_ct")
        pat = se3.as_array(points_patient, (None, 3), "points_patient")
        if len(ct) != len(pat):
            raise ShapeError(
                field="points_patient",
                value=f"{len(pat)} points",
                expected=f"{len(ct)} points, one per CT fiducial",
            )
        n = len(ct)
        if n < 3:
            raise GeometryError(
                field="fiducials", value=f"{n} pairs", expected="at least 3 fiducial pairs"
            )
        names = tuple(names) if names is not None else tuple(f"PLM{i + 1}" for i in range(n))
        if len(names) != n:
            raise ShapeError(field="names", value=f"{len(names)} names", expected=f"{n}")
        _check_set(ct, "points_ct", min_separation)
        _check_set(pat, "points_patient", min_separation)
        cond = collinearity(ct)
        if not cond <= max_condition:
            raise _collinear_error("points_ct", cond, max_condition)
        fit = rigid_fit(ct, pat, max_condition=math.inf)
        if not fit.condition <= max_condition:  # σ1/σ2 of the centred patient points
            raise _collinear_error("points_patient", fit.condition, max_condition)
        reg = cls(
            fit.T_a_b, fit.rms, fit.residuals, cond, ct, pat, names,
            max_condition, min_separation, max_fre,
        )  # fmt: skip
        if max_fre is not None and fit.rms > max_fre:
            k = reg.worst
            raise RegistrationError(
                f"worst fiducial {names[k]}: {fit.residuals[k] * 1e3:.3f} mm; re-digitize it",
                field="FRE",
                value=f"{fit.rms * 1e3:.3f} mm RMS",
                expected=f"≤ {max_fre * 1e3:.3f} mm",
            )
        return reg

    @property
    def n(self) -> int:
        return len(self.points_ct)

    @property
    def worst(self) -> int:
        """Index of the fiducial with the largest FRE."""
        return int(np.argmax(self.fre_per_fiducial))

    def replace(self, index: int, point_patient: ArrayLike) -> Registration:
        """A new registration with fiducial ``index`` re-digitized at ``point_patient`` [m]."""
        if not isinstance(index, (int, np.integer)) or not -self.n <= index < self.n:
            raise InputError(
                field="index", value=index, expected=f"a fiducial index 0..{self.n - 1}"
            )
        pat = self.points_patient.copy()
        pat[index] = se3.as_array(point_patient, (3,), "point_patient")
        return Registration.fit(
            self.points_ct, pat, self.names,
            max_condition=self.max_condition, min_separation=self.min_separation,
            max_fre=self.max_fre,
        )  # fmt: skip

    def to_ct(self, points_patient: ArrayLike) -> Array:
        """Map patient-frame points (3,) or (N, 3) [m] into ``ct``."""
        return se3.apply(self.T_ct_patient, points_patient)

    def predicted_tre(self, target_ct: ArrayLike, fle: float) -> float:
        """Fitzpatrick's RMS TRE [m] at ``target_ct`` (ct frame) for RMS FLE ``fle`` [m]."""
        return predict_tre(self.points_ct, target_ct, fle)

    def estimated_fle(self) -> float:
        """RMS FLE [m] estimated from the FRE: ``E[FRE²] = (1 − 2/N) FLE²`` (Fitzpatrick 1998,
        eq. 10).  Noisy for few fiducials."""
        return self.fre / math.sqrt(1.0 - 2.0 / self.n)


def register(points_ct: ArrayLike, points_patient: ArrayLike, **options: float) -> Registration:
    """Shorthand for :meth:`Registration.fit`."""
    return Registration.fit(points_ct, points_patient, **options)  # type: ignore[arg-type]


# --- files -------------------------------------------------------------------------------


class NamedPoints(NamedTuple):
    """Points read from a file: ``points`` (N, 3) [m] and their ``names`` as written in the
    file, or ``None`` when the file gives none (then only their order pairs them)."""

    points: Array
    names: tuple[str, ...] | None


#: JSON ``kind`` values whose fiducials :func:`load_named_points` knows where to find.
FIDUCIALS_KIND, PLAN_KIND = "dentnav.fiducials", "dentnav.implant_plan"


def _json_rows(obj: object, path: Path, scale: float) -> tuple[object, object, float]:
    """``(rows, names, scale)`` of a parsed JSON document (see :func:`load_named_points`)."""
    if not isinstance(obj, dict):
        return obj, None, scale
    kind = obj.get("kind")
    if kind == PLAN_KIND or "fiducials_mm" in obj:
        obj = {"points_mm": obj.get("fiducials_mm")}
    elif kind is not None and kind != FIDUCIALS_KIND:
        raise FileFormatError(
            field="kind", value=kind, expected=f"{FIDUCIALS_KIND!r} or {PLAN_KIND!r}", path=path
        )
    units = obj.get("units")
    if units is not None and units not in ("mm", "m"):
        raise FileFormatError(field="units", value=units, expected="'mm' or 'm'", path=path)
    for key, key_scale in (("points_mm", 1e-3), ("points", scale)):
        if key in obj:
            if units is not None:
                key_scale = 1e-3 if units == "mm" else 1.0
            rows = obj[key]
            if isinstance(rows, dict):
                if "names" in obj:
                    raise FileFormatError(
                        field="names",
                        value="given beside named points",
                        expected=f"names either as the keys of {key!r} or as 'names'",
                        path=path,
                    )
                return list(rows.values()), list(rows), key_scale
            return rows, obj.get("names"), key_scale
    if kind is not None or "units" in obj:
        raise FileFormatError(
            field="points_mm", value="missing", expected="the fiducials as 'points_mm'", path=path
        )
    return list(obj.values()), list(obj), scale


def load_named_points(
    path: str | os.PathLike[str], units: str = "mm", *, field: str = "path"
) -> NamedPoints:
    """Read fiducial points and the names the file gives them (``None`` without names).

    Formats: whitespace/comma text of N×3 rows (``#`` comments ignored; an optional leading
    non-numeric column names the point); JSON as a list of ``[x, y, z]``, an object
    ``{"points": [...], "names": [...]}``, an object ``{"PLM1": [x, y, z], ...}``, the
    fiducials file of ``dentnav phantom`` (``{"kind": "dentnav.fiducials", "units": "mm",
    "points_mm": {"PLM1": [x, y, z], ...}}``) or an implant plan (its ``fiducials_mm``).
    ``units`` (``mm`` or ``m``) is the unit of a file that does not say; ``points_mm`` and
    a ``"units"`` key say.

    Raises :class:`FileAccessError` (missing, a directory) and :class:`FileFormatError`
    (empty, not UTF-8 text, not JSON, not N×3 finite numbers, names missing or repeated);
    ``field`` names the file in the first (e.g. the CLI flag that gave it).
    """
    scale = {"mm": 1e-3, "m": 1.0}.get(units)
    if scale is None:
        raise InputError(field="units", value=units, expected="'mm' or 'm'")
    path = Path(path)
    if path.is_dir():
        raise FileAccessError(field=field, value=str(path), expected="a file, not a directory")
    if not path.is_file():
        raise FileAccessError(field=field, value=str(path), expected="an existing file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError("not a text file", path=path) from None
    except OSError as exc:
        raise FileAccessError(f"cannot read {path}: {exc.strerror}") from None
    if not text.strip():
        raise FileFormatError("empty file; expected N×3 points (x y z per row)", path=path)
    names: object = None
    if text.lstrip().startswith(("[", "{")):
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FileFormatError(
                f"invalid JSON ({exc.msg}, line {exc.lineno})", path=path
            ) from None
        rows, names, scale = _json_rows(obj, path, scale)
    else:
        rows, labels = [], []
        for lineno, line in enumerate(text.splitlines(), 1):
            words = line.split("#", 1)[0].replace(",", " ").split()
            if not words:
                continue
            label = None
            if len(words) == 4:
                label, words = words[0], words[1:]
            try:
                rows.append([float(w) for w in words])
            except ValueError:
                raise FileFormatError(
                    field=f"line {lineno}", value=line.strip(), expected="x y z numbers", path=path
                ) from None
            labels.append(label)
        if all(lbl is not None for lbl in labels) and labels:
            names = [str(lbl) for lbl in labels]
        elif any(lbl is not None for lbl in labels):
            k = next(i for i, lbl in enumerate(labels) if lbl is None)
            raise FileFormatError(
                field=f"point {k + 1}",
                value="no name",
                expected="a name on every line or on none",
                path=path,
            )
    try:
        pts = np.asarray(rows, dtype=np.float64)
    except (TypeError, ValueError):
        raise FileFormatError(
            field="points", value=str(rows)[:60], expected="N×3 numbers", path=path
        ) from None
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise FileFormatError(
            field="points", value=f"shape {pts.shape}", expected="N×3 (x y z per row)", path=path
        )
    if not np.all(np.isfinite(pts)):
        raise FileFormatError(field="points", value="NaN/inf", expected="finite numbers", path=path)
    if names is not None:
        if (
            not isinstance(names, list)
            or len(names) != len(pts)
            or not all(isinstance(s, str) and s.strip() for s in names)
        ):
            raise FileFormatError(
                field="names", value=names, expected=f"{len(pts)} strings", path=path
            )
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise FileFormatError(
                field="names", value=f"{dup[0]!r} given twice", expected="unique names", path=path
            )
        names = tuple(names)
    return NamedPoints(pts * scale, names)  # type: ignore[arg-type]


def load_points(path: str | os.PathLike[str], units: str = "mm") -> tuple[Array, tuple[str, ...]]:
    """Read fiducial points: ``(points (N, 3) [m], names)``, names ``PLM1``..``PLMn``
    when the file gives none (formats: :func:`load_named_points`)."""
    pts, names = load_named_points(path, units)
    return pts, names if names is not None else tuple(f"PLM{i + 1}" for i in range(len(pts)))


def pair_by_name(
    names_ct: Sequence[str] | None,
    names_patient: Sequence[str] | None,
    what_ct: str = "CT fiducials",
    what_patient: str = "patient points",
) -> list[int] | None:
    """The index into the patient points of each CT fiducial, matched by name.

    ``None`` when either side has no names (pair by order).  Raises :class:`InputError`
    naming the missing and unexpected names when the two sets differ.
    """
    if names_ct is None or names_patient is None:
        return None
    ct, pat = list(names_ct), list(names_patient)
    if set(ct) != set(pat) or len(ct) != len(pat):
        missing = [n for n in ct if n not in pat]
        extra = [n for n in pat if n not in ct]
        parts = [f"missing {missing}" if missing else "", f"unexpected {extra}" if extra else ""]
        raise InputError(
            "; ".join(p for p in parts if p) or None,
            field=f"{what_patient} names",
            value=pat,
            expected=f"the names of the {what_ct} {ct}",
        )
    return [pat.index(n) for n in ct]
