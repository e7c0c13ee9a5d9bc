"""A reader that goes away (``dentnav ... | head -1``) ends the command quietly."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize("argv", ["markers check --json", "case show --help"])
def test_broken_pipe_exits_quietly(tmp_path, argv):
    err = tmp_path / "err.txt"
    script = "import sys; from dentnav.cli import main; sys.exit(main())"
    # `true` exits at once, long before Python has started: every write meets a closed pipe
    cmd = f"{sys.executable} -c '{script}' {argv} 2>{err} | true"
    subprocess.run(["bash", "-c", cmd], check=True, timeout=120)
    text = err.read_text()
    assert "Traceback" not in text and "Broken pipe" not in text and "error" not in text, text
