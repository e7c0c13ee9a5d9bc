"""``dentnav train recognizer``: a tiny run writes a loadable, versioned weights file."""

import json

import pytest

pytest.importorskip("torch")

from dentnav.cli import main
from navigation.neural.modelfile import MODEL_VERSION, load_weights


def test_train_tiny(tmp_path, capsys):
    out = tmp_path / "w.pt"
    args = ["train", "recognizer", "--out", str(out), "--epochs", "1", "--samples", "300"]
    assert main([*args, "--threads", "1", "--quiet", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["markers"] == ["T", "L", "Seven"] and summary["epochs"] == 1
    assert {"full_markers", "one_led_hidden", "stray_clusters_4plus"} <= set(summary["validation"])
    loaded = load_weights(out)
    assert loaded.metadata["train_config"]["samples_per_epoch"] == 300


def test_train_writes_into_missing_directory_fails(tmp_path, capsys):
    out = tmp_path / "no" / "such" / "w.pt"
    args = ["train", "recognizer", "--out", str(out), "--epochs", "1", "--samples", "100"]
    assert main([*args, "--threads", "1", "--quiet"]) == 2
    assert "existing directory" in capsys.readouterr().err


def test_model_version_is_positive():
    assert MODEL_VERSION >= 1


def _one_error(capsys):
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dentnav: error: ") and "Traceback" not in err
    return lines[0]


def test_untrained_model_warns_on_stderr(tmp_path, capsys):
    out = tmp_path / "w.pt"
    args = ["train", "recognizer", "--out", str(out), "--epochs", "1", "--samples", "300"]
    assert main([*args, "--threads", "1", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "dentnav: warning: held-out class accuracy 0." in err and "--epochs" in err
    assert out.exists()


def test_non_utf8_marker_file(tmp_path, capsys):
    bad = tmp_path / "m.json"
    bad.write_bytes(b"\xff\xfe")
    args = ["train", "recognizer", "--out", str(tmp_path / "w.pt"), "--markers", str(bad)]
    assert main([*args, "--quiet"]) == 2
    assert "m.json: not UTF-8 text" in _one_error(capsys)
    assert not (tmp_path / "w.pt").exists()


@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--epochs", "0"),
        ("--epochs", "-2"),
        ("--samples", "0"),
        ("--threads", "0"),
        ("--seed", "-1"),
    ],
)
def test_bad_counts(tmp_path, capsys, flag, value):
    args = ["train", "recognizer", "--out", str(tmp_path / "w.pt"), flag, value, "--quiet"]
    assert main(args) == 2
    assert f"{flag}: got {value}, expected an integer" in _one_error(capsys)


def test_out_is_a_directory(tmp_path, capsys):
    assert main(["train", "recognizer", "--out", str(tmp_path), "--quiet"]) == 2
    assert "--out: got" in _one_error(capsys)


def test_marker_named_like_a_default_refused(tmp_path, capsys):
    from navigation.markers.geometry import default_marker, save_marker

    path = save_marker(default_marker("T"), tmp_path / "T.json")
    args = ["train", "recognizer", "--out", str(tmp_path / "w.pt"), "--markers", str(path)]
    assert main([*args, "--quiet"]) == 2
    assert "--markers: got marker name 'T' given twice" in _one_error(capsys)
