"""Training and test data for the neural recognizer, from the simulated camera model.

The paper trains its rotation-invariant network on 2-D images of the T, L and Seven patterns
rotated about X, Y and Z in 1° steps (paper III.B.2.b, Fig. 9).  Here a sample is what one camera
of the rig sees of one marker after image processing: the blob centroids of its LEDs.  They are
generated directly with the camera model (:meth:`PinholeCamera.project`, lens distortion
included) rather than by rendering and re-detecting images — the simulated blob detector gives
sub-pixel centroids with ≈ 0.1 px error, which is modelled here as Gaussian centroid noise —
which makes ~10⁵ samples a second.

Each marker sample: a marker (the defaults from :func:`navigation.markers.geometry.default_markers` and
any custom ones) at a distance of 0.3–0.8 m along a random line of sight inside the image, facing
the camera and rotated

- ``grid``: about its own X, Y or Z axis in 1° steps over the working range (Fig. 9):
  ±60° about X and Y, the full turn about Z;
- ``random``: a random tilt of its normal from the line of sight (uniform on the spherical cap of
  half-angle ``max_tilt``) and a random roll;

then LEDs outside the emission cone or the image are dropped, 0–2 more are hidden (≥ 3 kept),
centroid noise of σ ∈ ``noise_px`` is added, and 0–2 stray spots are dropped near the cluster.
``unknown`` samples are stray clusters (3–8 random spots) and marker fragments (2 LEDs + strays),
which no marker explains.

The batches and their labels: :mod:`navigation.neural.samples`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from navigation.neural.features import MAX_POINTS, MIN_POINTS, view_frames
from navigation.neural.samples import Samples, concatenate, finish_samples, marker_table
from planning.errors import InputError
from planning.se3 import Array

#: Facing pose in the view frame: marker z (LED normal) toward the camera, marker y up.
R_VIEW_FACING = np.diag([1.0, -1.0, -1.0])
MAX_STRAYS = 3


@dataclass(frozen=True)
class DatasetConfig:
    """Ranges of the simulated samples (SI units: m, rad, px for image quantities)."""

    distance_range: tuple[float, float] = (0.3, 0.8)  #: [m] along the line of sight
    max_tilt: float = np.radians(60.0)  #: [rad] normal vs line of sight (random poses)
    grid_tilt: float = np.radians(60.0)  #: [rad] Rx, Ry sweep half-range (Fig. 9)
    grid_step: float = np.radians(1.0)  #: [rad] Fig. 9's 1° step
    emission_half_angle: float = np.radians(70.0)  #: [rad] LED emission cone
    noise_px: tuple[float, float] = (0.03, 0.3)  #: centroid noise σ range [px]
    hidden_probs: tuple[float, float, float] = (0.4, 0.45, 0.15)  #: P(0, 1, 2 hidden)
    stray_probs: tuple[float, ...] = (0.7, 0.15, 0.1, 0.05)  #: P(0..3 strays in a cluster)
    strays_unknown: bool = True  #: a marker cluster with strays is labelled unknown
    stray_reach: float = 1.4  #: strays within this × the cluster radius (+ 10 px)
    image_margin: float = 0.08  #: fraction of the image kept free around the line of sight
    unknown_fraction: float = 0.12  #: share of stray-cluster samples in a training set
    fragment_fraction: float = 0.04  #: share of 2-LED fragments (+ strays) in a training set
    max_points: int = MAX_POINTS

    def __post_init__(self) -> None:
        lo, hi = self.distance_range
        if not 0 < lo < hi:
            raise InputError(
                field="distance_range", value=self.distance_range, expected="0 < near < far [m]"
            )
        for name in ("hidden_probs", "stray_probs"):
            p = np.asarray(getattr(self, name))
            if np.any(p < 0) or not np.isclose(p.sum(), 1.0):
                raise InputError(field=name, value=p, expected="probabilities summing to 1")
        if len(self.stray_probs) > MAX_STRAYS + 1:
            raise InputError(
                field="stray_probs", value=len(self.stray_probs), expected=f"≤ {MAX_STRAYS + 1}"
            )


def _choice(rng: np.random.Generator, probs: Sequence[float], size: int) -> Array:
    return rng.choice(len(probs), size=size, p=np.asarray(probs) / np.sum(probs))


def _lines_of_sight(camera, rng: np.random.Generator, n: int, margin: float) -> Array:
    """Unit rays (n, 3) through random pixels of the image (uniform, away from the border)."""
    w, h = camera.image_size
    u = rng.uniform(margin * w, (1 - margin) * w, n)
    v = rng.uniform(margin * h, (1 - margin) * h, n)
    K = np.asarray(camera.K, dtype=np.float64)
    y = (v - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    rays = np.column_stack([x, y, np.ones(n)])
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def grid_rotations(config: DatasetConfig) -> Array:
    """Fig. 9's rotations of the facing marker: about X and Y over ±grid_tilt and about Z over a
    full turn, in ``grid_step`` steps — (G, 3, 3) in the marker's facing frame."""
    tilt = np.arange(-config.grid_tilt, config.grid_tilt + 1e-9, config.grid_step)
    roll = np.arange(-np.pi, np.pi - 1e-9, config.grid_step)
    mats = [Rotation.from_euler(ax, a[:, None]).as_matrix() for ax, a in (("x", tilt), ("y", tilt))]
    mats.append(Rotation.from_euler("z", roll[:, None]).as_matrix())
    return np.concatenate(mats)


