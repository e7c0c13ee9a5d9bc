import datetime as dt

import pytest

from planning.errors import FileFormatError, InputError
from planning.patient import PatientInfo


def test_fields_and_round_trip():
    p = PatientInfo(" P-001 ", "Doe^Jane", "1980-02-29", "f", "penicillin allergy\nASA 2")
    assert p.patient_id == "P-001" and p.sex == "F"
    assert PatientInfo.from_dict(p.to_dict()) == p
    assert p.age_years == dt.date.today().year - 1980 - (
        (dt.date.today().month, dt.date.today().day) < (2, 29)
    )
    assert PatientInfo("X").age_years is None


def test_repr_hides_identifiers():
    p = PatientInfo("P-001", "Doe^Jane", "1980-02-29")
    assert "Doe" not in repr(p) and "P-001" not in repr(p) and "1980" not in str(p)


@pytest.mark.parametrize(
    ("kw", "pattern"),
    [
        ({"patient_id": ""}, r"patient\.patient_id: got empty, expected a non-empty string"),
        ({"patient_id": "x" * 65}, r"patient\.patient_id: got 65 characters"),
        ({"patient_id": "a\x00b"}, r"patient\.patient_id: got control character"),
        (
            {"patient_id": "P", "birth_date": "1980-13-01"},
            r"patient\.birth_date: got 1980-13-01, expected a date YYYY-MM-DD",
        ),
        ({"patient_id": "P", "birth_date": "2999-01-01"}, r"between 1900-01-01 and today"),
        ({"patient_id": "P", "sex": "X"}, r"patient\.sex: got X, expected one of F, M, O, U"),
        ({"patient_id": "P", "name": 5}, r"patient\.name: got int, expected a string"),
    ],
)
def test_validation(kw, pattern):
    with pytest.raises(InputError, match=pattern):
        PatientInfo(**kw)


def test_from_dict_strict():
    with pytest.raises(FileFormatError, match=r"patient\.dob: got unknown field"):
        PatientInfo.from_dict({"patient_id": "P", "dob": "1980-01-01"})
    with pytest.raises(FileFormatError, match=r"patient\.patient_id: got missing"):
        PatientInfo.from_dict({"name": "x"})
