"""A synthetic jaw phantom: CT volume, DICOM series and the matching implant plan.

The phantom is a segment of a left posterior mandible (FDI quadrant 3) in the CT
patient frame (LPS, metres): a bone body running antero-posteriorly (along ``y``)
with a 2 mm cortical shell (1500 HU) around cancellous bone (350 HU), narrower at
the crest, covered by 1.5 mm of gingiva (40 HU); the inferior alveolar nerve canal
(lumen 30 HU, 0.5 mm cortical wall) running along the body and dipping slightly;
the roots of 35 and 37 (dentin, 1900 HU) either side of the edentulous site 36; an
acrylic stent (120 HU) on the ridge carrying radio-opaque fiducial beads (3000 HU,
1 mm radius).  Edges are blurred by a Gaussian (partial volume) and seeded noise
is added.

Two stents (``PhantomSpec.stent``, :data:`STENTS`): ``"narrow"`` (the default, the paper's
layout) has every bead in the occlusal slab, PLM1..3 in a 12 × 44 mm triangle whose
rotation about the ridge only a ±6 mm lever fixes; ``"spread"`` adds a buccal flange
(acrylic over the buccal gingiva down to 12 mm above the base) and puts PLM2 and PLM4 in
it, 11.5 mm below the occlusal beads and 15 mm buccal of them, so the layout fixes every
rotation (at the apex the predicted TRE for an isotropic FLE is 0.55 of the narrow
triangle's).

The default plan places one implant at 36 (Ø 4.1 mm × 10 mm, drilling depth
10.5 mm, tilted 5° buccally) whose clearances are about 2.5 mm to the nerve and
4 mm to the roots, and lists the bead centres as PLM1..PLMn and the nerve polyline
and roots as safety structures — the ground truth the tests and the demo use.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pydicom.uid import generate_uid
from scipy.ndimage import gaussian_filter

from planning.atomic import PUBLIC, atomic_write_json
from planning.ct import AIR_HU, CTVolume
from planning.dicom import write_dicom_series
from planning.errors import FileAccessError, InputError
from planning.plan import CTReference, Implant, ImplantPlan
from planning.safety import NerveCanal, Obstacle, SafetyStructures

MM = 1e-3
HU = {
    "cortical": 1500.0,
    "cancellous": 350.0,
    "gingiva": 40.0,
    "canal": 30.0,
    "canal_wall": 1100.0,
    "dentin": 1900.0,
    "stent": 120.0,
    "bead": 3000.0,
}

# Layout in local phantom millimetres (0 at the centre of voxel (0, 0, 0)).
X_C, Z_BASE, Z_CREST = 20.0, 1.5, 23.5  # ridge centre, bone base and crest
Y_BONE = (2.0, 58.0)
W_BASE, W_CREST = 7.0, 5.0  # bone half-width (bucco-lingual) at base and crest
CORTEX, GINGIVA = 2.0, 1.5
NERVE_R, NERVE_WALL, NERVE_X = 1.3, 0.5, X_C - 1.0  # lingual of the ridge centre
Y_SITE = 30.0  # site 36
ROOTS = (("35", Y_SITE - 8.5, 2.3, 10.5), ("37", Y_SITE + 9.5, 2.8, 11.5))  # name, y, r, z_apex
ROOT_TOP = Z_CREST + 1.0
STENT_Z = (Z_CREST + GINGIVA, Z_CREST + GINGIVA + 3.0)
BEAD_R = 1.0
#: Largest accepted noise σ [HU] and partial-volume blur σ [voxels].
MAX_NOISE_HU, MAX_BLUR_VOXELS = 1000.0, 10.0
#: Largest volume built [voxels]: the build holds a few float64 copies of it in memory.
MAX_VOXELS = 30_000_000
#: Largest accepted RNG seed (numpy seeds are non-negative).
MAX_SEED = 2**32 - 1
#: The narrow stent's beads (x, y) [local mm], all at the occlusal slab's mid-height.
BEADS = (
    (X_C - 6.0, 8.0),
    (X_C + 6.0, 22.0),
    (X_C - 6.0, 52.0),
    (X_C + 6.0, 46.0),
    (X_C - 6.0, 30.0),
    (X_C + 6.0, 56.0),
)
BEAD_Z = (STENT_Z[0] + STENT_Z[1]) / 2
#: The buccal flange: its lower edge [local mm], its thickness over the gingiva [mm], and the
#: x [local mm] of a flange bead at :data:`FLANGE_BEAD_Z` (1.5 mm outside the gingiva).
FLANGE_Z, FLANGE_T, FLANGE_BEAD_Z = 12.0, 4.0, 15.0
FLANGE_BEAD_X = X_C + 8.8
#: Bead centres (x, y, z) [local mm] of each stent, PLM1 first.
STENTS: dict[str, tuple[tuple[float, float, float], ...]] = {
    "narrow": tuple((x, y, BEAD_Z) for x, y in BEADS),
    "spread": (
        (X_C - 6.0, 8.0, BEAD_Z),  # PLM1 lingual, anterior
        (FLANGE_BEAD_X, 22.0, FLANGE_BEAD_Z),  # PLM2 buccal flange, anterior
        (X_C - 6.0, 52.0, BEAD_Z),  # PLM3 lingual, posterior
        (FLANGE_BEAD_X, 46.0, FLANGE_BEAD_Z),  # PLM4 buccal flange, posterior
        (X_C - 6.0, 30.0, BEAD_Z),
        (X_C + 6.0, 56.0, BEAD_Z),
    ),
}


def bead_positions(spec: PhantomSpec) -> tuple[tuple[float, float, float], ...]:
    """The bead centres (x, y, z) [local mm] of ``spec``'s stent, PLM1 first."""
    return STENTS[spec.stent][: spec.n_fiducials]


