import json

import numpy as np
import pytest
from scipy import ndimage

from planning.dicom import read_dicom_series
from planning.errors import FileAccessError, InputError
from planning.phantom import HU, PhantomSpec, default_plan, make_phantom, write_phantom
from planning.plan import ImplantPlan

MM = 1e-3


@pytest.fixture(scope="module")
def phantom():
    return make_phantom()


def test_written_series_reads_back_with_the_same_geometry(tmp_path, phantom):
    files = write_phantom(tmp_path / "ph")
    assert len(files.slices) == 60
    vol = read_dicom_series(files.ct_dir)
    np.testing.assert_allclose(vol.A_ct_voxel, phantom.volume.A_ct_voxel, atol=1e-12)
    assert vol.hu.shape == (60, 120, 80)
    assert np.max(np.abs(vol.hu - phantom.volume.hu)) <= 0.5 + 1e-3  # HU rounded to integers
    plan = ImplantPlan.load(files.plan)
    assert plan.ct.series_uid == vol.series_uid == files.series_uid
    assert plan.to_dict() == phantom.plan.to_dict()
    fid = json.loads(files.fiducials.read_text())
    assert fid["points_mm"] == plan.to_dict()["fiducials_mm"] and fid["frame"] == "ct"


def test_anatomy_where_the_plan_says(phantom):
    vol, plan = phantom.volume, phantom.plan
    imp = plan.implant(36)
    assert imp.fdi.label == "36 (lower left first molar)"
    # beads are bright at the fiducial centres, the canal is dark inside cortical bone
    assert np.all(vol.sample(plan.fiducial_points()) > 2000)
    nerve = plan.safety.nerves[0]
    inner = nerve.points[3:-3]
    assert np.all(vol.sample(inner) < 200)
    wall = inner + np.array([0, 0, nerve.radius + 0.25 * MM])
    assert np.all(vol.sample(wall) > vol.sample(inner) + 300)  # thin wall, partial volume
    # along the implant path: cortical crest, then cancellous bone
    assert vol.sample(imp.point_at(1.0 * MM)) > 1000
    assert abs(vol.sample(imp.point_at(6 * MM)) - HU["cancellous"]) < 100
    assert vol.sample(imp.entry + np.array([0, 0, 0.012])) < -900  # air above the stent
    for root in plan.safety.obstacles:
        assert vol.sample((root.start + root.end) / 2) > 1500


def test_bead_centroids_match_the_fiducials(phantom):
    vol, plan = phantom.volume, phantom.plan
    labels, n = ndimage.label(vol.hu > 2000)
    assert n == len(plan.fiducials)
    com = ndimage.center_of_mass(vol.hu, labels, range(1, n + 1))
    found = vol.voxel_to_ct(np.asarray(com)[:, ::-1])
    for p in plan.fiducial_points():
        assert np.min(np.linalg.norm(found - p, axis=1)) < 0.1 * MM


def test_spread_stent_fixes_rotation():
    """The spread stent: PLM1/PLM3 as before, PLM2/PLM4 on the buccal flange (in acrylic,
    11.5 mm below and 14.8 mm buccal of the occlusal beads); the localised beads match."""
    from navigation.guidance.uncertainty import registration_covariance
    from planning.fiducials import localise_beads

    spread = make_phantom(PhantomSpec(stent="spread", n_fiducials=4, noise_hu=0.0))
    narrow = default_plan(PhantomSpec())
    P = spread.plan.fiducial_points()
    np.testing.assert_allclose(P[[0, 2]], narrow.fiducial_points()[[0, 2]])
    assert P[1, 2] - P[0, 2] == pytest.approx(-11.5 * MM) and P[1, 0] - P[0, 0] == pytest.approx(
        14.8 * MM
    )
    assert "spread stent" in spread.plan.description
    vol = spread.volume
    # the flange is acrylic around the flange beads, air beyond it
    for q in P[[1, 3]]:
        assert abs(vol.sample(q + np.array([1.6 * MM, 0, 0])) - HU["stent"]) < 150
        assert vol.sample(q + np.array([3.0 * MM, 0, 0])) < -800
    # at the phantom's 0.5 mm voxels, hard-voxelised, the occlusal beads 0.5 mm under the
    # acrylic/air step: localised to < 0.2 mm, within 3 of their own FLE estimates
    loc = localise_beads(vol, expected=4).match(spread.plan.fiducials)
    for name, bead in loc.items():
        e = np.linalg.norm(bead.centre - spread.plan.fiducials[name])
        assert e < 0.2 * MM and e < 3 * bead.fle
    # an isotropic FLE predicts a lower TRE at the apex than the narrow triangle (3 or 4 beads)
    apex = spread.plan.implant().apex

    def tre(points):
        return float(np.sqrt(np.trace(registration_covariance(points, apex, 0.3 * MM))))

    narrow4 = default_plan(PhantomSpec(n_fiducials=4)).fiducial_points()
    assert tre(P) < 0.8 * tre(narrow4) and tre(P) < 0.6 * tre(narrow.fiducial_points())


