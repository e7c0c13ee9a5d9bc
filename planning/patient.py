"""Patient information, procedure step 2 of the paper (IV).

Identifiers never reach logs: :class:`PatientInfo` hides its fields from ``repr``
so an accidental ``log.info("%r", patient)`` prints nothing identifying, and the
case logs a pseudonymous case id instead.
"""

from __future__ import annotations

import datetime as _dt
import unicodedata
from dataclasses import dataclass, field
from typing import Any

from planning import _fields as F
from planning.errors import InputError

SEXES = ("F", "M", "O", "U")  #: DICOM PatientSex values (O other, U unknown)
FIELDS = ("patient_id", "name", "birth_date", "sex", "notes")


def _clean(
    value: Any, path: str, max_len: int, required: bool = False, multiline: bool = False
) -> str:
    s = F.text(value, path, max_len, allow_empty=not required)
    bad = [c for c in s if unicodedata.category(c) == "Cc" and not (multiline and c in "\n\t")]
    if bad:
        raise InputError(
            field=path, value=f"control character {bad[0]!r}", expected="printable text"
        )
    return s.strip() if not multiline else s


@dataclass(frozen=True)
class PatientInfo:
    """Who is being operated on.

    Attributes
    ----------
    patient_id: the clinic's identifier (1–64 printable characters, required).
    name: full name (may be empty for an anonymised case).
    birth_date: ISO ``YYYY-MM-DD`` or ``""``.
    sex: one of ``F``, ``M``, ``O`` (other), ``U`` (unknown).
    notes: free text (allergies, medication, remarks), up to 4000 characters.
    """

    patient_id: str = field(repr=False)
    name: str = field(default="", repr=False)
    birth_date: str = field(default="", repr=False)
    sex: str = field(default="U", repr=False)
    notes: str = field(default="", repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "patient_id", _clean(self.patient_id, "patient.patient_id", 64, required=True)
        )
        object.__setattr__(self, "name", _clean(self.name, "patient.name", 128))
        object.__setattr__(self, "notes", _clean(self.notes, "patient.notes", 4000, multiline=True))
        sex = _clean(self.sex, "patient.sex", 16).upper()
        if sex not in SEXES:
            raise InputError(field="patient.sex", value=self.sex, expected="one of F, M, O, U")
        object.__setattr__(self, "sex", sex)
        bd = _clean(self.birth_date, "patient.birth_date", 10)
        if bd:
            try:
                day = _dt.date.fromisoformat(bd)
            except ValueError:
                raise InputError(
                    field="patient.birth_date", value=bd, expected="a date YYYY-MM-DD"
                ) from None
            if len(bd) != 10 or not (_dt.date(1900, 1, 1) <= day <= _dt.date.today()):
                raise InputError(
                    field="patient.birth_date",
                    value=bd,
                    expected="a date YYYY-MM-DD between 1900-01-01 and today",
                )
        object.__setattr__(self, "birth_date", bd)

    def __repr__(self) -> str:  # no identifiers in logs or tracebacks
        return "PatientInfo(<redacted>)"

    def to_dict(self) -> dict[str, str]:
        return {k: getattr(self, k) for k in FIELDS}

    @staticmethod
    def from_dict(d: Any, path: str = "patient") -> PatientInfo:
        d = F.mapping(d, path)
        F.check_keys(d, path, ("patient_id",), FIELDS[1:])
        return PatientInfo(**{k: d[k] for k in FIELDS if k in d})

    @property
    def age_years(self) -> int | None:
        """Age today in whole years, ``None`` without a birth date."""
        if not self.birth_date:
            return None
        b, t = _dt.date.fromisoformat(self.birth_date), _dt.date.today()
        return t.year - b.year - ((t.month, t.day) < (b.month, b.day))
