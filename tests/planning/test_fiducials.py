"""Fiducial beads localised in CT volumes (planning.fiducials) against known bead centres."""

from __future__ import annotations

import numpy as np
import pytest

from planning.ct import CTVolume
from planning.dicom import write_dicom_series
from planning.errors import InputError
from planning.fiducials import BeadSpec, localise_beads, localise_beads_in_series
from planning.phantom_scan import ScanSpec, scan_beads

MM = 1e-3
#: Four beads, 12–40 mm apart, off the voxel grid by a seeded sub-voxel amount.
LAYOUT = np.array([[0, 0, 0], [12, 3, 1], [-4, 20, -8], [6, 40, 0]]) * MM


def centres(seed: int) -> np.ndarray:
    return LAYOUT + np.random.default_rng(seed).uniform(-1, 1, LAYOUT.shape) * MM


def errors(voxel: float, noise: float, streak: float, seeds=range(3)) -> tuple[np.ndarray, list]:
    """|found − true| [m] over beads and seeds, and the estimated FLEs [m]."""
    errs, fles = [], []
    for s in seeds:
        C = centres(s)
        spec = ScanSpec(voxel=voxel, noise_hu=noise, streak_hu=streak)
        loc = localise_beads(scan_beads(C, spec, seed=s), expected=len(C))
        named = loc.match({f"B{i}": c for i, c in enumerate(C)})
        for i, c in enumerate(C):
            errs.append(np.linalg.norm(named[f"B{i}"].centre - c))
            fles.append(named[f"B{i}"].fle)
    return np.array(errs), fles


@pytest.mark.parametrize("voxel", [0.2 * MM, 0.3 * MM, 0.4 * MM])
def test_sub_voxel_accuracy_without_noise(voxel):
    # partial volume + PSF: the weighted centroid is exact to a small fraction of a voxel
    e, _ = errors(voxel, 0.0, 0.0)
    assert e.max() < 0.05 * voxel


@pytest.mark.parametrize("voxel", [0.2 * MM, 0.3 * MM, 0.4 * MM])
def test_accuracy_with_noise_and_streaks(voxel):
    e_noise, _ = errors(voxel, 60.0, 0.0)
    assert e_noise.max() < 0.1 * voxel
    e_streak, fle = errors(voxel, 60.0, 300.0)
    assert e_streak.max() < 0.3 * voxel
    # a streak crossing a bead off its centre pulls it: worse than noise alone
    assert np.sqrt(np.mean(e_streak**2)) > np.sqrt(np.mean(e_noise**2))
    # the estimate is of the size of the error (within 3× of the RMS either way)
    rms, fle_rms = np.sqrt(np.mean(e_streak**2)), np.sqrt(np.mean(np.square(fle)))
    assert rms / 3 < fle_rms < 3 * rms


def test_fle_grows_with_the_voxel():
    fles = [np.mean(errors(v, 60.0, 0.0, seeds=[0])[1]) for v in (0.2 * MM, 0.3 * MM, 0.4 * MM)]
    assert fles[0] < fles[1] < fles[2]


def test_quality_figures_and_dict():
    C = centres(1)
    loc = localise_beads(scan_beads(C, ScanSpec(voxel=0.3 * MM), seed=1), expected=4)
    assert loc.rejected == ()
    assert loc.points.shape == (4, 3)
    for b in loc.beads:
        assert 1.4 * MM < b.diameter < 2.1 * MM  # the thresholded core of a 2 mm bead
        assert 1.0 <= b.elongation < 1.2
        assert 2500 < b.contrast < 3200
        assert 30 < b.noise_hu < 90  # the background's robust σ: ~60 HU plus streaks
    d = loc.to_dict()
    assert d["voxel_mm"] == pytest.approx([0.3, 0.3, 0.3])
    assert len(d["beads"]) == 4 and d["fle_rms_mm"] == pytest.approx(loc.fle_rms / MM)


def test_a_background_gradient_does_not_pull_the_centre():
    # a bone edge nearby: the background rises ~130 HU across a bead's shell
    C = centres(2)
    vol = scan_beads(C, ScanSpec(voxel=0.3 * MM, noise_hu=20.0, streak_hu=0.0), seed=2)
    ijk = np.indices(vol.hu.shape)[::-1].reshape(3, -1).T
    x = vol.voxel_to_ct(ijk)[:, 0].reshape(vol.hu.shape)
    ramp = CTVolume(vol.hu + (x - x.min()) / MM * 30.0, vol.A_ct_voxel)  # 30 HU/mm along x
    e = [
        np.linalg.norm(b.centre - C[i])
        for i, b in localise_beads(ramp, expected=4).match({i: c for i, c in enumerate(C)}).items()
    ]
    assert max(e) < 0.02 * MM


def test_dicom_round_trip(tmp_path):
    C = centres(3)
    vol = scan_beads(C, ScanSpec(voxel=0.3 * MM), seed=3)
    (tmp_path / "ct").mkdir()
    write_dicom_series(vol, tmp_path / "ct", uid_seed="beads")
    loc = localise_beads_in_series(tmp_path / "ct", expected=4)
    named = loc.match({i: c for i, c in enumerate(C)})
    assert max(np.linalg.norm(named[i].centre - C[i]) for i in range(4)) < 0.1 * MM


