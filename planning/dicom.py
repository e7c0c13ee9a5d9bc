"""DICOM CT series in and out (pydicom), converting mm at the file boundary.

Reading (:func:`read_dicom_series`) follows the DICOM geometry rules: pixel
``(row r, column c)`` of a slice lies at ``IPP + c·Δc·X + r·Δr·Y`` where ``X``/``Y``
are the two ImageOrientationPatient direction cosines and ``PixelSpacing = (Δr,
Δc)``.  Slices are sorted by their position along ``X × Y``; the spacing is taken
from the positions (not SliceThickness) and must be uniform: a gap that is a
multiple of the spacing is reported as missing slice(s), any other irregular gap as
inconsistent spacing, both naming the files either side.

Writing (:func:`write_dicom_series`) produces a real CT Image Storage series
(one file per slice, int16 with RescaleSlope/Intercept, explicit VR little endian),
each file written atomically.
"""

from __future__ import annotations

import datetime as _dt
import io
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pydicom
from pydicom.dataset import FileDataset, FileMetaDataset
from pydicom.errors import InvalidDicomError
from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid
from pydicom.valuerep import format_number_as_ds

from planning.atomic import PUBLIC, atomic_write_bytes
from planning.ct import CTVolume
from planning.errors import FileAccessError, FileFormatError

MM = 1e-3
_REQUIRED = (
    "SeriesInstanceUID",
    "ImagePositionPatient",
    "ImageOrientationPatient",
    "PixelSpacing",
    "Rows",
    "Columns",
    "PixelData",
)
#: Relative tolerance on a slice gap before it counts as irregular.
GAP_RTOL = 0.01
#: SOP classes read as CT: CT Image Storage and Enhanced / Legacy Converted Enhanced CT.
CT_SOP_CLASSES = frozenset(
    {str(CTImageStorage), "1.2.840.10008.5.1.4.1.1.2.1", "1.2.840.10008.5.1.4.1.1.2.2"}
)


def _files(source: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]) -> list[Path]:
    if isinstance(source, (str, os.PathLike)):
        root = Path(source)
        if root.is_dir():
            return sorted(p for p in root.iterdir() if p.is_file() and not p.name.startswith("."))
        if root.is_file():
            return [root]
        raise FileAccessError(
            field="DICOM series", value=str(root), expected="an existing directory or file"
        )
    return [Path(p) for p in source]


def _read(path: Path) -> pydicom.Dataset | None:
    try:
        return pydicom.dcmread(path)
    except InvalidDicomError:
        if path.suffix.lower() == ".dcm":
            raise FileFormatError("not a DICOM file (no DICM preamble)", path=path) from None
        return None  # a README or other non-DICOM file beside the series
    except OSError as exc:
        raise FileAccessError(f"cannot read {path}: {exc.strerror or exc}") from None
    except Exception as exc:  # pydicom raises various errors on truncated files
        raise FileFormatError(f"unreadable DICOM ({exc})", path=path) from None


def _check_ct(ds: pydicom.Dataset, path: Path) -> None:
    """Refuse a slice that is not CT: Hounsfield units and the plan's geometry need a CT
    (an MR or a secondary capture has intensities, not HU)."""
    modality = str(getattr(ds, "Modality", "") or "").strip().upper()
    if modality != "CT":
        raise FileFormatError(
            "not a CT series: its intensities are not Hounsfield units",
            field="Modality",
            value=modality or "missing",
            expected="CT",
            path=path,
        )
    sop = str(getattr(ds, "SOPClassUID", "") or "")
    if sop and sop not in CT_SOP_CLASSES:
        raise FileFormatError(
            "not a CT image",
            field="SOPClassUID",
            value=sop,
            expected=f"CT Image Storage ({CTImageStorage})",
            path=path,
        )


