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


def _edit(path, change):
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))
    return path


def test_no_safety_section_is_incomplete_not_safe(plan_path, capsys):
    _edit(plan_path, lambda d: d.pop("safety"))
    assert main(["plan", "check", str(plan_path)]) == 1
    cap = capsys.readouterr()
    assert "plan is safe" not in cap.out
    assert "plan safety INCOMPLETE (not checked): the plan has no safety structures" in cap.out
    assert "dentnav: warning: plan safety not fully checked" in cap.err
    assert main(["plan", "check", str(plan_path), "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["safe"] is False and doc["verdict"] == "incomplete" and doc["complete"] is False
    assert main(["plan", "check", str(plan_path), "--override"]) == 0
    assert "incompletely checked plan accepted by --override" in capsys.readouterr().err


def test_no_nerve_canal_is_incomplete_not_safe(plan_path, capsys):
    _edit(plan_path, lambda d: d["safety"].update(nerves=[]))
    assert main(["plan", "check", str(plan_path)]) == 1
    out = capsys.readouterr().out
    assert "plan is safe" not in out
    assert "INCOMPLETE (not checked): implant 36: mandibular posterior site but the plan has no " \
        "nerve canal; nerve clearance not checked" in out  # fmt: skip


@pytest.fixture(scope="module")
def phantom(tmp_path_factory):
    from planning.phantom import PhantomSpec, write_phantom

    return write_phantom(tmp_path_factory.mktemp("ph") / "ph", PhantomSpec(voxel=1e-3))


def _far(path):
    """The implant moved 360 mm to the patient's left."""

    def move(doc):
        for key in ("entry_mm", "apex_mm"):
            doc["implants"][0][key][0] += 360.0

    return _edit(path, move)


def test_implant_outside_the_ct_is_unsafe_even_with_override(phantom, tmp_path, capsys):
    far = phantom.directory / "far.json"  # beside the phantom's ct/
    far.write_text(phantom.plan.read_text())
    _far(far)
    try:
        plan = tmp_path / "far.json"
        plan.write_text(phantom.plan.read_text())
        _far(plan)
        # beside its CT (ct.path) and with --ct: outside the CT volume
        for argv in ([str(far)], [str(plan), "--ct", str(phantom.ct_dir)]):
            for extra in ([], ["--override"]):
                assert main(["plan", "check", *argv, *extra]) == 1
                out = capsys.readouterr().out
                assert "plan is UNSAFE: implant 36: entry (400.0, -15.0, -51.5) mm and drill end" \
                    in out and "lie outside the CT volume (20.0…59.0," in out  # fmt: skip
        # no CT at hand: far from every fiducial
        assert main(["plan", "check", str(plan), "--json"]) == 1
        cap = capsys.readouterr()
        doc = json.loads(cap.out)
        assert doc["verdict"] == "unsafe" and doc["ct"] is None
        assert "mm from the nearest fiducial PLM" in doc["placement"][0]
        assert any("not found" in w for w in doc["warnings"])
    finally:
        far.unlink()


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "11"])
def test_bad_margin_flags(plan_path, capsys, value):
    assert main(["plan", "check", str(plan_path), f"--nerve-margin-mm={value}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--nerve-margin-mm: got {value}" in err


def test_ct_of_another_series_refused(phantom, plan_path, capsys, tmp_path):
    from planning.phantom import PhantomSpec, write_phantom

    other = write_phantom(tmp_path / "other", PhantomSpec(voxel=1e-3, seed=9))
    plan = tmp_path / "p.json"
    plan.write_text(phantom.plan.read_text())
    assert main(["plan", "check", str(plan), "--ct", str(other.ct_dir)]) == 2
    assert "--ct: got series" in capsys.readouterr().err