def nerve_z(y: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Height [local mm] of the canal centre at ``y`` [local mm]."""
    return 6.5 + 1.0 * np.sin(np.pi * (np.asarray(y, dtype=np.float64) - Y_BONE[0]) / 56.0)


@dataclass(frozen=True)
class PhantomSpec:
    """Size [m] (x, y, z), voxel pitch [m], ct position [m] of voxel (0, 0, 0), number of
    fiducial beads (3–6), noise σ [HU], partial-volume blur σ [voxels], RNG seed, and the
    ``stent`` (:data:`STENTS`: ``"narrow"`` or ``"spread"``)."""

    size: tuple[float, float, float] = (40 * MM, 60 * MM, 30 * MM)
    voxel: float = 0.5 * MM
    origin: tuple[float, float, float] = (20 * MM, -45 * MM, -75 * MM)
    n_fiducials: int = 3
    noise_hu: float = 20.0
    blur_voxels: float = 0.6
    seed: int = 0
    stent: str = "narrow"

    def __post_init__(self) -> None:
        if self.stent not in STENTS:
            raise InputError(field="stent", value=self.stent, expected=" or ".join(STENTS))
        if not (0.1 * MM <= self.voxel <= 2 * MM):
            raise InputError(
                field="voxel", value=f"{self.voxel:g} m", expected="0.1–2 mm in metres"
            )
        if any(not (20 * MM <= s <= 200 * MM) for s in self.size[:2]) or not (
            30 * MM <= self.size[2] <= 200 * MM
        ):
            raise InputError(
                field="size",
                value=self.size,
                expected="x, y ≥ 20 mm and z ≥ 30 mm, each ≤ 200 mm, in metres",
            )
        if self.n_voxels > MAX_VOXELS:
            raise InputError(
                field="voxel",
                value=f"{self.voxel:g} m: {self.n_voxels / 1e6:.0f} M voxels",
                expected=f"at most {MAX_VOXELS / 1e6:.0f} M voxels (a coarser voxel)",
            )
        if not (3 <= self.n_fiducials <= len(BEADS)):
            raise InputError(
                field="n_fiducials", value=self.n_fiducials, expected=f"3 to {len(BEADS)}"
            )
        if not (math.isfinite(self.noise_hu) and 0.0 <= self.noise_hu <= MAX_NOISE_HU):
            raise InputError(
                field="noise_hu", value=self.noise_hu, expected=f"a finite σ 0–{MAX_NOISE_HU:g} HU"
            )
        if not (math.isfinite(self.blur_voxels) and 0.0 <= self.blur_voxels <= MAX_BLUR_VOXELS):
            raise InputError(
                field="blur_voxels",
                value=self.blur_voxels,
                expected=f"a finite σ 0–{MAX_BLUR_VOXELS:g} voxels",
            )
        if (
            not isinstance(self.seed, (int, np.integer))
            or isinstance(self.seed, bool)
            or not 0 <= self.seed <= MAX_SEED
        ):
            raise InputError(field="seed", value=self.seed, expected=f"an integer 0–{MAX_SEED}")

    @property
    def n_voxels(self) -> int:
        """Number of voxels of the volume."""
        return int(np.prod([round(s / self.voxel) for s in self.size]))


@dataclass(frozen=True)
class Phantom:
    """The synthetic CT and its ground-truth plan."""

    volume: CTVolume
    plan: ImplantPlan
    spec: PhantomSpec


def _superellipse(dx: np.ndarray, dz: np.ndarray, a: np.ndarray, b: float) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return (np.abs(dx / a) ** 4 + np.abs(dz / b) ** 4) <= 1.0


def _volume(spec: PhantomSpec) -> NDArray[np.float32]:
    v = spec.voxel / MM
    n = [round(s / spec.voxel) for s in spec.size]
    x, y, z = (np.arange(k) * v for k in n)
    Z, Y, X = np.meshgrid(z, y, x, indexing="ij")  # hu[k, j, i]
    hu = np.full(Z.shape, AIR_HU, dtype=np.float32)
    t = np.clip((Z - Z_BASE) / (Z_CREST - Z_BASE), 0, 1)
    w = W_BASE + (W_CREST - W_BASE) * t
    zc, hz = (Z_BASE + Z_CREST) / 2, (Z_CREST - Z_BASE) / 2
    in_y = (Y >= Y_BONE[0]) & (Y <= Y_BONE[1])
    gum = in_y & _superellipse(X - X_C, Z - zc, w + GINGIVA, hz + GINGIVA)
    bone = in_y & _superellipse(X - X_C, Z - zc, w, hz)
    inner = in_y & _superellipse(X - X_C, Z - zc, w - CORTEX, hz - CORTEX)
    hu[gum] = HU["gingiva"]
    stent = in_y & (Z >= STENT_Z[0]) & (Z <= STENT_Z[1]) & (np.abs(X - X_C) <= W_CREST + 4.0)
    if spec.stent == "spread":  # the buccal flange over the gingiva
        outer = _superellipse(X - X_C, Z - zc, w + GINGIVA + FLANGE_T, hz + GINGIVA + FLANGE_T)
        stent |= in_y & outer & ~gum & (X > X_C + W_CREST) & (Z >= FLANGE_Z) & (Z <= STENT_Z[1])
    hu[stent] = HU["stent"]
    hu[bone] = HU["cortical"]
    hu[inner] = HU["cancellous"]
    r_nerve = np.hypot(X - NERVE_X, Z - nerve_z(Y))
    hu[bone & (r_nerve <= NERVE_R + NERVE_WALL)] = HU["canal_wall"]
    hu[bone & (r_nerve <= NERVE_R)] = HU["canal"]
    for _, y_root, r, z_apex in ROOTS:
        d = np.hypot(X - X_C, Y - y_root)
        hu[(d <= r) & (Z >= z_apex) & (Z <= ROOT_TOP)] = HU["dentin"]
    for bx, by, bz in bead_positions(spec):
        hu[(X - bx) ** 2 + (Y - by) ** 2 + (Z - bz) ** 2 <= BEAD_R**2] = HU["bead"]
    if spec.blur_voxels > 0:
        hu = gaussian_filter(hu, spec.blur_voxels)
    if spec.noise_hu > 0:
        hu += (
            np.random.default_rng(spec.seed).normal(0.0, spec.noise_hu, hu.shape).astype(np.float32)
        )
    return hu.astype(np.float32)


def default_plan(spec: PhantomSpec = PhantomSpec(), series_uid: str | None = None) -> ImplantPlan:
    """The ground-truth plan of the phantom (site 36, nerve, roots 35/37, PLM1..PLMn at the
    TRUE bead centres of its stent)."""
    o = np.asarray(spec.origin)

    def ct(p_mm: tuple[float, float, float]) -> np.ndarray:
        return o + np.asarray(p_mm, dtype=np.float64) * MM

    tilt = np.radians(5.0)
    implant = Implant.from_axis(
        36,
        ct((X_C, Y_SITE, Z_CREST)),
        (np.sin(tilt), 0.0, -np.cos(tilt)),
        10.0 * MM,
        4.1 * MM,
        10.5 * MM,
        "phantom default",
    )
    ys = np.arange(Y_BONE[0], Y_BONE[1] + 1e-9, 2.0)
    nerve = NerveCanal(
        "IAN left", np.stack([ct((NERVE_X, y, float(nerve_z(y)))) for y in ys]), NERVE_R * MM
    )
    roots = tuple(
        Obstacle(name, "root", ct((X_C, y, ROOT_TOP)), ct((X_C, y, z_apex)), r * MM)
        for name, y, r, z_apex in ROOTS
    )
    fids = {f"PLM{i + 1}": ct(p) for i, p in enumerate(bead_positions(spec))}
    return ImplantPlan(
        (implant,),
        fids,
        SafetyStructures((nerve,), roots),
        CTReference(series_uid, "ct"),
        "dentnav synthetic jaw phantom, site 36"
        + ("" if spec.stent == "narrow" else f", {spec.stent} stent"),
    )


def make_phantom(spec: PhantomSpec = PhantomSpec()) -> Phantom:
    """Build the phantom volume and its plan in memory."""
    uid = generate_uid(entropy_srcs=[f"dentnav-phantom-{spec.seed}", "series"])
    volume = CTVolume.from_array(_volume(spec), (spec.voxel,) * 3, spec.origin, series_uid=uid)
    return Phantom(volume, default_plan(spec, uid), spec)


@dataclass(frozen=True)
class PhantomFiles:
    """Where :func:`write_phantom` put things."""

    directory: Path
    ct_dir: Path
    plan: Path
    fiducials: Path
    slices: tuple[Path, ...]
    series_uid: str


def write_phantom(
    directory: str | os.PathLike[str], spec: PhantomSpec = PhantomSpec(), force: bool = False
) -> PhantomFiles:
    """Write ``ct/CT0001.dcm…``, ``plan.json`` and ``fiducials.json`` into ``directory``.

    A non-empty ``directory`` is refused unless ``force``.  Nothing is half-written: the
    phantom is built in memory first, the series is written into a temporary directory
    beside ``ct/`` and renamed into place only when complete (an old ``ct/`` is replaced
    whole, so two series never mix), and the two JSON files are written atomically.  On
    any error, whatever this call created is removed.
    """
    out = Path(directory)
    if out.exists() and not out.is_dir():
        raise FileAccessError(field="--out", value=str(out), expected="a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise FileAccessError(
            field="--out", value=str(out), expected="a new or empty directory (or --force)"
        )
    phantom = make_phantom(spec)  # may take seconds: before touching the disk
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileAccessError(f"cannot create {out}: {exc.strerror}") from None
    ct_dir = out / "ct"
    try:
        tmp = Path(tempfile.mkdtemp(prefix=".ct.", suffix=".tmp", dir=out))
    except OSError as exc:
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise FileAccessError(f"cannot write in {out}: {exc.strerror}") from None
    try:
        uid = phantom.volume.series_uid
        written = write_dicom_series(
            phantom.volume,
            tmp,
            uid_seed=f"dentnav-phantom-{spec.seed}",
            series_description="dentnav synthetic jaw phantom",
        )
        os.chmod(tmp, 0o755)
        old = None
        if ct_dir.exists():
            old = out / f".ct.old.{os.getpid()}"
            os.replace(ct_dir, old)
        os.replace(tmp, ct_dir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        slices = [ct_dir / p.name for p in written]
        plan = phantom.plan
        plan_path = plan.save(out / "plan.json", PUBLIC)
        fid_path = atomic_write_json(
            out / "fiducials.json",
            {
                "schema_version": 1,
                "kind": "dentnav.fiducials",
                "units": "mm",
                "frame": "ct",
                "points_mm": plan.to_dict()["fiducials_mm"],
                "bead_radius_mm": BEAD_R,
            },
        )
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if created:
            shutil.rmtree(out, ignore_errors=True)
        if isinstance(exc, OSError) and not isinstance(exc, FileAccessError):
            raise FileAccessError(f"cannot write the phantom in {out}: {exc.strerror}") from None
        raise
    return PhantomFiles(out, ct_dir, plan_path, fid_path, tuple(slices), uid)
