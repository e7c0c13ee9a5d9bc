"""``dentnav demo``: the one-command demo, its report and its bad-input rules."""

from __future__ import annotations

import errno
import json
import shutil
import sys
import types
from pathlib import Path

import cv2
import numpy as np
import pytest

from dentnav.cli import _demo_session, demo, main
from dentnav.cli._demo_report import Settings
from dentnav.cli._demo_session import DemoSession
from planning.case import Case


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("demo")
    out = root / "report"
    code = main(["demo", "--out", str(out), "--quick", "--mode", "freehand", "--trials", "2",
                 "--frames", "4", "--seed", "2"])  # fmt: skip
    assert code == 0
    return out


def test_quick_demo_writes_the_whole_report(quick_report: Path) -> None:
    out = quick_report
    assert sorted(p.name for p in out.parent.iterdir()) == ["report"]  # no partial left
    r = json.loads((out / "report.json").read_text())
    assert r["kind"] == "dentnav.demo_report"
    assert r["settings"] == {"mode": "freehand", "seed": 2, "trials": 2, "quick": True, "frames": 4}
    proc = r["procedure"]
    assert [s["number"] for s in proc["steps"]] == list(range(1, 12))
    assert {k: v["marker"] for k, v in proc["recognition"].items()} == {
        "patient": "L", "digitizer": "Seven", "tool": "T",
    }  # fmt: skip
    for tool in ("digitizer", "handpiece"):
        p = proc["pivot"][tool]
        assert 0 < p["rms_mm"] < 2 and p["spread_deg"] >= 30 and p["verdict"] != "poor"
        assert (
            r["truth"][f"calibrate_{'handpiece' if tool == 'handpiece' else 'digitizer'}_tip"][
                "tip_error_mm"
            ]
            < 0.5
        )
    assert set(proc["digitized"]) == {"PLM1", "PLM2", "PLM3"}
    reg = proc["registration"]
    assert 0 < reg["fre_mm"] < 1 and 0 < reg["tre_entry_mm"] < 2
    assert r["truth"]["registration"]["tre_entry_mm"] < 1.5
    fh = r["freehand"]
    assert fh["available"] and fh["trials"] == 2 and len(fh["deviations"]) == 2
    summ = fh["summary"]
    assert summ["trials"] == sum(d is not None for d in fh["deviations"]) >= 1
    for key in ("entry_mm_mean", "apex_mm_mean", "angle_deg_mean", "depth_mm_mean"):
        assert 0 <= summ[key] < 5
    assert r["robot"] == {"available": False, "reason": "not requested (--mode)"}
    # the case inside the report: complete, with one drilling record per freehand session
    case = Case.open(out / "case")
    assert case.next_step is None
    assert [e.result["mode"] for e in case.records] == ["freehand", "freehand"]
    assert (out / "phantom" / "ct").is_dir() and len(list((out / "phantom" / "ct").glob("*.dcm")))


def test_quick_demo_images(quick_report: Path) -> None:
    r = json.loads((quick_report / "report.json").read_text())
    imgs = r["images"]
    assert set(imgs) == {"after_registration", "at_entry", "at_depth", "guidance"}
    for moment in ("after_registration", "at_entry", "at_depth"):
        views = cv2.imread(str(quick_report / imgs[moment]["views"]))
        dash = cv2.imread(str(quick_report / imgs[moment]["dashboard"]))
        assert views.shape == (1000, 1200, 3) and dash.shape == (900, 1600, 3)
        # the tracked drill tip is drawn in its reserved colour (magenta) in the views
        magenta = (views[..., 2] > 240) & (views[..., 1] < 20) & (views[..., 0] > 240)
        assert magenta.sum() > 20
    # the digitizer on the last fiducial after registration (reserved cyan)
    after = cv2.imread(str(quick_report / imgs["after_registration"]["views"]))
    cyan = (after[..., 2] < 20) & (after[..., 1] > 240) & (after[..., 0] > 240)
    assert cyan.sum() > 20
    g = imgs["guidance"]
    frames = sorted((quick_report / g["dir"]).glob("frame_*.png"))
    assert g["frames"] == len(frames) == 4
    assert (quick_report / g["video"]).stat().st_size > 0
    first, last = (cv2.imread(str(f)) for f in (frames[0], frames[-1]))
    assert first.shape == last.shape and not np.array_equal(first, last)


