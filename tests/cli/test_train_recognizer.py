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