def read_dicom_series(
    source: str | os.PathLike[str] | Iterable[str | os.PathLike[str]], series_uid: str | None = None
) -> CTVolume:
    """Read one CT series (a directory or a list of files) into a :class:`CTVolume`.

    Raises :class:`FileFormatError` naming the file for a slice that is not CT (its
    ``Modality``, e.g. an MR series), a missing tag, mixed geometry, duplicate positions,
    missing slices or inconsistent spacing; and when the directory holds several series and
    ``series_uid`` does not pick one.
    """
    entries = []
    for path in _files(source):
        ds = _read(path)
        if ds is None:
            continue
        for tag in _REQUIRED:
            if tag not in ds:
                raise FileFormatError(
                    "truncated or incomplete slice",
                    field=tag,
                    value="missing",
                    expected="present in every slice",
                    path=path,
                )
        uid = str(ds.SeriesInstanceUID)
        if series_uid is not None and uid != series_uid:
            continue
        _check_ct(ds, path)
        entries.append((path, ds, uid))
    if not entries:
        raise FileFormatError(
            field="DICOM series",
            value=str(source),
            expected="at least two CT slices" + (f" of series {series_uid}" if series_uid else ""),
        )
    uids = sorted({u for _, _, u in entries})
    if len(uids) > 1:
        raise FileFormatError(
            field="SeriesInstanceUID",
            value=f"{len(uids)} series: {uids}",
            expected="one series (pass series_uid to choose)",
        )
    path0, ds0, _ = entries[0]
    iop0 = np.asarray(ds0.ImageOrientationPatient, dtype=np.float64)
    ps0 = np.asarray(ds0.PixelSpacing, dtype=np.float64)
    shape0 = (int(ds0.Rows), int(ds0.Columns))
    X, Y = iop0[:3] / np.linalg.norm(iop0[:3]), iop0[3:] / np.linalg.norm(iop0[3:])
    if abs(X @ Y) > 1e-4 or np.any(ps0 <= 0):
        raise FileFormatError(
            field="ImageOrientationPatient/PixelSpacing",
            value=np.concatenate([iop0, ps0]),
            expected="orthogonal unit directions and positive spacing",
            path=path0,
        )
    normal = np.cross(X, Y)
    for path, ds, _ in entries[1:]:
        iop = np.asarray(ds.ImageOrientationPatient, dtype=np.float64)
        if np.max(np.abs(iop - iop0)) > 1e-4:
            raise FileFormatError(
                field="ImageOrientationPatient",
                value=iop,
                expected=f"{iop0} like {path0.name}",
                path=path,
            )
        ps = np.asarray(ds.PixelSpacing, dtype=np.float64)
        if np.max(np.abs(ps - ps0)) > 1e-6:
            raise FileFormatError(
                field="PixelSpacing", value=ps, expected=f"{ps0} mm like {path0.name}", path=path
            )
        if (int(ds.Rows), int(ds.Columns)) != shape0:
            raise FileFormatError(
                field="Rows×Columns",
                value=(int(ds.Rows), int(ds.Columns)),
                expected=f"{shape0} like {path0.name}",
                path=path,
            )
    ipp = np.asarray([ds.ImagePositionPatient for _, ds, _ in entries], dtype=np.float64)
    pos = ipp @ normal
    order = np.argsort(pos, kind="stable")
    entries = [entries[i] for i in order]
    ipp, pos = ipp[order], pos[order]
    if len(entries) < 2:
        raise FileFormatError(
            field="slices", value=1, expected="at least two slices", path=entries[0][0]
        )
    _check_positions(entries, ipp, pos, normal)
    gaps = np.diff(pos)
    dk = float(np.median(gaps))
    hu = np.empty((len(entries), *shape0), dtype=np.float32)
    for n, (path, ds, _) in enumerate(entries):
        try:
            pixels = ds.pixel_array
        except Exception as exc:
            raise FileFormatError(f"pixel data unreadable ({exc})", path=path) from None
        slope = float(getattr(ds, "RescaleSlope", 1.0))
        intercept = float(getattr(ds, "RescaleIntercept", 0.0))
        hu[n] = pixels.astype(np.float32) * slope + intercept
    A = np.eye(4)
    A[:3, 0] = X * ps0[1] * MM
    A[:3, 1] = Y * ps0[0] * MM
    A[:3, 2] = normal * dk * MM
    A[:3, 3] = ipp[0] * MM
    src = str(source) if isinstance(source, (str, os.PathLike)) else str(entries[0][0].parent)
    return CTVolume(hu, A, uids[0], src)


def _check_positions(entries: list, ipp: np.ndarray, pos: np.ndarray, normal: np.ndarray) -> None:
    """Duplicates, sheared stacks, missing slices and irregular spacing → FileFormatError."""
    gaps = np.diff(pos)
    names = [p.name for p, _, _ in entries]
    for n, g in enumerate(gaps):
        if g < 1e-3:
            raise FileFormatError(
                field="ImagePositionPatient",
                value=ipp[n + 1],
                expected=f"a position distinct from {names[n]} (duplicate slice)",
                path=entries[n + 1][0],
            )
    inplane = (ipp - ipp[0]) - np.outer(pos - pos[0], normal)
    bad = np.flatnonzero(np.linalg.norm(inplane, axis=1) > 0.01)
    if bad.size:
        n = int(bad[0])
        raise FileFormatError(
            field="ImagePositionPatient",
            value=ipp[n],
            expected="slices stacked along the image normal (no gantry tilt)",
            path=entries[n][0],
        )
    ref = float(np.median(gaps)) if len(gaps) >= 3 else float(np.min(gaps))
    for n, g in enumerate(gaps):
        if abs(g - ref) <= GAP_RTOL * ref + 1e-4:
            continue
        ratio = g / ref
        where = (
            f"between {names[n]} (at {pos[n]:.3f} mm) and {names[n + 1]} (at {pos[n + 1]:.3f} mm)"
        )
        if ratio > 1.5 and abs(ratio - round(ratio)) < 0.1:
            raise FileFormatError(
                f"{round(ratio) - 1} missing slice(s) {where}",
                field="slice gap",
                value=f"{g:.4g} mm",
                expected=f"{ref:.4g} mm",
                path=entries[n + 1][0],
            )
        raise FileFormatError(
            f"inconsistent slice spacing {where}",
            field="slice gap",
            value=f"{g:.4g} mm",
            expected=f"{ref:.4g} mm (uniform)",
            path=entries[n + 1][0],
        )


