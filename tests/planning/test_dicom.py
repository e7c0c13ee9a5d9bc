import numpy as np
import pydicom
import pytest
from pydicom.uid import CTImageStorage

from planning.ct import CTVolume
from planning.dicom import read_dicom_series, write_dicom_series
from planning.errors import FileAccessError, FileFormatError
from planning.se3 import random_transform

MM = 1e-3


def volume(seed=0, T=None, shape=(8, 12, 10), spacing=(0.4 * MM, 0.5 * MM, 0.8 * MM)):
    rng = np.random.default_rng(seed)
    T = random_transform(rng, 1.2, 0.1) if T is None else T
    hu = rng.integers(-1000, 3000, size=shape).astype(float)
    return CTVolume.from_array(hu, spacing, T[:3, 3], T[:3, :3])


def series(tmp_path, vol=None, **kw):
    vol = volume() if vol is None else vol
    paths = write_dicom_series(vol, tmp_path, uid_seed="t", **kw)
    return vol, paths


def test_write_read_geometry_identical(tmp_path):
    vol, paths = series(tmp_path)
    assert [p.name for p in paths][:2] == ["CT0001.dcm", "CT0002.dcm"] and len(paths) == 8
    back = read_dicom_series(tmp_path)
    np.testing.assert_allclose(back.A_ct_voxel, vol.A_ct_voxel, atol=1e-12)
    np.testing.assert_array_equal(back.hu, vol.hu)
    assert back.dims == vol.dims and back.series_uid
    ds = pydicom.dcmread(paths[3])
    assert ds.SOPClassUID == CTImageStorage and ds.Modality == "CT"
    assert ds.pixel_array.dtype == np.int16 and float(ds.RescaleIntercept) == -1024.0
    assert int(ds.InstanceNumber) == 4 and float(ds.SliceThickness) == pytest.approx(0.8)


def test_file_order_does_not_matter(tmp_path):
    vol, paths = series(tmp_path)
    shuffled = list(np.random.default_rng(3).permutation([str(p) for p in paths]))
    back = read_dicom_series(shuffled)
    np.testing.assert_allclose(back.A_ct_voxel, vol.A_ct_voxel, atol=1e-12)
    np.testing.assert_array_equal(back.hu, vol.hu)


def test_left_handed_stack_reads_back_the_same_anatomy(tmp_path):
    T = random_transform(np.random.default_rng(7), 1.0, 0.05)
    T[:3, 2] *= -1  # slices stacked against row × column
    vol = volume(1, T)
    series(tmp_path, vol)
    back = read_dicom_series(tmp_path)
    assert np.linalg.det(back.directions) > 0
    rng = np.random.default_rng(8)
    p = vol.voxel_to_ct(rng.uniform(0, 7, (40, 3)))
    np.testing.assert_allclose(back.sample(p), vol.sample(p), atol=1e-3)


def test_missing_slice_named(tmp_path):
    _, paths = series(tmp_path)
    paths[4].unlink()
    with pytest.raises(
        FileFormatError,
        match=r"slice gap: got 1\.6 mm, expected 0\.8 mm \(.*CT0006\.dcm: "
        r"1 missing slice\(s\) between CT0004\.dcm .* and CT0006\.dcm",
    ):
        read_dicom_series(tmp_path)


def _edit(path, **tags):
    ds = pydicom.dcmread(path)
    for k, v in tags.items():
        setattr(ds, k, v)
    ds.save_as(path)


def test_inconsistent_spacing_named(tmp_path):
    vol, paths = series(tmp_path)
    ds = pydicom.dcmread(paths[5])
    normal = np.cross(vol.directions[:, 0], vol.directions[:, 1])
    pos = np.asarray(ds.ImagePositionPatient, float) + 0.3 * normal
    _edit(paths[5], ImagePositionPatient=[f"{v:.6f}" for v in pos])
    with pytest.raises(
        FileFormatError,
        match=r"slice gap: got 1\.1 mm, expected 0\.8 mm \(uniform\) \(.*CT0006\.dcm: "
        r"inconsistent slice spacing between CT0005\.dcm",
    ):
        read_dicom_series(tmp_path)


def test_duplicate_slice(tmp_path):
    _, paths = series(tmp_path)
    ipp = pydicom.dcmread(paths[2]).ImagePositionPatient
    _edit(paths[3], ImagePositionPatient=ipp)
    with pytest.raises(FileFormatError, match=r"duplicate slice"):
        read_dicom_series(tmp_path)


def test_mixed_geometry_refused(tmp_path):
    _, paths = series(tmp_path)
    _edit(paths[2], PixelSpacing=["0.6", "0.4"])
    with pytest.raises(FileFormatError, match=r"PixelSpacing: got \[0\.6, 0\.4\].*CT0003\.dcm"):
        read_dicom_series(tmp_path)


def test_mixed_orientation_refused(tmp_path):
    _, paths = series(tmp_path)
    _edit(paths[1], ImageOrientationPatient=["1", "0", "0", "0", "1", "0"])
    with pytest.raises(FileFormatError, match=r"ImageOrientationPatient: got .*CT0002\.dcm"):
        read_dicom_series(tmp_path)