def random_rotations(rng: np.random.Generator, n: int, max_tilt: float) -> Array:
    """Rotations (n, 3, 3) tilting the marker normal uniformly on the cap of half-angle
    ``max_tilt`` [rad] about +z, with a uniform roll about the marker normal."""
    cos_t = rng.uniform(np.cos(max_tilt), 1.0, n)
    theta = np.arccos(cos_t)
    phi = rng.uniform(-np.pi, np.pi, n)
    axis = np.column_stack([-np.sin(phi), np.cos(phi), np.zeros(n)])
    tilt = Rotation.from_rotvec(axis * theta[:, None])
    roll = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi, (n, 1)))
    return (tilt * roll).as_matrix()


def marker_samples(
    markers: Sequence,
    camera,
    rng: np.random.Generator,
    n: int | None = None,
    *,
    kind: str = "random",
    config: DatasetConfig | None = None,
    classes: Array | None = None,
    hidden: int | None = None,
    strays: int | None = None,
    fragments: bool = False,
) -> Samples:
    """Clusters showing one marker each (see the module docstring).

    ``kind="grid"`` makes one sample per Fig. 9 rotation per marker (``n`` ignored);
    ``"random"`` makes ``n`` samples with random poses.  ``hidden`` / ``strays`` force the number
    of hidden LEDs / stray spots (else drawn from ``config``); ``fragments`` keeps only 2 LEDs and
    labels the cluster unknown.  Samples whose marker shows fewer than 3 LEDs become unknown (or
    are dropped when that leaves < 3 points).
    """
    config = config or DatasetConfig()
    table = marker_table(markers)
    C, L = table.valid.shape
    if kind == "grid":
        G = grid_rotations(config)
        R_local = np.tile(G, (C, 1, 1))
        cls = np.repeat(np.arange(C), len(G))
    elif kind == "random":
        if n is None or n < 0:
            raise InputError(field="n", value=n, expected="a sample count ≥ 0")
        cls = rng.integers(0, C, n) if classes is None else np.asarray(classes, dtype=np.int64)
        R_local = random_rotations(rng, len(cls), config.max_tilt)
    else:
        raise InputError(field="kind", value=kind, expected="'grid' or 'random'")
    M = len(cls)
    ray = _lines_of_sight(camera, rng, M, config.image_margin)
    dist = rng.uniform(*config.distance_range, M)
    R_cam_marker = view_frames(ray) @ R_VIEW_FACING @ R_local
    leds = table.leds[cls]  # (M, L, 3)
    valid = table.valid[cls]
    centre = (leds * valid[..., None]).sum(1) / valid.sum(1, keepdims=True)
    t = dist[:, None] * ray - np.einsum("mij,mj->mi", R_cam_marker, centre)
    p = np.einsum("mij,mlj->mli", R_cam_marker, leds) + t[:, None, :]
    T = np.tile(np.eye(4), (M, 1, 1))
    T[:, :3, :3] = R_cam_marker
    T[:, :3, 3] = t
    # visibility: in front, emission cone, inside the image
    normal = np.einsum("mij,mj->mi", R_cam_marker, table.normals[cls])
    to_cam = -p / np.linalg.norm(p, axis=2, keepdims=True)
    facing = np.einsum("mi,mli->ml", normal, to_cam) >= np.cos(config.emission_half_angle)
    omni = ~np.any(table.normals[cls] != 0, axis=1)
    vis = valid & (p[..., 2] > 0.05) & (facing | omni[:, None])
    px = np.asarray(camera.project(p.reshape(-1, 3)), dtype=np.float64).reshape(M, L, 2)
    w, h = camera.image_size
    vis &= (px[..., 0] >= 0) & (px[..., 0] <= w - 1) & (px[..., 1] >= 0) & (px[..., 1] <= h - 1)
    # hidden LEDs (occlusion): keep ≥ 3 of the visible ones
    n_vis = vis.sum(1)
    if fragments:
        n_hide = np.maximum(n_vis - 2, 0)
    elif hidden is None:
        n_hide = np.minimum(_choice(rng, config.hidden_probs, M), np.maximum(n_vis - 3, 0))
    else:
        n_hide = np.minimum(hidden, np.maximum(n_vis - 3, 0))
    rank = np.argsort(np.argsort(np.where(vis, rng.random(vis.shape), np.inf), axis=1), axis=1)
    shown = vis & (rank >= n_hide[:, None])
    sigma = rng.uniform(*config.noise_px, M)
    px = px + rng.normal(size=px.shape) * sigma[:, None, None]
    n_hidden = valid.sum(1) - shown.sum(1)
    # strays near the cluster
    S = MAX_STRAYS
    n_str = _choice(rng, config.stray_probs, M) if strays is None else np.full(M, strays)
    if fragments:
        n_str = np.maximum(n_str, 1)
    centre_px = (px * shown[..., None]).sum(1) / np.maximum(shown.sum(1), 1)[:, None]
    radius = np.max(np.where(shown, np.linalg.norm(px - centre_px[:, None], axis=2), 0.0), 1)
    reach = config.stray_reach * radius + 10.0
    ang = rng.uniform(-np.pi, np.pi, (M, S))
    rad = reach[:, None] * np.sqrt(rng.random((M, S)))
    spx = centre_px[:, None] + rad[..., None] * np.stack([np.cos(ang), np.sin(ang)], 2)
    s_in = (spx[..., 0] >= 0) & (spx[..., 0] <= w - 1) & (spx[..., 1] >= 0) & (spx[..., 1] <= h - 1)
    s_keep = (np.arange(S)[None] < n_str[:, None]) & s_in
    ok = (shown.sum(1) >= MIN_POINTS) & (not fragments)
    present = np.where(ok, cls, -1)  # the marker in the cluster, −1 if not identifiable
    clean = s_keep.sum(1) == 0
    label = np.where(ok & (clean | (not config.strays_unknown)), cls, C)
    led_id = np.where(shown & ok[:, None], np.arange(L)[None], -1)
    slot = np.where(
        led_id >= 0, table.offsets[np.maximum(present, 0)][:, None] + led_id, table.n_slots
    )
    all_px = np.concatenate([px, spx], 1)
    all_keep = np.concatenate([shown, s_keep], 1)
    all_slot = np.concatenate([slot, np.full((M, S), table.n_slots)], 1)
    all_led = np.concatenate([led_id, np.full((M, S), -1)], 1)
    enough = all_keep.sum(1) >= MIN_POINTS
    cls = label
    R_cam_marker = T[:, :3, :3]
    sel = np.flatnonzero(enough)
    return finish_samples(
        camera,
        rng,
        all_px[sel],
        all_keep[sel],
        all_slot[sel],
        all_led[sel],
        cls[sel],
        R_cam_marker[sel],
        T[sel],
        n_hidden[sel],
        sigma[sel],
        config.max_points,
        table,
        present[sel],
    )


