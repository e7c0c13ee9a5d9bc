import numpy as np
import pytest

from planning import errors


def test_message_names_field_value_expected():
    e = errors.InputError(field="marker.leds_mm", value=2, expected="3 to 8 LEDs")
    assert str(e) == "marker.leds_mm: got 2, expected 3 to 8 LEDs"
    assert e.field == "marker.leds_mm" and e.value == 2
    assert isinstance(e, ValueError) and isinstance(e, errors.DentnavError)


def test_large_arrays_are_shortened():
    e = errors.ShapeError(field="image", value=np.zeros((480, 640)), expected="uint8")
    assert "shape=(480, 640)" in str(e)
    assert len(str(e)) < 200


def test_file_format_error_prefixes_path():
    e = errors.FileFormatError("missing K1", path="rig.yaml")
    assert str(e) == "rig.yaml: missing K1"


def test_every_error_derives_from_base():
    for name in errors.__all__:
        cls = getattr(errors, name)
        assert issubclass(cls, errors.DentnavError)
    with pytest.raises(errors.DentnavError, match="plain"):
        raise errors.CalibrationError("plain")


def test_a_long_value_keeps_its_head_and_tail():
    from planning.errors import InputError

    path = "/tmp/pytest-of-someone/popen-gw1/" + "x" * 120 + "/case.json"
    err = InputError(field="--out", value=path, expected="a new path")
    assert "/tmp/pytest-of-" in str(err) and "/case.json" in str(err) and "..." in str(err)
    shown = str(err).split("got ", 1)[-1].split(",", 1)[0]
    assert len(shown) <= 80
