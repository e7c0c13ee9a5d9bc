"""Paired-point registration (F_reg, F_PLM1): known transforms, FRE, TRE vs Monte Carlo,
replacing a fiducial, files and every refusal."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navigation.calibration.registration import (
    DEFAULT_MAX_FRE,
    Registration,
    collinearity,
    load_named_points,
    load_points,
    pair_by_name,
    predict_tre,
    register,
)
from planning import se3
from planning.errors import (
    FileAccessError,
    FileFormatError,
    GeometryError,
    InputError,
    RegistrationError,
    ShapeError,
    UnitsError,
)

# three fiducials on a jaw stent (paper: PLM1..PLM3), in CT coordinates [m]
STENT = np.array([[0.030, 0.020, 0.010], [-0.028, 0.022, 0.012], [0.002, -0.025, 0.018]])
APEX = np.array([0.012, 0.004, -0.005])


def scene(rng, points_ct):
    T_ct_patient = se3.random_transform(rng, max_translation=0.2)
    return T_ct_patient, se3.apply(se3.invert(T_ct_patient), points_ct)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(3, 8))
def test_recovers_known_transform(seed, n):
    rng = np.random.default_rng(seed)
    ct = rng.uniform(-0.04, 0.04, (n, 3))
    if collinearity(ct) > 20:
        ct[0] += [0.02, -0.02, 0.01]
    T, pat = scene(rng, ct)
    reg = Registration.fit(ct, pat)
    np.testing.assert_allclose(reg.T_ct_patient, T, atol=1e-10)
    assert reg.fre < 1e-10 and reg.fre_per_fiducial.shape == (n,)
    np.testing.assert_allclose(reg.to_ct(pat), ct, atol=1e-10)
    assert reg.names == tuple(f"PLM{i + 1}" for i in range(n))


def test_fre_definitions_with_noise():
    rng = np.random.default_rng(1)
    T, pat = scene(rng, STENT)
    noisy = pat + rng.normal(scale=0.1e-3, size=pat.shape)
    reg = register(STENT, noisy)
    e = np.linalg.norm(STENT - se3.apply(reg.T_ct_patient, noisy), axis=1)
    np.testing.assert_allclose(reg.fre_per_fiducial, e, atol=1e-15)
    assert reg.fre == pytest.approx(np.sqrt(np.mean(e**2)))
    assert reg.worst == int(np.argmax(e))
    assert se3.rotation_distance(reg.T_ct_patient, T) < 0.01
    assert reg.estimated_fle() == pytest.approx(reg.fre * math.sqrt(3))


@pytest.mark.parametrize(
    ("fiducials", "target"),
    [
        (STENT, APEX),
        (STENT, np.array([0.0, 0.0, -0.04])),  # deep below the stent plane
        (np.vstack([STENT, [[0.0, 0.03, -0.01], [0.02, -0.02, 0.03]]]), APEX),
        (np.array([[0.04, 0, 0], [-0.04, 0, 0], [0, 0.01, 0], [0, -0.01, 0.004]]), [0.05, 0.02, 0]),
    ],
)
def test_tre_prediction_matches_monte_carlo(fiducials, target):
    """Isotropic FLE on the digitized points; RMS target error over 3000 seeded trials."""
    rng = np.random.default_rng(7)
    fle = 0.25e-3  # RMS 3-D FLE [m]
    sigma = fle / math.sqrt(3)
    T, pat = scene(rng, fiducials)
    target = np.asarray(target, float)
    errs = []
    for _ in range(3000):
        reg = Registration.fit(fiducials, pat + rng.normal(scale=sigma, size=pat.shape))
        target_patient = se3.apply(se3.invert(T), target)
        errs.append(np.sum((reg.to_ct(target_patient) - target) ** 2))
    mc = math.sqrt(np.mean(errs))
    predicted = predict_tre(fiducials, target, fle)
    assert predicted == pytest.approx(mc, rel=0.20)
    assert Registration.fit(fiducials, pat).predicted_tre(target, fle) == predicted


def test_tre_grows_away_from_the_fiducials():
    near = predict_tre(STENT, STENT.mean(axis=0), 1e-3)
    assert near == pytest.approx(1e-3 / math.sqrt(3))  # at the centroid: FLE/√N
    assert predict_tre(STENT, APEX + np.array([0, 0, -0.05]), 1e-3) > 2 * near


def test_replace_one_misplaced_fiducial():
    rng = np.random.default_rng(2)
    ct = np.vstack([STENT, [[0.0, 0.03, -0.01]]])
    _, pat = scene(rng, ct)
    noisy = pat + rng.normal(scale=0.05e-3, size=pat.shape)
    wrong = noisy.copy()
    wrong[1] += [0.004, -0.002, 0.001]  # digitized next to the divot
    bad = Registration.fit(ct, wrong)
    assert bad.worst == 1 and bad.fre > 1e-3
    fixed = bad.replace(1, noisy[1])
    assert fixed is not bad and bad.fre > 1e-3  # the original is untouched
    ref = Registration.fit(ct, noisy)
    np.testing.assert_allclose(fixed.T_ct_patient, ref.T_ct_patient, atol=1e-15)
    assert fixed.fre == pytest.approx(ref.fre) and fixed.fre < 0.1e-3
    np.testing.assert_allclose(bad.replace(-3, noisy[1]).T_ct_patient, ref.T_ct_patient, atol=1e-15)
    with pytest.raises(InputError, match=r"index: got 4, expected a fiducial index 0\.\.3"):
        bad.replace(4, noisy[1])
    with pytest.raises(InputError, match="index: got 1, expected"):
        bad.replace("1", noisy[1])
    with pytest.raises(ShapeError, match="point_patient"):
        bad.replace(1, [0.0, 0.0])
    with pytest.raises(GeometryError, match=r"points_patient\[0\] and points_patient\[1\]"):
        bad.replace(1, noisy[0])


def test_mirrored_points_give_a_rotation_not_a_reflection():
    pat = STENT * [1, 1, -1]
    reg = Registration.fit(STENT, pat)
    assert np.linalg.det(reg.T_ct_patient[:3, :3]) == pytest.approx(1.0)
    se3.validate_transform(reg.T_ct_patient)


def test_refusals():
    rng = np.random.default_rng(3)
    _, pat = scene(rng, STENT)
    with pytest.raises(GeometryError, match="fiducials: got 2 pairs, expected at least 3"):
        Registration.fit(STENT[:2], pat[:2])
    with pytest.raises(ShapeError, match="points_patient: got 2 points, expected 3 points"):
        Registration.fit(STENT, pat[:2])
    dup = np.vstack([STENT, STENT[0] + 1e-4])
    with pytest.raises(
        GeometryError,
        match=r"points_ct\[0\] and points_ct\[3\]: got 0\.173 mm apart, expected distinct fiducials ≥ 1 mm apart",
    ):
        Registration.fit(dup, np.vstack([pat, pat[1] + 0.01]))
    line = np.outer([0, 1, 2, 3], [0.01, 0.005, 0.0]) + np.array([0, 0, 0.01])
    line[2] += [0, 1e-5, 0]  # almost collinear
    with pytest.raises(
        GeometryError,
        match=r"points_ct: got condition σ1/σ2 = [\d.e+]+, expected ≤ 50 \(nearly collinear",
    ):
        Registration.fit(line, line)
    with pytest.raises(GeometryError, match="points_patient: got condition"):
        Registration.fit(np.vstack([STENT, [0, 0.03, 0]]), line)
    with pytest.raises(UnitsError, match="were mm given"):
        Registration.fit(STENT * 1000, pat)
    bad = pat.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ShapeError, match=r"points_patient: got .*expected finite"):
        Registration.fit(STENT, bad)
    with pytest.raises(ShapeError, match="names: got 2 names, expected 3"):
        Registration.fit(STENT, pat, names=["a", "b"])
    off = pat.copy()
    off[2] += [0.003, 0, 0]
    with pytest.raises(
        RegistrationError,
        match=r"FRE: got [\d.]+ mm RMS, expected ≤ 0\.500 mm \(worst fiducial PLM\d",
    ):
        Registration.fit(STENT, off, max_fre=0.5e-3)
    assert Registration.fit(STENT, pat, max_fre=0.5e-3).fre < 1e-9


def test_predict_tre_refusals():
    with pytest.raises(InputError, match="fle: got -1"):
        predict_tre(STENT, APEX, -1.0)
    with pytest.raises(InputError, match="fle: got nan"):
        predict_tre(STENT, APEX, float("nan"))
    with pytest.raises(GeometryError, match="fiducials: got 2 points"):
        predict_tre(STENT[:2], APEX, 1e-3)
    with pytest.raises(GeometryError, match="fiducials: got collinear"):
        predict_tre(np.outer([0, 1, 2], [0.01, 0, 0]), APEX, 1e-3)
    with pytest.raises(ShapeError, match="target"):
        predict_tre(STENT, [0.0, 0.0], 1e-3)


# --- files -------------------------------------------------------------------------------


def test_load_points_formats(tmp_path):
    mm = STENT * 1000
    (tmp_path / "a.txt").write_text("# x y z [mm]\n" + "\n".join(" ".join(map(str, r)) for r in mm))
    pts, names = load_points(tmp_path / "a.txt")
    np.testing.assert_allclose(pts, STENT, atol=1e-15)
    assert names == ("PLM1", "PLM2", "PLM3")
    (tmp_path / "b.txt").write_text(
        "\n".join(f"F{i} {r[0]}, {r[1]}, {r[2]}" for i, r in enumerate(mm))
    )
    assert load_points(tmp_path / "b.txt")[1] == ("F0", "F1", "F2")
    (tmp_path / "c.json").write_text(json.dumps(mm.tolist()))
    np.testing.assert_allclose(load_points(tmp_path / "c.json")[0], STENT)
    (tmp_path / "d.json").write_text(json.dumps({"points": mm.tolist(), "names": ["x", "y", "z"]}))
    assert load_points(tmp_path / "d.json")[1] == ("x", "y", "z")
    (tmp_path / "e.json").write_text(
        json.dumps({f"PLM{i + 1}": r for i, r in enumerate(mm.tolist())})
    )
    pts, names = load_points(tmp_path / "e.json")
    np.testing.assert_allclose(pts, STENT)
    assert names == ("PLM1", "PLM2", "PLM3")
    np.testing.assert_allclose(load_points(tmp_path / "c.json", units="m")[0], mm)


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("a.json", "[[1, 2, 3], [4, 5", "invalid JSON"),
        ("b.json", "[[1, 2], [3, 4]]", r"points: got shape \(2, 2\), expected N×3"),
        ("c.json", '[[1, 2, "x"]]', "points: got .*expected N×3 numbers"),
        ("d.txt", "1 2 3\n4 five 6\n", "line 2: got 4 five 6, expected x y z numbers"),
        ("e.txt", "1 2 3\nnan 2 3\n", "points: got NaN/inf"),
        ("f.txt", "# nothing\n", r"points: got shape \(0,\)"),
        (
            "g.json",
            '{"points": [[1, 2, 3]], "names": ["a", "b"]}',
            "names: got .*expected 1 strings",
        ),
        ("h.txt", "1 2\n", r"points: got shape \(1, 2\)"),
    ],
)
def test_load_points_malformed(tmp_path, name, content, match):
    (tmp_path / name).write_text(content)
    with pytest.raises(FileFormatError, match=match):
        load_points(tmp_path / name)


def test_load_points_unreadable(tmp_path):
    with pytest.raises(FileAccessError, match="expected an existing file"):
        load_points(tmp_path / "none.txt")
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x81")
    with pytest.raises(FileFormatError, match="not a text file"):
        load_points(tmp_path / "bin.txt")
    with pytest.raises(InputError, match="units: got cm"):
        load_points(tmp_path / "bin.txt", units="cm")


def test_load_named_points_knows_whether_the_file_names_its_points(tmp_path):
    mm = STENT * 1000
    (tmp_path / "a.json").write_text(json.dumps(mm.tolist()))
    assert load_named_points(tmp_path / "a.json").names is None
    fid = {"schema_version": 1, "kind": "dentnav.fiducials", "units": "mm", "frame": "ct",
           "points_mm": {f"PLM{i + 1}": r for i, r in enumerate(mm.tolist())}}  # fmt: skip
    (tmp_path / "f.json").write_text(json.dumps(fid))
    pts, names = load_named_points(tmp_path / "f.json", units="m")  # the file says mm
    np.testing.assert_allclose(pts, STENT)
    assert names == ("PLM1", "PLM2", "PLM3")
    plan = {"kind": "dentnav.implant_plan", "fiducials_mm": fid["points_mm"]}
    (tmp_path / "p.json").write_text(json.dumps(plan))
    assert load_named_points(tmp_path / "p.json").names == names


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("A 1 2 3\n4 5 6\nC 7 8 9\n", r"point 2: got no name, expected a name on every line"),
        ("A 1 2 3\nA 4 5 6\nC 7 8 9\n", r"names: got 'A' given twice, expected unique names"),
        ('{"kind": "dentnav.fiducials", "units": "mm"}', r"points_mm: got missing"),
        ('{"kind": "dentnav.fiducials", "units": "cm", "points_mm": []}', r"units: got cm"),
        ("   \n", r"empty file"),
    ],
)
def test_load_named_points_malformed(tmp_path, content, match):
    (tmp_path / "x.txt").write_text(content)
    with pytest.raises(FileFormatError, match=match):
        load_named_points(tmp_path / "x.txt")


def test_load_named_points_directory(tmp_path):
    with pytest.raises(FileAccessError, match=r"--ct: got .*expected a file, not a directory"):
        load_named_points(tmp_path, field="--ct")


def test_pair_by_name():
    assert pair_by_name(("a", "b", "c"), ("c", "a", "b")) == [1, 2, 0]
    assert pair_by_name(("a", "b", "c"), None) is None
    with pytest.raises(InputError, match=r"missing \['c'\]; unexpected \['d'\]"):
        pair_by_name(("a", "b", "c"), ("a", "b", "d"))


def test_default_gate_is_the_procedures():
    from navigation.procedure import config

    cls = getattr(config, "ProcedureConfig", None) or config.RunnerConfig
    assert DEFAULT_MAX_FRE == cls().max_fre