def test_interrupt_leaves_a_resumable_case_then_resume(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    calls: list[tuple] = []
    fake = types.ModuleType("robot.sim.campaign")

    def run_campaign(trials: int, seed: int, **options: object) -> dict:
        calls.append((trials, seed))
        return {"trials": trials, "entry_mm_mean": 0.31, "apex_mm_mean": 0.42,
                "angle_deg_mean": 0.5, "depth_mm_mean": 0.05, "depth_stop_violations": 0}  # fmt: skip

    fake.run_campaign = run_campaign
    monkeypatch.setitem(sys.modules, "robot.sim.campaign", fake)

    class CtrlC:
        def __init__(self, desc: str, total: int) -> None:
            self.hit = "PLM2" in desc

        def update(self, n: int = 1) -> None:
            if self.hit:
                raise KeyboardInterrupt

        def close(self) -> None:
            pass

    out = tmp_path / "rep"
    with monkeypatch.context() as m:
        m.setattr(_demo_session, "_bar", CtrlC)
        code = main(["demo", "--out", str(out), "--quick", "--mode", "robot", "--seed", "1"])
    assert code == 130
    err = _lines(capsys.readouterr().err)[-1]
    assert "interrupted" in err and "next step 9 digitize_plm2" in err
    partial = Path(err.split("--resume ")[1])
    assert partial.parent == tmp_path and partial.name.startswith("rep.partial-")
    assert not out.exists()
    done = {e.step for e in Case.open(partial / "case").entries}
    assert "digitize_plm1" in done and "digitize_plm2" not in done

    assert main(["demo", "--resume", str(partial)]) == 0
    assert not partial.exists() and (out / "report.json").is_file()
    lines = [ln.split() for ln in _lines(capsys.readouterr().err)]
    printed = [(w[0], int(w[1])) for w in lines if w[0] in ("✓", "=")]
    assert printed == [("=", i) for i in range(1, 9)] + [("✓", i) for i in range(9, 12)]
    r = json.loads((out / "report.json").read_text())
    assert r["procedure"]["ran_now"] == ["digitize_plm2", "digitize_plm3", "registration"]
    assert "calibrate_handpiece_tip" in r["procedure"]["resumed_from_case"]
    assert r["robot"]["available"] and r["robot"]["summary"]["entry_mm_mean"] == 0.31
    assert calls == [(1, 1)]
    assert r["freehand"]["available"] is False
    assert set(r["images"]) == {"after_registration"}
    assert Case.open(out / "case").records[-1].result["mode"] == "robot"


def test_robot_not_available_is_reported(
    quick_report: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    monkeypatch.setitem(sys.modules, "robot.sim.campaign", None)  # imports fail
    root = tmp_path / "r"
    shutil.copytree(quick_report / "case", root / "case")
    session = DemoSession(root, Settings(str(tmp_path / "x"), mode="robot"))
    session._robot(Case.open(root / "case"))
    assert session.report["robot"]["available"] is False
    assert "robot.sim.campaign" in session.report["robot"]["reason"]
    assert "robot: not available" in capsys.readouterr().err


def test_existing_directory_refused_without_force(tmp_path: Path, capsys) -> None:
    out = tmp_path / "exists"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["demo", "--out", str(out)]) == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 1
    assert err[0].startswith("dentnav: error: --out: got ") and "use --force" in err[0]
    assert (out / "keep.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exists"]


def test_force_replaces_an_existing_report(tmp_path: Path) -> None:
    out, partial = tmp_path / "out", tmp_path / "out.partial-1"
    out.mkdir()
    (out / "old.txt").write_text("old")
    partial.mkdir()
    (partial / "report.json").write_text("{}")
    with pytest.raises(OSError, match="appeared meanwhile"):
        demo._publish(partial, out, force=False)
    demo._publish(partial, out, force=True)
    assert sorted(p.name for p in out.iterdir()) == ["report.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_unwritable_parent_refused(tmp_path: Path, monkeypatch, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["demo", "--out", str(blocker / "report")]) == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 1 and "a creatable parent" in err[0]
    monkeypatch.setattr(demo.os, "access", lambda path, mode: False)
    assert main(["demo", "--out", str(tmp_path / "ro" / "report")]) == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 1 and "expected a writable parent directory" in err[0]
    assert not list((tmp_path / "ro").iterdir())


def test_disk_full_leaves_no_half_written_report(tmp_path: Path, monkeypatch, capsys) -> None:
    real = _demo_session.write_phantom

    def full_disk(directory, spec, force=False):
        (Path(directory) / "ct").mkdir(parents=True)
        (Path(directory) / "ct" / "CT0001.dcm").write_bytes(b"\0" * 1000)  # some got written
        raise OSError(errno.ENOSPC, "No space left on device", str(Path(directory) / "ct"))

    monkeypatch.setattr(_demo_session, "write_phantom", full_disk)
    out = tmp_path / "rep"
    assert main(["demo", "--out", str(out), "--quick"]) == 2
    err = [ln for ln in _lines(capsys.readouterr().err) if "error" in ln]
    assert len(err) == 1 and err[0].startswith("dentnav: error: --out: got ")
    assert "no space left on device while writing" in err[0]
    assert list(tmp_path.iterdir()) == []  # neither the report nor its partial directory
    assert real is not full_disk


def test_help_documents_the_options(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for opt in ("--out", "--mode", "--seed", "--trials", "--force", "--quick", "--resume"):
        assert opt in text
    assert "freehand,robot,both" in text and "dentnav-report" in text


def test_bad_arguments(tmp_path: Path, capsys) -> None:
    assert main(["demo", "--out", str(tmp_path / "a"), "--trials", "0"]) == 2
    assert "--trials: got 0, expected 1–100" in capsys.readouterr().err
    assert main(["demo", "--resume", str(tmp_path)]) == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 1 and "a partial demo directory (with demo.json)" in err[0]
    (tmp_path / "demo.json").write_text("{not json")
    assert main(["demo", "--resume", str(tmp_path)]) == 2
    assert "not a demo state file" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()


def test_readme_and_demo_agree_on_the_steps() -> None:
    """The README names the demo's number of steps (the demo prints each, in order)."""
    from planning.procedure import Procedure

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    n = len(Procedure(3).steps)
    assert n == 11 and f"procedure in {n} steps" in readme and f"the {n} steps in order" in readme
