import json

import pytest

from dentnav.cli import main
from planning.phantom import default_plan


@pytest.fixture
def plan_path(tmp_path):
    return default_plan().save(tmp_path / "plan.json")


def deeper(path, drill_mm):
    doc = json.loads(path.read_text())
    doc["implants"][0]["drill_depth_mm"] = drill_mm
    path.write_text(json.dumps(doc))
    return path


def test_safe_plan_json(plan_path, capsys):
    assert main(["plan", "check", str(plan_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["safe"] is True and doc["violations"] == 0 and doc["overridden"] is False
    by = {c["structure"]: c for c in doc["clearances"]}
    assert by["IAN left"]["distance_mm"] == pytest.approx(2.51, abs=0.02)
    assert by["35"]["distance_mm"] == pytest.approx(4.15, abs=1e-6)
    assert doc["implants"][0]["site"] == 36 and doc["margins_mm"]["nerve"] == 2.0


def test_unsafe_plan_exit_1_unless_override(plan_path, capsys):
    deeper(plan_path, 12.5)  # 2 mm deeper: about 0.5 mm from the nerve, below the margin
    assert main(["plan", "check", str(plan_path), "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["safe"] is False and doc["violations"] == 1
    assert main(["plan", "check", str(plan_path), "--override"]) == 0
    captured = capsys.readouterr()
    assert "UNSAFE" in captured.out and "override" in captured.err


def test_margin_flags(plan_path, capsys):
    assert main(["plan", "check", str(plan_path), "--nerve-margin-mm", "3"]) == 1
    assert "TOO CLOSE" in capsys.readouterr().out


def test_malformed_plan_one_line_error(plan_path, capsys):
    doc = json.loads(plan_path.read_text())
    doc["implants"][0]["diameter_mm"] = 50
    plan_path.write_text(json.dumps(doc))
    assert main(["plan", "check", str(plan_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "implants[0].diameter_mm: got 50, expected 2.5–7 mm" in err
