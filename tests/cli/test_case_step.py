"""``dentnav case step``: a case walked one step per call, from CLI events and frames of a
recording (synthetic poses with known answers) or of the simulated operator."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from dentnav.cli import main
from navigation.markers.pose import MarkerPose
from navigation.tracking.recording import Recorder
from planning import se3
from planning.case import Case
from planning.phantom import write_phantom
from tests.pivot_poses import pivot_poses

B_DTIP = np.array([0.004, -0.02, 0.1])  # digitizer tip in its marker frame [m]
DIVOT = np.array([0.05, 0.03, 0.5])


@pytest.fixture(scope="module")
def phantom(tmp_path_factory):
    return write_phantom(tmp_path_factory.mktemp("ph") / "ph")


def _record(path, frames: list[dict[str, np.ndarray | None]]):
    """A .dnrec of marker poses (name → T_cam_marker, None = missing), 48 Hz."""
    with Recorder(path, frames=False) as rec:
        for k, poses in enumerate(frames):
            t = k / 48.0
            markers = [
                MarkerPose.missing(n, t) if T is None else MarkerPose.from_matrix(n, T, t)
                for n, T in poses.items()
            ]
            assert rec.record(t, markers, index=k)
    return path


def _pivot(spread: float, n: int = 40, b=B_DTIP, axis=None) -> list[np.ndarray]:
    """Poses pivoting about DIVOT with tip ``b``: a cone, or a spin about ``axis``."""
    return pivot_poses(DIVOT, b, spread, n, axis)


def _step(capsys, case_dir, *args: str) -> tuple[int, list[str], str]:
    code = main(["case", "step", str(case_dir), *args])
    out = capsys.readouterr()
    return code, out.out.splitlines(), out.err


@pytest.fixture
def case_dir(tmp_path, phantom, capsys):
    d = tmp_path / "case"
    assert main(["case", "new", str(d), "--plan", str(phantom.plan)]) == 0
    capsys.readouterr()
    return d


def test_walk_by_replay_with_known_answers(case_dir, tmp_path, capsys) -> None:
    code, lines, _ = _step(capsys, case_dir, "--event", "install-marker", "--mount", "clamp A")
    assert code == 0 and lines == [
        "✓  1 Install the patient marker on the stent: marker L on the clamp A",
        "next: 2 Enter the patient information (--event patient)",
    ]
    code, lines, _ = _step(capsys, case_dir, "--patient-id", "MRN-7", "--sex", "F")
    assert (
        code == 0
        and lines[1] == "next: 3 Recognise the patient marker (--event recognise --marker patient)"
    )
    assert Case.open(case_dir).patient.sex == "F"
    T = se3.make_transform(None, [0.0, 0.0, 0.5])
    rec = _record(tmp_path / "l.dnrec", [{"L": None}] + [{"L": T}] * 8)
    code, lines, _ = _step(capsys, case_dir, "--source", "replay", str(rec))
    assert code == 0, lines
    assert lines[0].startswith(
        "✓  3 Recognise the patient marker: marker L ok in 5 frames in a row (frame 6)"
    )
    r = Case.open(case_dir).result("recognise_patient_marker")
    assert (r["first_ok_frame"], r["position_mm"], r["t_end_s"]) == (1, [0.0, 0.0, 500.0], 0.104167)
    rec = _record(tmp_path / "s.dnrec", [{"Seven": T, "L": T}] * 5)
    code, lines, _ = _step(
        capsys,
        case_dir,
        "--event",
        "recognise",
        "--marker",
        "digitizer",
        "--source",
        "replay",
        str(rec),
    )
    assert (
        code == 0
        and lines[1]
        == "next: 5 Recognise the handpiece marker (--event recognise --marker handpiece)"
    )
    piv = _record(tmp_path / "p.dnrec", [{"Seven": T} for T in _pivot(math.radians(30))])
    code, lines, _ = _step(
        capsys,
        case_dir,
        "--event",
        "pivot",
        "--marker",
        "digitizer",
        "--source",
        "replay",
        str(piv),
    )
    assert code == 0 and re.match(
        r"✓  6 Tip calibration of the digitizer: tip RMS 0\.000 mm, spread 30\.0°, good", lines[0]
    )
    r = Case.open(case_dir).result("calibrate_digitizer_tip")
    assert np.allclose(r["tip_mm"], B_DTIP * 1e3, atol=1e-6) and r["n_poses"] == 40
    # the handpiece: recognised, pivoted, spun in its sleeve about a known drill axis
    rec = _record(tmp_path / "t.dnrec", [{"T": T}] * 5)
    assert _step(capsys, case_dir, "--source", "replay", str(rec))[0] == 0
    b_tip, u = np.array([0.0, -0.03, 0.075]), np.array([0.0, 0.6, 0.8])
    piv = _record(tmp_path / "tp.dnrec", [{"T": T} for T in _pivot(math.radians(30), b=b_tip)])
    spin = _record(tmp_path / "ts.dnrec", [{"T": T} for T in _pivot(0.6, b=b_tip, axis=u)])
    code, lines, err = _step(capsys, case_dir, "--source", "replay", str(piv), "--spin", str(spin))
    assert code == 0, err
    assert lines[1] == "next: 8 Digitize PLM1 on the stent (--event capture-plm --name PLM1)"
    r = Case.open(case_dir).result("calibrate_handpiece_tip")
    assert np.allclose(r["tip_mm"], b_tip * 1e3, atol=1e-6) and np.allclose(r["axis"], u)
    # PLM1..3 from the digitizer on the beads; PLM2 4 mm off: the registration is refused
    plan = Case.open(case_dir).plan
    T_cp = se3.make_transform(se3.from_rotvec([0.1, 2.9, 0.2])[:3, :3], [-0.03, 0.07, 0.55])
    T_ct_patient = se3.make_transform(se3.from_rotvec([0.3, -0.2, 0.1])[:3, :3], [0.01, 0.02, 0.0])

    def on_bead(name: str, off=(0.0, 0.0, 0.0), n: int = 50):
        p = se3.apply(se3.invert(T_ct_patient), plan.fiducials[name]) + np.asarray(off)
        R = se3.from_rotvec([2.8, 0.1, 0.0])[:3, :3]
        T_cd = se3.make_transform(R, se3.apply(T_cp, p) - R @ B_DTIP)
        return _record(tmp_path / f"{name}{n}{off[0]}.dnrec", [{"L": T_cp, "Seven": T_cd}] * n)

    code, _, err = _step(capsys, case_dir, "--source", "replay", str(on_bead("PLM1", n=3)))
    assert code == 2 and re.search(r"got ended after 3 frames, expected a still window", err)
    for name in plan.fiducial_names:
        off = (0.004, 0.0, 0.0) if name == "PLM2" else (0.0, 0.0, 0.0)
        code, lines, err = _step(capsys, case_dir, "--source", "replay", str(on_bead(name, off)))
        assert code == 0 and lines[0].startswith(
            f"✓ {plan.fiducial_names.index(name) + 8:>2} Digitize"
        )
    code, _, err = _step(capsys, case_dir)
    assert code == 2 and re.match(
        r"dentnav: error: registration: got .*FRE.*, expected a better fit: re-digitize PLM2 "
        r"\(--event capture-plm --name PLM2\), then --event accept-registration",
        err,
    )
    code, lines, _ = _step(capsys, case_dir, "--event", "capture-plm", "--name", "PLM2",
                           "--source", "replay", str(on_bead("PLM2")))  # fmt: skip
    assert code == 0 and lines[1].endswith("(--event accept-registration)")
    code, lines, _ = _step(capsys, case_dir)
    assert code == 0 and lines[1] == "next: none, the procedure is complete (guidance ready)"
    case = Case.open(case_dir)
    assert case.result("registration")["fre_mm"] < 1e-6
    assert np.allclose(case.T_ct_patient(), T_ct_patient, atol=1e-9)


def test_bad_inputs_are_one_line_errors(case_dir, tmp_path, capsys, monkeypatch) -> None:
    # a relative name: errors cut a value at 80 characters, and xdist's tmp paths are long
    monkeypatch.chdir(tmp_path)
    T = se3.make_transform(None, [0.0, 0.0, 0.5])
    short = _record(tmp_path / "short.dnrec", [{"L": T}] * 3)
    narrow = _record(tmp_path / "n.dnrec", [{"Seven": T} for T in _pivot(math.radians(4))])
    cases = [
        (
            ["--event", "dance"],
            r"--event: got dance, expected one of install-marker, patient, recognise",
        ),
        (["--event", "patient"], r"--patient-id: got missing, expected the patient identifier"),
        (
            ["--event", "recognise", "--marker", "nose"],
            r"--marker: got nose, expected patient, digitizer or handpiece",
        ),
        (
            ["--event", "pivot", "--marker", "patient"],
            r"--marker: got patient, expected digitizer or handpiece",
        ),
        (
            ["--event", "capture-plm", "--name", "PLM9"],
            r"--name: got PLM9, expected one of PLM1, PLM2, PLM3",
        ),
        (
            ["--event", "recognise"],
            r"--source: got missing, expected sim, or replay REC\.dnrec, for step 3",
        ),
        (
            ["--event", "recognise", "--source", "replay"],
            r"--source: got replay, expected sim, or replay REC\.dnrec",
        ),
        (
            ["--event", "recognise", "--source", "camera", "x"],
            r"--source: got camera x, expected sim",
        ),
        (
            ["--event", "recognise", "--source", "replay", "none.dnrec"],
            r"--source replay: got .*none\.dnrec, expected an existing \.dnrec",
        ),
        (
            ["--event", "recognise", "--source", "sim", "--spin", "x.dnrec"],
            r"--spin: got x\.dnrec, expected only with --source replay",
        ),
        (
            ["--event", "recognise", "--source", "sim", "--seed", "-1"],
            r"--seed: got -1, expected an integer ≥ 0",
        ),
        (
            ["--event", "recognise", "--source", "replay", str(short)],
            r"step 3 recognise_patient_marker: got needs 1 install_patient_marker",
        ),
    ]
    for args, message in cases:
        code, lines, err = _step(capsys, case_dir, *args)
        assert code == 2 and lines == [], args
        assert err.count("\n") == 1 and re.match(r"dentnav: error: " + message, err), (args, err)
    _step(capsys, case_dir, "--event", "install-marker")
    _step(capsys, case_dir, "--event", "patient", "--patient-id", "X")
    code, _, err = _step(capsys, case_dir, "--source", "replay", str(short))
    assert code == 2 and re.match(
        r"dentnav: error: --source replay .*short\.dnrec: got ended after 3 frames, expected marker L recognised",
        err,
    )
    assert Case.open(case_dir).next_step.id == "recognise_patient_marker"  # nothing saved
    five = _record(tmp_path / "five.dnrec", [{"L": T, "Seven": T, "T": T}] * 5)
    for marker in ("patient", "digitizer", "handpiece"):
        assert (
            _step(
                capsys,
                case_dir,
                "--event",
                "recognise",
                "--marker",
                marker,
                "--source",
                "replay",
                str(five),
            )[0]
            == 0
        )
    code, _, err = _step(
        capsys,
        case_dir,
        "--event",
        "pivot",
        "--marker",
        "digitizer",
        "--source",
        "replay",
        str(narrow),
    )
    assert code == 2 and re.match(
        r"dentnav: error: pivot \(--source replay .*\): got .*rotation spread.*expected a wider pivot",
        err,
    )
    code, _, err = _step(
        capsys,
        case_dir,
        "--event",
        "pivot",
        "--marker",
        "handpiece",
        "--source",
        "replay",
        str(narrow),
    )
    assert code == 2 and "--spin: got missing, expected the sleeve-spin recording" in err
    code, _, err = _step(
        capsys,
        case_dir,
        "--event",
        "capture-plm",
        "--name",
        "PLM1",
        "--source",
        "replay",
        str(five),
    )
    assert (
        code == 2 and "step 8 digitize_plm1: got needs 6 calibrate_digitizer_tip (pending)" in err
    )
    assert main(["case", "new", str(tmp_path / "bare")]) == 0
    code, _, err = _step(capsys, tmp_path / "bare", "--event", "install-marker")
    assert (
        code == 2
        and "DIR: got a case without a plan, expected a case made with dentnav case new --plan"
        in err
    )


def test_fresh_case_walked_by_the_simulated_operator_reaches_registration(case_dir, capsys) -> None:
    """Every step from the CLI with frames from the simulated world, to a sane FRE."""
    done = []
    for _ in range(12):
        code, lines, err = _step(
            capsys, case_dir, "--source", "sim", "--quick", "--patient-id", "P1"
        )
        assert code == 0, err
        assert len(lines) == 2 and lines[0].startswith("✓") and lines[1].startswith("next: ")
        done.append(int(lines[0].split()[1]))
        if lines[1].startswith("next: none"):
            break
    assert done == list(range(1, 12))  # in order, one step per call
    case = Case.open(case_dir)
    r = case.result("registration")
    assert case.next_step is None and 0.0 < r["fre_mm"] < 1.0 and r["tre_entry_mm"] < 1.0
    assert case.result("calibrate_handpiece_tip")["verdict"] in ("good", "marginal")
    # the simulated clock ran on from call to call
    t = [
        case.result(s.id).get("t_end_s", 0.0)
        for s in case.procedure.steps
        if s.id != "patient_information"
    ]
    assert t == sorted(t) and t[-1] > 5.0
    code, _, err = _step(capsys, case_dir, "--source", "sim")
    assert code == 2 and "DIR: got procedure complete" in err