def test_missing_tag(tmp_path):
    _, paths = series(tmp_path)
    ds = pydicom.dcmread(paths[0])
    del ds.PixelSpacing
    ds.save_as(paths[0])
    with pytest.raises(FileFormatError, match=r"PixelSpacing: got missing.*CT0001\.dcm"):
        read_dicom_series(tmp_path)


def test_two_series_need_a_choice(tmp_path):
    a, _ = series(tmp_path)
    b = CTVolume(a.hu, a.A_ct_voxel, series_uid="1.2.826.0.1.3680043.8.498.1")
    other = tmp_path / "b"
    other.mkdir()
    write_dicom_series(b, other, uid_seed="u")
    for p in other.iterdir():
        p.rename(tmp_path / f"B{p.name}")
    with pytest.raises(FileFormatError, match=r"SeriesInstanceUID: got 2 series"):
        read_dicom_series(tmp_path)
    picked = read_dicom_series(tmp_path, series_uid=b.series_uid)
    assert picked.series_uid == b.series_uid and picked.hu.shape == a.hu.shape


def test_truncated_and_foreign_files(tmp_path):
    _, paths = series(tmp_path)
    (tmp_path / "README.txt").write_text("not dicom")  # ignored
    assert read_dicom_series(tmp_path).hu.shape[0] == 8
    data = paths[2].read_bytes()
    paths[2].write_bytes(data[:-10])  # pixel data cut short
    with pytest.raises(FileFormatError, match=r"CT0003\.dcm: pixel data unreadable"):
        read_dicom_series(tmp_path)
    paths[2].write_bytes(data[: len(data) // 2])  # header cut short
    with pytest.raises(FileFormatError, match=r"got missing.*CT0003\.dcm: truncated"):
        read_dicom_series(tmp_path)
    paths[2].write_bytes(b"garbage" * 50)
    with pytest.raises(FileFormatError, match=r"CT0003\.dcm: not a DICOM file"):
        read_dicom_series(tmp_path)


def test_empty_or_missing_source(tmp_path):
    with pytest.raises(FileFormatError, match=r"DICOM series: got .*expected at least two CT"):
        read_dicom_series(tmp_path)
    with pytest.raises(FileAccessError, match=r"DICOM series: got .*expected an existing"):
        read_dicom_series(tmp_path / "nope")
    vol = volume(shape=(1, 4, 4))
    write_dicom_series(vol, tmp_path)
    with pytest.raises(FileFormatError, match=r"slices: got 1, expected at least two"):
        read_dicom_series(tmp_path)
    with pytest.raises(FileAccessError, match=r"directory: got .*existing directory"):
        write_dicom_series(vol, tmp_path / "nope")


def test_bad_orientation_rows_and_tilt(tmp_path):
    _, paths = series(tmp_path)
    _edit(paths[0], ImageOrientationPatient=["1", "0", "0", "0.1", "1", "0"])
    with pytest.raises(
        FileFormatError,
        match=r"ImageOrientationPatient/PixelSpacing: got .*"
        r"orthogonal unit directions.*CT0001\.dcm",
    ):
        read_dicom_series(tmp_path)


def test_rows_mismatch(tmp_path):
    _, paths = series(tmp_path)
    _edit(paths[2], Rows=11)
    with pytest.raises(FileFormatError, match=r"Rows×Columns: got \(11, 10\), expected \(12, 10\)"):
        read_dicom_series(tmp_path)


def test_gantry_tilt_refused(tmp_path):
    vol, paths = series(tmp_path)
    ds = pydicom.dcmread(paths[3])
    pos = np.asarray(ds.ImagePositionPatient, float) + 1.0 * vol.directions[:, 0]
    _edit(paths[3], ImagePositionPatient=[f"{v:.6f}" for v in pos])
    with pytest.raises(FileFormatError, match=r"ImagePositionPatient: got .*no gantry tilt"):
        read_dicom_series(tmp_path)


def test_unreadable_paths(tmp_path, monkeypatch):
    series(tmp_path)
    with pytest.raises(FileAccessError, match=r"cannot read"):
        read_dicom_series([tmp_path])  # a directory given as a slice file

    def boom(path, *a, **k):
        raise ValueError("bad element length")

    monkeypatch.setattr(pydicom, "dcmread", boom)
    with pytest.raises(FileFormatError, match=r"CT0001\.dcm: unreadable DICOM \(bad element"):
        read_dicom_series(tmp_path)


def test_mr_series_is_not_ct(tmp_path):
    _, paths = series(tmp_path)
    for p in paths:
        _edit(p, Modality="MR")
    with pytest.raises(
        FileFormatError,
        match=r"Modality: got MR, expected CT \(.*CT0001\.dcm: not a CT series: its intensities "
        r"are not Hounsfield units\)",
    ):
        read_dicom_series(tmp_path)


def test_missing_modality_and_mr_sop_class(tmp_path):
    _, paths = series(tmp_path)
    ds = pydicom.dcmread(paths[1])
    del ds.Modality
    ds.save_as(paths[1])
    with pytest.raises(FileFormatError, match=r"Modality: got missing, expected CT.*CT0002"):
        read_dicom_series(tmp_path)
    _edit(paths[1], Modality="CT", SOPClassUID="1.2.840.10008.5.1.4.1.1.4")  # MR Image Storage
    with pytest.raises(FileFormatError, match=r"SOPClassUID: got 1\.2\.840\.10008\.5\.1\.4\.1"):
        read_dicom_series(tmp_path)
