import json
import math
import os
import stat

import numpy as np
import pytest

from planning.atomic import PRIVATE, atomic_write_json, atomic_write_text, jsonable
from planning.errors import FileAccessError


def test_write_and_mode(tmp_path):
    p = atomic_write_json(tmp_path / "a.json", {"x": 1}, mode=PRIVATE)
    assert json.loads(p.read_text()) == {"x": 1}
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
    assert [f.name for f in tmp_path.iterdir()] == ["a.json"]


def test_replace_keeps_old_on_failure(tmp_path):
    p = atomic_write_text(tmp_path / "a.txt", "old")
    with pytest.raises(FileAccessError, match=r"NaN|refusing"):
        atomic_write_json(p, {"x": float("nan")})
    assert p.read_text() == "old"


def test_missing_directory(tmp_path):
    with pytest.raises(FileAccessError, match="existing directory"):
        atomic_write_text(tmp_path / "no" / "a.txt", "x")


def test_jsonable_gives_plain_json_values():
    out = jsonable(
        {1: np.float64(0.5), "a": (np.int64(3), np.bool_(True)), "n": np.float64("nan"),
         "arr": np.array([1.0, np.inf]), "f": math.inf}
    )  # fmt: skip
    assert out == {"1": 0.5, "a": [3, True], "n": None, "arr": [1.0, None], "f": None}
    assert type(out["a"][0]) is int and type(out["a"][1]) is bool
