"""The shipped recognizer on held-out poses: class, LED labels, rotation, strays.

Held-out: seeds none of the training used (training draws from seeds ``s·7919 + epoch`` and the
validation from ``10⁶ + s``).  "One LED hidden" views that are congruent to a view of another
marker (5 of the 15, :func:`navigation.neural.dataset.congruent_views`) are left out: no method
can tell those apart.  2-D identification is also limited by tilt: a tilted 4-LED view is close
to an affine image of other 4-LED views (three equally spaced collinear LEDs plus one), so
beyond 30° the network is measured against the maximum-likelihood analysis of
:mod:`navigation.neural.ambiguity`; in stereo the SVD check settles those
(:mod:`navigation.neural.identify`, see ``dentnav bench recognizer``).
"""

import numpy as np
import pytest

pytest.importorskip("torch")

from navigation.markers.geometry import default_markers
from navigation.neural.candidates import run_model
from navigation.neural.dataset import marker_samples, stray_samples
from navigation.neural.evaluate import evaluate_samples
from navigation.neural.monocular import estimate_monocular, monocular_poses
from navigation.neural.recognizer import NeuralRecognizer
from navigation.sim.bench_recognizer import run_benchmark, single_view_ambiguity
from navigation.vision.camera import bumblebee2
from planning.se3 import rotation_angle


@pytest.fixture(scope="module")
def rec():
    return NeuralRecognizer.load()


@pytest.fixture(scope="module")
def cam():
    return bumblebee2().left


def _tilt_deg(s):
    """Angle between the marker normal and the line of sight to the camera [deg]."""
    return np.degrees(np.arccos(np.clip(-s.R_view_marker[:, 2, 2], -1.0, 1.0)))


@pytest.fixture(scope="module")
def one_hidden(cam):
    s = marker_samples(default_markers(), cam, np.random.default_rng(777), 1500, hidden=1, strays=0)
    return s.subset(~s.congruent & (s.marker >= 0))


def test_class_accuracy_one_led_hidden(rec, cam):
    """One camera, one LED hidden, held-out poses: ≥ 99 % up to 30° tilt.  Beyond, many views
    are *twinned* (another marker's view explains the image within the noise, see
    :mod:`navigation.neural.ambiguity`); there the network is held to the maximum-likelihood
    classifier and, on the untwinned views, to 97 % (30–45°) and 90 % (45–60°)."""
    out = single_view_ambiguity(rec, cam, n=1000, seed=777)
    band = out["by_tilt_deg"]
    print(
        "one LED hidden, one camera: "
        + "; ".join(
            f"{k}°: network {b['network_class_accuracy']:.3f} (untwinned "
            f"{b['network_on_untwinned']:.3f}), ML {b['ml_class_accuracy']:.3f}, "
            f"twinned {b['twinned_fraction']:.2f} of {b['views']}"
            for k, b in band.items()
        )
    )
    assert band["0-30"]["network_class_accuracy"] >= 0.99 and band["0-30"]["views"] >= 150
    assert band["30-45"]["network_on_untwinned"] >= 0.97
    assert band["45-60"]["network_on_untwinned"] >= 0.90
    assert out["network_class_accuracy"] >= out["ml_class_accuracy"] - 0.01
    assert 0.05 <= out["twinned_fraction"] <= 0.35  # the analysis sees the affine twins


@pytest.mark.parametrize("stray", [0, 2])
def test_stereo_one_led_hidden_up_to_60_deg(rec, stray):
    """In stereo the SVD check on the triangulated LEDs settles the 2-D twins: ≥ 99 % with one
    LED hidden (rendered frames, detected blobs, tilt ≤ 60°).  With 2 strays per image a stray
    now and then merges with an LED spot and both recognizers lose that frame alike."""
    frames = 300 if stray == 0 else 150
    out = run_benchmark(
        rec, frames=frames, seed=4242, stray=stray, hidden_fraction=1.0, max_tilt=np.radians(60.0)
    )
    nn, geo = out["neural"]["one_led_hidden"], out["geometric"]["one_led_hidden"]
    print(f"stereo, one LED hidden, {stray} strays: neural {nn}, geometric {geo}")
    assert nn["frames"] >= frames // 2 and out["neural"]["wrong_marker_rate"] == 0.0
    assert nn["class_accuracy"] >= geo["class_accuracy"] - 0.01
    if stray == 0:
        assert nn["class_accuracy"] >= 0.99


