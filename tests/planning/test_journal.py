import json

import pytest

from planning.errors import CaseError
from planning.journal import Journal, digest


def fresh(tmp_path):
    j = Journal(tmp_path / "journal", tmp_path)
    j.create()
    return j


def test_append_and_load(tmp_path):
    j = fresh(tmp_path)
    j.append("install_patient_marker", {}, {})
    j.append("recognise_patient_marker", {"marker": "T"}, {"install_patient_marker": 1})
    seen = []
    again = Journal(tmp_path / "journal", tmp_path)
    assert again.load(seen.append) == []
    assert [e.seq for e in seen] == [1, 2] and again.entries[1].result == {"marker": "T"}
    doc = json.loads(again.entries[1].file.read_text())
    assert doc["sha256"] == digest({k: doc[k] for k in doc if k != "sha256"})


def test_digest_is_canonical():
    assert digest({"a": 1, "b": [1, 2]}) == digest({"b": [1, 2], "a": 1})
    assert digest({"a": 1}) != digest({"a": 2})


def test_leftovers_reported_then_cleaned(tmp_path):
    j = fresh(tmp_path)
    j.append("install_patient_marker", {}, {})
    (tmp_path / "journal" / ".000002-record.json.abc123.tmp").write_text('{"seq": 2')
    (tmp_path / "journal" / "notes.txt").write_text("hi")
    again = Journal(tmp_path / "journal", tmp_path)
    again.load(lambda e: None)
    assert any("leftover temporary file" in w for w in again.warnings)
    assert any("unexpected file notes.txt" in w for w in again.warnings)
    again.append("patient_information", {"patient_id": "P"}, {})
    assert not list((tmp_path / "journal").glob(".*.tmp"))
    assert (tmp_path / "journal" / "notes.txt").exists()  # not ours: never removed


def test_wrong_fields_and_apply_refusal(tmp_path):
    j = fresh(tmp_path)
    e = j.append("install_patient_marker", {}, {})
    doc = json.loads(e.file.read_text())
    del doc["revisions"]
    e.file.write_text(json.dumps(doc))
    with pytest.raises(CaseError, match=r"000001-install_patient_marker\.json: got wrong fields"):
        Journal(tmp_path / "journal", tmp_path).load(lambda e: None)
    j2 = fresh(tmp_path / "b")

    def refuse(entry):
        raise CaseError(field=str(entry.file), value="nope", expected="ok")

    j2.append("install_patient_marker", {}, {})
    with pytest.raises(CaseError, match=r"got nope, expected ok.*left untouched"):
        Journal(tmp_path / "b" / "journal", tmp_path / "b").load(refuse)


def test_renamed_entry_detected(tmp_path):
    j = fresh(tmp_path)
    e = j.append("install_patient_marker", {}, {})
    e.file.rename(e.file.with_name("000001-registration.json"))
    with pytest.raises(CaseError, match=r"expected entry 1 of step registration as its name says"):
        Journal(tmp_path / "journal", tmp_path).load(lambda e: None)


def test_missing_journal_directory(tmp_path):
    with pytest.raises(CaseError, match=r"journal: got missing"):
        Journal(tmp_path / "journal", tmp_path).load(lambda e: None)


def test_unreadable_entry(tmp_path):
    j = fresh(tmp_path)
    (tmp_path / "journal" / "000001-install_patient_marker.json").mkdir()
    with pytest.raises(CaseError, match=r"cannot read .*000001-install_patient_marker\.json"):
        j.load(lambda e: None)
