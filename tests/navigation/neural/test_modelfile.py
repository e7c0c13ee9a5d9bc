"""Weights file: round trip with metadata; missing / corrupt / other version → ModelFileError."""

import io

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from navigation.markers.geometry import default_markers  # noqa: E402
from navigation.neural.model import ModelConfig, RecognizerNet  # noqa: E402
from navigation.neural.modelfile import (  # noqa: E402
    FORMAT,
    MODEL_VERSION,
    default_weights_path,
    load_weights,
    save_weights,
)
from navigation.neural.recognizer import NeuralRecognizer  # noqa: E402
from planning.errors import InputError, ModelFileError  # noqa: E402


@pytest.fixture()
def saved(tmp_path):
    torch.manual_seed(0)
    model = RecognizerNet(ModelConfig(3, 15, hidden=16, layers=1))
    path = tmp_path / "r.pt"
    save_weights(path, model, default_markers(), {"seed": np.int64(3), "note": "test"})
    return path, model


def _rewrite(path, **changes):
    blob = torch.load(path, weights_only=True)
    for k, v in changes.items():
        if v is None:
            del blob[k]
        else:
            blob[k] = v
    buf = io.BytesIO()
    torch.save(blob, buf)
    path.write_bytes(buf.getvalue())


def test_round_trip(saved):
    path, model = saved
    loaded = load_weights(path)
    assert loaded.metadata == {"seed": 3, "note": "test"}
    assert [m.name for m in loaded.markers] == ["T", "L", "Seven"]
    assert np.allclose(loaded.markers[1].leds, default_markers()[1].leds)
    for k, v in model.state_dict().items():
        assert torch.equal(v, loaded.model.state_dict()[k])
    assert not loaded.model.training
    rec = NeuralRecognizer.load(path)
    assert rec.names == ["T", "L", "Seven"] and rec.path == path


def test_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match=r"missing.*dentnav train recognizer"):
        load_weights(tmp_path / "nope.pt")


def test_corrupt_and_truncated_files(saved, tmp_path):
    path, _ = saved
    bad = tmp_path / "garbage.pt"
    bad.write_bytes(b"this is not a torch file")
    with pytest.raises(ModelFileError, match="corrupt"):
        load_weights(bad)
    cut = tmp_path / "cut.pt"
    cut.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(ModelFileError, match="corrupt"):
        load_weights(cut)


def test_other_model_version(saved):
    path, _ = saved
    _rewrite(path, model_version=MODEL_VERSION + 1)
    with pytest.raises(ModelFileError, match=rf"model_version: got {MODEL_VERSION + 1}"):
        load_weights(path)


def test_wrong_format_and_missing_field(saved, tmp_path):
    path, _ = saved
    other = tmp_path / "other.pt"
    torch.save({"format": "someone-else", "model_version": MODEL_VERSION}, other)
    with pytest.raises(ModelFileError, match=f"format: got someone-else, expected '{FORMAT}'"):
        load_weights(other)
    plain = tmp_path / "plain.pt"
    torch.save([1, 2, 3], plain)
    with pytest.raises(ModelFileError, match="format"):
        load_weights(plain)
    _rewrite(path, markers=None)
    with pytest.raises(ModelFileError, match="markers: got absent"):
        load_weights(path)


def test_inconsistent_state_dict(saved):
    path, _ = saved
    blob = torch.load(path, weights_only=True)
    sd = dict(blob["state_dict"])
    sd.pop(next(iter(sd)))
    _rewrite(path, state_dict=sd)
    with pytest.raises(ModelFileError, match="inconsistent"):
        load_weights(path)


def test_recognizer_refuses_other_markers(saved):
    path, _ = saved
    rec = NeuralRecognizer.load(path)
    from navigation.markers.geometry import MarkerGeometry

    m = default_markers()[0]
    moved = MarkerGeometry("T", m.leds * 1.1, m.normal)
    with pytest.raises(InputError, match=r"markers\['T'\].leds"):
        rec.check_markers([moved])
    with pytest.raises(InputError, match="a marker the network knows"):
        rec.check_markers([MarkerGeometry("probe", m.leds, m.normal)])
    rec.check_markers(default_markers())


def test_shipped_weights_exist_and_load():
    path = default_weights_path()
    assert path.is_file() and path.stat().st_size < 3_000_000
    loaded = load_weights()
    assert [m.name for m in loaded.markers] == ["T", "L", "Seven"]
    assert loaded.metadata["train_config"]["seed"] == 0