def test_default_plan_is_safe_with_known_margins(phantom):
    report = phantom.plan.check()
    assert report.safe
    d = {c.structure: c.distance for c in report.clearances}
    assert d["IAN left"] == pytest.approx(2.5 * MM, abs=0.1 * MM)
    assert d["35"] == pytest.approx(8.5 * MM - 2.05 * MM - 2.3 * MM, abs=1e-6)
    assert d["37"] == pytest.approx(9.5 * MM - 2.05 * MM - 2.8 * MM, abs=1e-6)


def test_more_fiducials_and_seeded_noise():
    a = make_phantom(PhantomSpec(n_fiducials=4, voxel=1 * MM, seed=3))
    b = make_phantom(PhantomSpec(n_fiducials=4, voxel=1 * MM, seed=3))
    assert a.plan.fiducial_names == ("PLM1", "PLM2", "PLM3", "PLM4")
    np.testing.assert_array_equal(a.volume.hu, b.volume.hu)
    assert a.volume.hu.shape == (30, 60, 40)
    assert default_plan(PhantomSpec(n_fiducials=5)).fiducial_points().shape == (5, 3)


def test_refuses_non_empty_directory_unless_forced(tmp_path):
    out = tmp_path / "ph"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with pytest.raises(FileAccessError, match=r"--out: got .*expected a new or empty directory"):
        write_phantom(out)
    write_phantom(out, PhantomSpec(voxel=0.5 * MM), force=True)
    files = write_phantom(out, PhantomSpec(voxel=1.0 * MM), force=True)
    assert len(list(files.ct_dir.glob("*.dcm"))) == 30  # no stale slices mixed in
    assert read_dicom_series(files.ct_dir).spacing == pytest.approx([1 * MM] * 3)
    assert (out / "keep.txt").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileAccessError, match=r"--out: got .*expected a directory"):
        write_phantom(tmp_path / "file")


@pytest.mark.parametrize(
    ("kw", "pattern"),
    [
        ({"voxel": 0.5}, r"voxel: got 0\.5 m, expected 0\.1–2 mm"),
        ({"size": (40, 60, 30)}, r"size: got .*in metres"),
        ({"n_fiducials": 2}, r"n_fiducials: got 2, expected 3 to 6"),
        ({"noise_hu": -1.0}, r"noise_hu: got -1, expected a finite σ"),
        ({"noise_hu": float("nan")}, r"noise_hu: got nan"),
        ({"blur_voxels": float("inf")}, r"blur_voxels: got inf"),
        ({"seed": -1}, r"seed: got -1, expected an integer 0–4294967295"),
        ({"voxel": 0.1 * MM}, r"voxel: got 0\.0001 m: 72 M voxels, expected at most 30 M"),
        ({"seed": 1.5}, r"seed: got 1\.5"),
        ({"stent": "wide"}, r"stent: got wide, expected narrow or spread"),
    ],
)
def test_spec_validation(kw, pattern):
    with pytest.raises(InputError, match=pattern):
        PhantomSpec(**kw)


def test_failed_write_leaves_nothing_half_written(tmp_path, monkeypatch):
    import planning.phantom as ph

    def broken(volume, directory, **kw):
        (directory / "CT0001.dcm").write_bytes(b"partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ph, "write_dicom_series", broken)
    out = tmp_path / "new"
    with pytest.raises(FileAccessError, match=r"cannot write the phantom in .*No space left"):
        write_phantom(out, PhantomSpec(voxel=1 * MM))
    assert not out.exists()  # created by the call: removed again
    monkeypatch.undo()
    old = write_phantom(tmp_path / "old", PhantomSpec(voxel=1 * MM))
    monkeypatch.setattr(ph, "write_dicom_series", broken)
    with pytest.raises(FileAccessError):
        write_phantom(old.directory, PhantomSpec(voxel=1 * MM, seed=4), force=True)
    assert sorted(p.name for p in old.directory.iterdir()) == ["ct", "fiducials.json", "plan.json"]
    assert read_dicom_series(old.ct_dir).series_uid == old.series_uid  # the old series, whole