def _volume_with(extra: np.ndarray, voxel: float = 0.3 * MM) -> CTVolume:
    C = np.vstack([LAYOUT[:2], extra])
    return scan_beads(C, ScanSpec(voxel=voxel, noise_hu=0.0, streak_hu=0.0), seed=0)


def test_gate_rejects_merged_beads_and_specks():
    # two beads 1.2 mm apart merge into one component: elongated
    merged = _volume_with(np.array([[0, 20e-3, 0], [1.2e-3, 20e-3, 0]]))
    loc = localise_beads(merged)
    assert len(loc.beads) == 2 and len(loc.rejected) == 1
    assert "elongation 1.51, expected ≤ 1.5" in loc.rejected[0]
    # a 6 mm ball (a crown, an implant head): too large
    big = scan_beads(
        [[0, 0, 0]], ScanSpec(voxel=0.3 * MM, bead_radius=3 * MM, noise_hu=0, streak_hu=0)
    )
    loc = localise_beads(big)
    assert loc.beads == () and "equivalent diameter 5." in loc.rejected[0]
    # a 0.5 mm speck of metal: too small for a 2 mm bead
    small = scan_beads(
        [[0, 0, 0]],
        ScanSpec(voxel=0.2 * MM, bead_radius=0.3 * MM, bead_hu=20000, noise_hu=0, streak_hu=0),
    )
    assert localise_beads(small).beads == ()
    with pytest.raises(InputError, match=r"CT beads: got 0 found, expected 1 \(rejected: .*"
                       r"equivalent diameter 0\.\d+ mm, expected 1\.00–3\.00 mm"):  # fmt: skip
        localise_beads(small, expected=1)


def test_gate_rejects_a_rod():
    vol = scan_beads([[0, 0, 0]], ScanSpec(voxel=0.3 * MM, noise_hu=0, streak_hu=0, psf=0.25 * MM))
    hu = vol.hu.copy()
    k, j, i = np.array(hu.shape) // 2
    hu[k - 1 : k + 2, j - 1 : j + 2, i - 8 : i + 9] = 3000.0  # a 5 mm wire through the bead
    loc = localise_beads(CTVolume(hu, vol.A_ct_voxel), BeadSpec(size_range=(0.5, 2.0)))
    assert loc.beads == () and "elongation" in loc.rejected[0]


def test_bead_at_the_edge_is_rejected():
    vol = scan_beads([[0, 0, 0]], ScanSpec(voxel=0.3 * MM, noise_hu=0, streak_hu=0))
    cut = CTVolume(vol.hu[:, :, : vol.hu.shape[2] // 2 + 2], vol.A_ct_voxel)
    loc = localise_beads(cut)
    assert loc.beads == () and "leaves the volume" in loc.rejected[0]


def test_match_names_and_refuses_a_missing_bead():
    C = centres(0)
    loc = localise_beads(scan_beads(C, ScanSpec(voxel=0.3 * MM), seed=0))
    named = loc.match({"PLM2": C[1], "PLM1": C[0]})
    assert list(named) == ["PLM2", "PLM1"]
    assert np.linalg.norm(named["PLM2"].centre - C[1]) < 0.1 * MM
    with pytest.raises(InputError, match=r"CT bead PLM9: got nearest bead \d+\.\d\d mm from "
                       r"the expected position, expected a bead within 3 mm"):  # fmt: skip
        loc.match({"PLM1": C[0], "PLM9": C[0] + [0, 0, 0.02]})
    with pytest.raises(InputError, match=r"expected: got \{\}, expected at least one"):
        loc.match({})


def test_refusals():
    vol = scan_beads([[0, 0, 0]], ScanSpec(voxel=0.3 * MM))
    with pytest.raises(InputError, match=r"volume: got ndarray, expected a CTVolume"):
        localise_beads(vol.hu)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"expected: got 0, expected an integer ≥ 1 or None"):
        localise_beads(vol, expected=0)
    coarse = CTVolume.from_array(np.zeros((10, 10, 10)), (1.5 * MM,) * 3)
    with pytest.raises(InputError, match=r"voxel spacing: got 1\.5 mm, expected ≤ half the bead"):
        localise_beads(coarse)
    with pytest.raises(InputError, match=r"diameter: got 0\.05 m, expected 0\.3–10 mm"):
        BeadSpec(diameter=0.05)
    with pytest.raises(InputError, match=r"size_range: got \(1\.2, 2\.0\)"):
        BeadSpec(size_range=(1.2, 2.0))
    with pytest.raises(InputError, match=r"max_elongation: got 0\.5, expected ≥ 1"):
        BeadSpec(max_elongation=0.5)
    with pytest.raises(InputError, match=r"voxel: got 0\.002, expected"):
        ScanSpec(voxel=2 * MM)
    with pytest.raises(InputError, match=r"streaks: got 1\.5, expected an integer 0–10"):
        ScanSpec(streaks=1.5)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"centres: got 0, expected at least one bead"):
        scan_beads(np.zeros((0, 3)))