def stray_samples(
    markers: Sequence,
    camera,
    rng: np.random.Generator,
    n: int,
    config: DatasetConfig | None = None,
) -> Samples:
    """``n`` clusters of 3–8 stray spots (reflections), spread over a disc of 15–150 px radius
    at a random place in the image: class unknown, every point a stray."""
    config = config or DatasetConfig()
    table = marker_table(markers)
    C = len(table.valid)
    P = config.max_points
    w, h = camera.image_size
    count = rng.integers(MIN_POINTS, 9, n)
    centre = np.column_stack([rng.uniform(0.1 * w, 0.9 * w, n), rng.uniform(0.1 * h, 0.9 * h, n)])
    radius = np.exp(rng.uniform(np.log(15.0), np.log(150.0), n))
    ang = rng.uniform(-np.pi, np.pi, (n, P))
    rad = radius[:, None] * np.sqrt(rng.random((n, P)))
    px = centre[:, None] + rad[..., None] * np.stack([np.cos(ang), np.sin(ang)], 2)
    px[..., 0] = np.clip(px[..., 0], 0, w - 1)
    px[..., 1] = np.clip(px[..., 1], 0, h - 1)
    keep = np.arange(P)[None] < count[:, None]
    cls = np.full(n, C)
    slot = np.full((n, P), table.n_slots)
    led = np.full((n, P), -1)
    eye = np.tile(np.eye(4), (n, 1, 1))
    sigma = np.zeros(n)
    return finish_samples(
        camera,
        rng,
        px,
        keep,
        slot,
        led,
        cls,
        eye[:, :3, :3],
        eye,
        np.zeros(n, int),
        sigma,
        config.max_points,
        table,
    )


def training_set(
    markers: Sequence,
    camera,
    n_random: int,
    seed: int,
    config: DatasetConfig | None = None,
    grid: bool = True,
) -> Samples:
    """One epoch's data: the Fig. 9 grid (if ``grid``), ``n_random`` random poses, plus stray
    clusters and fragments in the shares of ``config``; deterministic in ``seed``."""
    config = config or DatasetConfig()
    rng = np.random.default_rng(seed)
    parts = []
    if grid:
        parts.append(marker_samples(markers, camera, rng, kind="grid", config=config))
    parts.append(marker_samples(markers, camera, rng, n_random, config=config))
    n_total = n_random + (len(parts[0]) if grid else 0)
    n_unknown = round(n_total * config.unknown_fraction)
    n_frag = round(n_total * config.fragment_fraction)
    parts.append(stray_samples(markers, camera, rng, n_unknown, config))
    if n_frag:
        parts.append(marker_samples(markers, camera, rng, n_frag, config=config, fragments=True))
    return concatenate(parts)


__all__ = [
    "MAX_STRAYS",
    "R_VIEW_FACING",
    "DatasetConfig",
    "Samples",
    "concatenate",
    "grid_rotations",
    "marker_samples",
    "marker_table",
    "random_rotations",
    "stray_samples",
    "training_set",
]
