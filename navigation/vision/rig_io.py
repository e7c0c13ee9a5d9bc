"""Load and save a stereo rig as OpenCV FileStorage YAML.

The file holds what ``cv2.stereoCalibrate`` returns, under the names its users keep:

    K1, D1   left camera matrix [px] and distortion (k1 k2 p1 p2 k3)
    K2, D2   right camera matrix and distortion
    R, T     x_right = R @ x_left + T, with T in **millimetres**
    image_size  [width, height] [px]

``M1``/``M2`` (OpenCV's ``stereo_calib`` sample) and ``cameraMatrix1``/``distCoeffs1``...
are read as aliases of ``K1``/``D1``....  An optional ``T_units`` (``mm`` or ``m``)
overrides the millimetre convention.  Writing goes through ``cv2.FileStorage`` in memory
and :func:`planning.atomic.atomic_write_text`, so a rig file is never half-written.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from navigation.vision.camera import PinholeCamera, StereoRig
from planning.atomic import atomic_write_text
from planning.errors import FileAccessError, FileFormatError, InputError, UnitsError

#: Accepted key names, canonical first.
ALIASES: dict[str, tuple[str, ...]] = {
    "K1": ("K1", "M1", "cameraMatrix1", "camera_matrix_1"),
    "D1": ("D1", "distCoeffs1", "dist_coeffs_1"),
    "K2": ("K2", "M2", "cameraMatrix2", "camera_matrix_2"),
    "D2": ("D2", "distCoeffs2", "dist_coeffs_2"),
    "R": ("R",),
    "T": ("T",),
    "image_size": ("image_size", "imageSize", "image_width_height"),
}

_READ = cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY
_WRITE = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML


def rig_to_yaml(rig: StereoRig, rms_px: float | None = None) -> str:
    """The FileStorage YAML text of ``rig`` (``T`` in mm)."""
    if not isinstance(rig, StereoRig):
        raise InputError(field="rig", value=type(rig).__name__, expected="a StereoRig")
    fs = cv2.FileStorage("rig.yaml", _WRITE)
    fs.writeComment("dentnav stereo rig: x_right = R @ x_left + T; T in millimetres")
    fs.write("K1", np.ascontiguousarray(rig.left.K))
    fs.write("D1", rig.left.dist.reshape(1, -1).copy())
    fs.write("K2", np.ascontiguousarray(rig.right.K))
    fs.write("D2", rig.right.dist.reshape(1, -1).copy())
    fs.write("R", np.ascontiguousarray(rig.R))
    fs.write("T", (rig.T * 1000.0).reshape(3, 1))
    fs.startWriteStruct("image_size", cv2.FileNode_SEQ | cv2.FileNode_FLOW)
    for v in rig.left.image_size:
        fs.write("", int(v))
    fs.endWriteStruct()
    fs.write("T_units", "mm")
    if rms_px is not None:
        fs.write("rms_px", float(rms_px))
    return fs.releaseAndGetString()


def save_rig(rig: StereoRig, path: str | os.PathLike[str], rms_px: float | None = None) -> Path:
    """Write ``rig`` to ``path`` atomically (optionally with the calibration's RMS [px])."""
    return atomic_write_text(path, rig_to_yaml(rig, rms_px))


def _node(fs: cv2.FileStorage, key: str, source: str, required: bool = True):
    for name in ALIASES.get(key, (key,)):
        node = fs.getNode(name)
        if not node.isNone():
            return name, node
    if required:
        raise FileFormatError("missing field", path=source, field=key, expected=f"a '{key}' entry")
    return key, None


def _matrix(fs: cv2.FileStorage, key: str, source: str, sizes: tuple[int, ...]) -> np.ndarray:
    name, node = _node(fs, key, source)
    mat = None
    if node.isSeq():
        try:
            mat = np.array([node.at(i).real() for i in range(node.size())], dtype=np.float64)
        except (cv2.error, SystemError):  # pragma: no cover - defensive
            mat = None
    else:
        try:
            mat = node.mat()
        except (cv2.error, SystemError):
            mat = None
    if mat is None:
        raise FileFormatError(
            "malformed field", path=source, field=name, expected="an !!opencv-matrix of numbers"
        )
    mat = np.asarray(mat, dtype=np.float64)
    if mat.size not in sizes:
        raise FileFormatError(
            "malformed field",
            path=source,
            field=name,
            value=f"{mat.size} values (shape {mat.shape})",
            expected=" or ".join(str(s) for s in sizes) + " values",
        )
    if not np.all(np.isfinite(mat)):
        raise FileFormatError(
            "malformed field", path=source, field=name, value=mat, expected="finite numbers"
        )
    return mat


def _image_size(fs: cv2.FileStorage, source: str) -> tuple[int, int]:
    name, node = _node(fs, "image_size", source)
    vals: list[float] = []
    try:
        if node.isMap() and not node.getNode("width").isNone():
            vals = [node.getNode("width").real(), node.getNode("height").real()]
        elif node.isSeq():
            vals = [node.at(i).real() for i in range(node.size())]
        else:
            m = node.mat()
            vals = [] if m is None else [float(v) for v in np.ravel(m)]
    except (cv2.error, SystemError):
        vals = []
    if len(vals) != 2 or not all(np.isfinite(vals)) or any(v <= 0 or v != int(v) for v in vals):
        raise FileFormatError(
            "malformed field",
            path=source,
            field=name,
            value=vals,
            expected="[width, height], two positive integers [px]",
        )
    return int(vals[0]), int(vals[1])


def _dist(fs: cv2.FileStorage, key: str, source: str) -> np.ndarray:
    d = _matrix(fs, key, source, (4, 5, 8, 12, 14)).ravel()
    if d.size > 5:
        if np.any(d[5:] != 0.0):
            raise FileFormatError(
                "unsupported distortion model",
                path=source,
                field=key,
                value=f"{d.size} coefficients, non-zero beyond k3",
                expected="the 5-coefficient model k1 k2 p1 p2 k3",
            )
        d = d[:5]
    return d


def rig_from_yaml(text: str, source: str = "<string>") -> StereoRig:
    """Parse FileStorage YAML text into a :class:`StereoRig` (``source`` names it in errors)."""
    if not text.lstrip().startswith("%YAML"):
        text = "%YAML:1.0\n" + text
    try:
        fs = cv2.FileStorage(text, _READ)
        opened = fs.isOpened()
    except (cv2.error, SystemError) as exc:
        msg = str(exc.__cause__ or exc).strip().splitlines()
        raise FileFormatError(
            f"not OpenCV FileStorage YAML ({msg[-1] if msg else 'parse error'})", path=source
        ) from None
    if not opened:
        raise FileFormatError("not OpenCV FileStorage YAML", path=source)
    try:
        K1 = _matrix(fs, "K1", source, (9,)).reshape(3, 3)
        D1 = _dist(fs, "D1", source)
        K2 = _matrix(fs, "K2", source, (9,)).reshape(3, 3)
        D2 = _dist(fs, "D2", source)
        R = _matrix(fs, "R", source, (9, 3))
        T = _matrix(fs, "T", source, (3,)).ravel()
        size = _image_size(fs, source)
        _, unit_node = _node(fs, "T_units", source, required=False)
        units = "mm" if unit_node is None else unit_node.string().strip().lower()
    finally:
        fs.release()
    if units not in ("mm", "m"):
        raise FileFormatError(
            "malformed field", path=source, field="T_units", value=units, expected="'mm' or 'm'"
        )
    if R.size == 3:  # a Rodrigues vector, as cv2.stereoCalibrate users sometimes store
        R = cv2.Rodrigues(R.reshape(3, 1))[0]
    R = R.reshape(3, 3)
    baseline = float(np.linalg.norm(T))
    if units == "mm":
        if baseline < 1.0:
            raise UnitsError(
                f"{source}: T looks like metres (add 'T_units: m' if it is)",
                field="T",
                value=f"|T| = {baseline:.6g}",
                expected="millimetres (a baseline of 1 mm or more)",
            )
        T = T / 1000.0
    parts: dict[str, object] = {}
    for side, K, D in (("K1", K1, D1), ("K2", K2, D2)):
        try:
            parts[side] = PinholeCamera(K=K, dist=D, image_size=size)
        except InputError as exc:
            raise FileFormatError(
                f"{side}/{'D' + side[1]}: {exc}", path=source, field=side
            ) from None
    try:
        return StereoRig(left=parts["K1"], right=parts["K2"], R=R, T=T)  # type: ignore[arg-type]
    except InputError as exc:
        raise FileFormatError(str(exc), path=source, field=exc.field or "R/T") from None


def load_rig(path: str | os.PathLike[str]) -> StereoRig:
    """Read a rig YAML file (see the module docstring for the fields)."""
    p = Path(path)
    if not p.is_file():
        raise FileAccessError(field="rig", value=str(p), expected="an existing rig YAML file")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"cannot read as text: {exc}", path=p) from None
    return rig_from_yaml(text, str(p))


__all__ = ["ALIASES", "load_rig", "rig_from_yaml", "rig_to_yaml", "save_rig"]