def _ds(values: Iterable[float]) -> list[str]:
    return [format_number_as_ds(float(v)) for v in values]


def write_dicom_series(
    volume: CTVolume,
    directory: str | os.PathLike[str],
    *,
    patient_name: str = "PHANTOM^JAW",
    patient_id: str = "PHANTOM",
    series_description: str = "dentnav synthetic CT",
    uid_seed: str | None = None,
    rescale_intercept: float = -1024.0,
    mode: int = PUBLIC,
) -> list[Path]:
    """Write ``volume`` as a CT Image Storage series, one ``CT0001.dcm``… per slice.

    HU are rounded to integers and stored as int16 ``HU − rescale_intercept`` (values
    outside the int16 range are clipped).  The series UID is ``volume.series_uid`` when
    set; ``uid_seed`` makes the other UIDs reproducible.
    Returns the written paths in slice order.
    """
    out = Path(directory)
    if not out.is_dir():
        raise FileAccessError(field="directory", value=str(out), expected="an existing directory")
    A = volume.A_ct_voxel
    sp = volume.spacing / MM
    X, Y = volume.directions.T[:2]  # the slice axis is ±(X × Y): CTVolume axes are orthogonal
    seed = uid_seed if uid_seed is not None else os.urandom(16).hex()

    def uid(*parts: str) -> str:
        return generate_uid(entropy_srcs=[seed, *parts])

    study, series, frame = uid("study"), volume.series_uid or uid("series"), uid("frame")
    now = _dt.datetime.now()
    stored = np.clip(np.rint(volume.hu - rescale_intercept), -32768, 32767).astype(np.int16)
    paths = []
    for k in range(volume.hu.shape[0]):
        sop = uid("sop", str(k))
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = sop
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = FileDataset(None, {}, file_meta=meta, preamble=b"\0" * 128)
        ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, sop
        ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.FrameOfReferenceUID = study, series, frame
        ds.Modality, ds.Manufacturer = "CT", "dentnav"
        ds.PatientName, ds.PatientID = patient_name, patient_id
        ds.PatientBirthDate, ds.PatientSex = "", "O"
        ds.StudyDate = ds.SeriesDate = ds.ContentDate = now.strftime("%Y%m%d")
        ds.StudyTime = ds.SeriesTime = ds.ContentTime = now.strftime("%H%M%S")
        ds.StudyID, ds.SeriesNumber, ds.InstanceNumber = "1", 1, k + 1
        ds.AccessionNumber, ds.ReferringPhysicianName, ds.PositionReferenceIndicator = "", "", ""
        ds.SeriesDescription, ds.ImageType = series_description, ["ORIGINAL", "PRIMARY", "AXIAL"]
        pos = (A @ np.array([0.0, 0.0, k, 1.0]))[:3] / MM
        ds.ImagePositionPatient = _ds(pos)
        ds.ImageOrientationPatient = _ds(np.concatenate([X, Y]))
        ds.SliceLocation = format_number_as_ds(float(pos @ np.cross(X, Y)))
        ds.PixelSpacing = _ds((sp[1], sp[0]))
        ds.SliceThickness = ds.SpacingBetweenSlices = format_number_as_ds(float(sp[2]))
        ds.Rows, ds.Columns = stored.shape[1], stored.shape[2]
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
        ds.RescaleIntercept = format_number_as_ds(float(rescale_intercept))
        ds.RescaleSlope, ds.RescaleType = "1", "HU"
        ds.WindowCenter, ds.WindowWidth = "400", "2000"
        ds.PixelData = stored[k].tobytes()
        buf = io.BytesIO()
        ds.save_as(buf, enforce_file_format=True)
        paths.append(atomic_write_bytes(out / f"CT{k + 1:04d}.dcm", buf.getvalue(), mode))
    return paths
