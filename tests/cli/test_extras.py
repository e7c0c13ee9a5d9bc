"""A command run without its optional extra stops with one line naming the ``pip install``.

Each case runs the CLI in a subprocess whose imports of the extra's packages fail as they do
when the package is not installed (a meta-path finder raising ``ModuleNotFoundError``), so the
test holds whether or not the extras are installed here.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

_RUNNER = """
import importlib.abc, sys
blocked = set(sys.argv[1].split(","))
class Missing(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in blocked:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None
sys.meta_path.insert(0, Missing())
from dentnav.cli import main
sys.exit(main(sys.argv[2:]))
"""


def _run_without(packages: str, *argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _RUNNER, packages, *argv],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.parametrize(
    ("packages", "argv", "install"),
    [
        ("pyigtl", ["serve", "--port", "0", "--frames", "1"], "pip install 'dentnav[igtl]'"),
        ("pink,daqp,qpsolvers", ["bench", "controller"], "pip install 'dentnav[bench]'"),
        ("torch", ["bench", "recognizer"], "pip install 'dentnav[neural]'"),
        ("torch", ["train", "recognizer", "--epochs", "1"], "pip install 'dentnav[neural]'"),
        (
            "sksurgerynditracker",
            ["serve", "--port", "0", "--source", "ndi", "{cfg}"],
            "pip install",
        ),
    ],
)
def test_missing_extra_is_one_line_naming_the_install(tmp_path, packages, argv, install):
    cfg = tmp_path / "ndi.json"
    cfg.write_text(json.dumps({"tracker type": "dummy"}))
    argv = [a.replace("{cfg}", str(cfg)) for a in argv]
    if argv[:2] == ["train", "recognizer"]:
        argv += ["--out", str(tmp_path / "model.pt")]
    proc = _run_without(packages, *argv)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dentnav: error: "), proc.stderr
    assert install in lines[0]
    assert not (tmp_path / "model.pt").exists()