def test_full_markers_and_led_labels(rec, cam):
    s = marker_samples(default_markers(), cam, np.random.default_rng(778), 600, hidden=0, strays=0)
    s = s.subset((s.n_hidden == 0) & (s.marker >= 0))  # (no LED lost at the image border)
    tilt = _tilt_deg(s)
    near = evaluate_samples(rec.model, s.subset(tilt <= 30.0), 3)
    allr = evaluate_samples(rec.model, s, 3)
    print(
        f"full markers: class {near['class_accuracy']:.4f} (≤ 30°), {allr['class_accuracy']:.4f}; "
        f"LED labels {near['slot_accuracy']:.4f}, {allr['slot_accuracy']:.4f}"
    )
    assert near["class_accuracy"] >= 0.995 and near["slot_accuracy"] >= 0.97
    assert allr["class_accuracy"] >= 0.98 and allr["slot_accuracy"] >= 0.97


@pytest.mark.parametrize("strays", [1, 2])
def test_strays_inside_the_cluster(rec, cam, strays):
    """1 LED hidden + strays among the marker's blobs (tilt ≤ 30°): the subset search finds it;
    verified by PnP (monocular path) it is posed under the right name."""
    rng = np.random.default_rng(779 + strays)
    s = marker_samples(default_markers(), cam, rng, 120, hidden=1, strays=strays)
    s = s.subset(~s.congruent & (s.marker >= 0) & (_tilt_deg(s) <= 30.0))
    net = mono = 0
    for i in range(len(s)):
        px = s.px[i][s.mask[i]]
        name = rec.names[s.marker[i]]
        net += {c.name for c in rec.recognize(cam, px)} == {name}
        est = monocular_poses(rec, cam, px)
        mono += {n for n, e in est.items() if e.pose.has_pose} == {name}
    print(f"{strays} stray(s): network {net}/{len(s)}, network + PnP check {mono}/{len(s)}")
    assert net >= 0.65 * len(s) and mono >= 0.75 * len(s)


def test_stray_clusters_are_mostly_unknown(rec, cam):
    s = stray_samples(default_markers(), cam, np.random.default_rng(780), 150)
    n = s.mask.sum(1)
    whole = run_model(rec.model, s.q, s.mask).class_prob.argmax(1) == 3
    net = np.array([len(rec.recognize(cam, s.px[i][s.mask[i]])) > 0 for i in range(len(s))])
    posed = np.array(
        [
            any(e.pose.has_pose for e in monocular_poses(rec, cam, s.px[i][s.mask[i]]).values())
            for i in range(len(s))
        ]
    )
    big = n >= 4
    print(
        f"stray clusters (4–8 spots): unknown as a whole {whole[big].mean():.3f}; a marker found "
        f"by the subset search {net[big].mean():.3f}, posed after PnP {posed[big].mean():.3f}"
    )
    assert whole[big].mean() >= 0.97
    assert net[big].mean() <= 0.10 and posed[big].mean() <= 0.10
    assert not net[~big].any() and not posed[~big].any()  # 3 spots: never (≥ 4 LEDs needed)


def test_rotation_raw_and_refined(rec, cam, one_hidden):
    """Network rotation (coarse) vs the PnP refinement on its LED labels, 0.3–0.8 m."""
    full = marker_samples(
        default_markers(), cam, np.random.default_rng(781), 250, hidden=0, strays=0
    )
    raw, refined = [], []
    for s in (full, one_hidden.subset(np.arange(min(250, len(one_hidden))))):
        for i in range(len(s)):
            px = s.px[i][s.mask[i]]
            (cluster,) = rec.classify(cam, [px])
            if not cluster.is_marker or cluster.name != rec.names[s.marker[i]]:
                continue
            R = s.T_cam_marker[i][:3, :3]
            raw.append(rotation_angle(R.T @ cluster.R_cam_marker))
            est = estimate_monocular(rec, cam, px, cluster)
            if est is not None and est.pose.has_pose:
                refined.append(rotation_angle(R.T @ est.pose.T_cam_marker[:3, :3]))
    raw, refined = np.degrees(raw), np.degrees(refined)
    print(
        f"rotation error: network {np.median(raw):.2f}° median ({np.percentile(raw, 95):.1f}° "
        f"p95); PnP-refined {np.median(refined):.3f}° median "
        f"({np.percentile(refined, 95):.2f}° p95), {len(refined)}/{len(raw)} posed"
    )
    assert np.median(refined) <= 1.0
    assert np.median(raw) <= 10.0
    assert len(refined) >= 0.85 * len(raw)
