"""Fit and verification of marker hypotheses (step 4 of
:mod:`navigation.markers.identify.identifier`).

Pure functions of the marker tables
(:class:`~navigation.markers.identify.tables.MarkerTables`), the configuration and the
frame's points.  Paper III.B.2: each hypothesis (marker, LED → point) is fitted by SVD
(Arun/Umeyama with the reflection guard, all hypotheses in one batch,
:func:`navigation.markers.batch_fit.batch_rigid_fit`); optionally every LED is
re-associated to the nearest point under the noise model and the hypothesis refitted;
then the gates of :class:`~navigation.markers.identify.config.IdentifyConfig` apply:

* at least ``min_leds`` LEDs (``prior_min_leds`` when consistent with the marker's
  :class:`~navigation.markers.identify.prior.PosePrior`), not collinear (``collinear_ratio``);
* normalised residuals — each LED's residual over its point's total variance (trace of
  its error ellipsoid, :class:`~navigation.markers.identify.config.NoiseModel`) — within
  ``max_nrms`` (RMS) and ``max_chi`` (largest; ``max_chi_3`` for 3 LEDs), metric RMS within
  ``rms_abs_max_m``;
* for markers with a normal, the LEDs facing the camera, ``n_cam · (−p̂) > min_facing_cos``
  (removes the 180° flip of planar patterns); optionally not fragile.

A hypothesis failing them is retried once without its worst LED (a centroid biased by a
stray reflection merged with the spot).  :func:`verify` runs all of it;
:func:`verify_full` is its shortcut for hypotheses that use every LED of markers of one
size (the cluster shortcut's), with the model centroids precomputed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from navigation.markers.batch_fit import batch_rigid_fit, det_stack, svd_stack
from navigation.markers.identify.config import Chosen, IdentifyConfig, Verified
from navigation.markers.identify.prior import PriorArrays, consistent
from navigation.markers.identify.seeds import FAR_M, resolve_duplicates
from navigation.markers.identify.tables import FrameNoise, MarkerTables
from planning.se3 import Array


class Fitted(NamedTuple):
    """Batched fits of H hypotheses, before the gates (:func:`fit_hypotheses`).

    Attributes:
        R: (H, 3, 3) rotations, ``p ≈ R·m + t``.
        t: (H, 3) translations [m].
        rms: (H,) metric RMS residuals over the LEDs used [m].
        sv: (H, 3) singular values of the cross-covariance (collinearity test).
        centroid: (H, 3) centroid of the points used [m].
        chi2: (H, n_max) squared residual of each LED over its point's total variance
            (zero for LEDs not used).
        used: (H, n_max) which LEDs the fit used.
    """

    R: Array
    t: Array
    rms: Array
    sv: Array
    centroid: Array
    chi2: Array
    used: Array


def min_points(cfg: IdentifyConfig, pri: PriorArrays | None) -> int:
    """Fewest points a frame needs for any pose.

    Args:
        cfg: the identification's configuration.
        pri: the markers' priors, or None.

    Returns:
        ``min_leds``, or ``min(min_leds, prior_min_leds)`` with priors.
    """
    return cfg.min_leds if pri is None else min(cfg.min_leds, cfg.prior_min_leds)


def need(cfg: IdentifyConfig, pri: PriorArrays | None, hj: Array) -> Array | int:
    """Fewest LEDs of each hypothesis.

    Args:
        cfg: the identification's configuration.
        pri: the markers' priors, or None.
        hj: (H,) marker of each hypothesis.

    Returns:
        ``min_leds``, or per hypothesis (H,) ``min(min_leds, prior_min_leds)`` for markers
        with a prior.
    """
    if pri is None:
        return cfg.min_leds
    return np.where(pri.valid[hj], min(cfg.min_leds, cfg.prior_min_leds), cfg.min_leds)


def fit_hypotheses(mt: MarkerTables, P: Array, s2: Array, hj: Array, corr: Array) -> Fitted:
    """Batched SVD fit of hypotheses (:func:`navigation.markers.batch_fit.batch_rigid_fit`).

    Args:
        mt: the marker tables.
        P: (K, 3) the frame's points [m].
        s2: (K,) their total variances [m²].
        hj: (H,) marker of each hypothesis.
        corr: (H, n_max) point of each LED, −1 for none.

    Returns:
        The fits with χ² per LED and the LEDs used.
    """
    valid = corr >= 0
    Px = np.vstack([P, np.zeros((1, 3))])  # index −1 → the zero row
    if valid.all():
        fit = batch_rigid_fit(mt.leds[hj], Px[corr])
    else:
        fit = batch_rigid_fit(mt.leds[hj], Px[corr], valid.astype(np.float64))
    r = fit.residuals  # zero on unused rows
    chi2 = np.einsum("hnk,hnk->hn", r, r) / np.append(s2, 1.0)[corr]
    return Fitted(fit.R, fit.t, fit.rms, fit.sv, fit.centroid, chi2, valid)


def _reassociate(
    mt: MarkerTables,
    cfg: IdentifyConfig,
    P: Array,
    s2: Array,
    NB: Array,
    hj: Array,
    corr: Array,
    anchor: Array,
    f: Fitted,
) -> tuple[Array, Fitted]:
    """Every LED re-associated to the nearest neighbour of the seed's anchor under the
    noise model, and the hypotheses that changed refitted (never losing LEDs here)."""
    K = len(P)
    cand = NB[anchor]  # (H, Nb)
    Px = np.vstack([P, np.full((1, 3), FAR_M)])
    pred = np.einsum("hij,hnj->hni", f.R, mt.leds[hj]) + f.t[:, None, :]
    d = Px[cand][:, None, :, :] - pred[:, :, None, :]  # (H, n_max, Nb, 3)
    c2 = np.einsum("hnbk,hnbk->hnb", d, d) / np.append(s2, 1.0)[cand][:, None, :]
    best = c2.argmin(axis=2)
    rows = np.arange(len(hj))[:, None]
    bval = c2[rows, np.arange(mt.n_max)[None, :], best]
    hit = (bval <= cfg.max_chi**2) & mt.valid[hj] & (cand[rows, best] < K)
    new = resolve_duplicates(np.where(hit, cand[rows, best], -1), bval)
    # a poor first fit (one LED far off) re-associates badly: never lose LEDs here, the
    # outlier retry drops the worst one instead
    changed = np.any(new != corr, axis=1) & ((new >= 0).sum(axis=1) >= (corr >= 0).sum(axis=1))
    if not changed.any():
        return corr, f
    corr = np.where(changed[:, None], new, corr)
    f2 = fit_hypotheses(mt, P, s2, hj[changed], corr[changed])
    merged = []
    for a, a2 in zip(f, f2):
        a = a.copy()
        a[changed] = a2
        merged.append(a)
    return corr, Fitted(*merged)


def verify(
    mt: MarkerTables,
    cfg: IdentifyConfig,
    P: Array,
    s2: Array,
    hj: Array,
    corr: Array,
    *,
    NB: Array | None = None,
    anchor: Array | None = None,
    reassociate: bool = False,
    pri: PriorArrays | None = None,
    retry: bool = True,
) -> Verified:
    """Fit, optionally re-associate and refit, and gate a batch of hypotheses.

    Args:
        mt: the marker tables.
        cfg: the identification's configuration (its gates).
        P: (K, 3) the frame's points [m].
        s2: (K,) their total variances [m²].
        hj: (H,) marker of each hypothesis.
        corr: (H, n_max) point of each LED, −1 for none.
        NB: (K, Nb) each point's neighbours, padded with K
            (:func:`navigation.markers.identify.seeds.neighbours`); for re-association.
        anchor: (H,) the seed point of each hypothesis; for re-association.
        reassociate: re-associate every LED to the nearest neighbour of the anchor after
            the first fit, and refit (needs ``NB`` and ``anchor``).
        pri: the markers' priors (consistent hypotheses may use ``prior_min_leds`` LEDs
            and score ``prior_bonus`` more), or None.
        retry: refit a failing hypothesis once without its worst LED.

    Returns:
        The hypotheses fitted and gated (after re-association and the retry).
    """
    f = fit_hypotheses(mt, P, s2, hj, corr)
    if reassociate and NB is not None and anchor is not None:
        corr, f = _reassociate(mt, cfg, P, s2, NB, hj, corr, anchor, f)
    v = gate(mt, cfg, P, hj, corr, f, pri)
    # one outlier (e.g. a centroid biased by a stray reflection merged with the spot):
    # drop the worst LED and refit, if enough LEDs remain
    if not retry:
        return v
    rows = np.nonzero(~v.ok & (v.count > need(cfg, pri, hj)))[0]
    if len(rows):
        c2 = corr[rows].copy()
        c2[np.arange(len(rows)), f.chi2[rows].argmax(axis=1)] = -1
        f2 = fit_hypotheses(mt, P, s2, hj[rows], c2)
        v2 = gate(mt, cfg, P, hj[rows], c2, f2, pri)
        better = v2.ok
        if better.any():
            rows = rows[better]
            v = Verified(*(np.array(a) for a in v))
            for field_v, field_v2 in zip(v, v2):
                field_v[rows] = field_v2[better]
    return v


def gate(
    mt: MarkerTables,
    cfg: IdentifyConfig,
    P: Array,
    hj: Array,
    corr: Array,
    f: Fitted,
    pri: PriorArrays | None = None,
) -> Verified:
    """Apply the acceptance tests to fitted hypotheses (see :class:`IdentifyConfig`).

    With priors, a hypothesis consistent with its marker's prior needs only
    ``prior_min_leds`` LEDs and scores ``prior_bonus`` more.

    Args:
        mt: the marker tables.
        cfg: the identification's configuration (its gates).
        P: (K, 3) the frame's points [m] (for the centroid when the fit has none).
        hj: (H,) marker of each hypothesis.
        corr: (H, n_max) point of each LED, −1 for none.
        f: the hypotheses' fits (:func:`fit_hypotheses`).
        pri: the markers' priors, or None.

    Returns:
        The gated hypotheses.
    """
    R, w, chi2 = f.R, f.used, f.chi2
    count = w.sum(axis=1)
    cnt = np.maximum(count, 1)
    nrms2 = chi2.sum(axis=1) / cnt
    maxchi2 = chi2.max(axis=1)
    cons = None if pri is None else consistent(pri, hj, R, f.t)
    ok = count >= cfg.min_leds
    if cons is not None:
        ok |= cons & (count >= cfg.prior_min_leds)
    ok &= f.sv[:, 1] > cfg.collinear_ratio * f.sv[:, 0]
    ok &= nrms2 <= cfg.max_nrms**2
    if cfg.min_leds > 3 and cons is None:
        ok &= maxchi2 <= cfg.max_chi**2
    else:
        ok &= maxchi2 <= np.where(count <= 3, cfg.max_chi_3**2, cfg.max_chi**2)
    ok &= f.rms <= cfg.rms_abs_max_m
    # LED facing: the marker normal must point toward the camera
    if mt.has_normal.any():
        centroid = f.centroid
        if centroid is None:
            Px = np.vstack([P, np.zeros((1, 3))])
            centroid = (w[:, None, :].astype(np.float64) @ Px[corr])[:, 0] / cnt[:, None]
        n_cam = (R @ mt.normals[hj][:, :, None])[:, :, 0]
        facing = -np.einsum("hk,hk->h", n_cam, centroid)
        limit = cfg.min_facing_cos * np.sqrt(np.einsum("hk,hk->h", centroid, centroid))
        ok &= ~mt.has_normal[hj] | (facing > limit)
    if cfg.reject_fragile:
        ok &= ~mt.fragile[hj, w @ mt.bits]
    score = count - (cfg.rms_weight / cfg.max_nrms) * np.sqrt(nrms2)
    if cons is not None:
        score = score + cfg.prior_bonus * cons
    return Verified(hj, corr, R, f.t, f.rms, count.astype(np.intp), score, ok)


def verify_full(
    mt: MarkerTables, cfg: IdentifyConfig, P: Array, s2: Array, hj: Array, pts: Array
) -> Verified:
    """Fit and gate hypotheses that use every LED of markers of one size.

    The same fit and gates as :func:`verify` (without re-association or retry), with the
    model centroids precomputed (:attr:`MarkerTables.centred_T`).

    Args:
        mt: the marker tables.
        cfg: the identification's configuration (its gates).
        P: (K, 3) the frame's points [m].
        s2: (K,) their total variances [m²].
        hj: (H,) marker of each hypothesis, all with n LEDs.
        pts: (H, n) the point of each LED.

    Returns:
        The gated hypotheses (``corr`` padded to ``n_max`` with −1).
    """
    H, n = pts.shape
    X = P[pts]  # (H, n, 3)
    cp = X.sum(axis=1) * (1.0 / n)
    U, sv, Vt = svd_stack(mt.centred_T[hj, :, :n] @ (X - cp[:, None, :]))
    R = Vt.transpose(0, 2, 1) @ U.transpose(0, 2, 1)
    flip = det_stack(R) < 0
    if flip.any():  # a reflection: flip the axis of the smallest singular value
        V = Vt.transpose(0, 2, 1).copy()
        V[flip, :, 2] *= -1.0
        R[flip] = V[flip] @ U[flip].transpose(0, 2, 1)
    t = cp - (R @ mt.centroid[hj][:, :, None])[:, :, 0]
    res = X - mt.leds[hj, :n] @ R.transpose(0, 2, 1) - t[:, None, :]
    r2 = np.einsum("hnk,hnk->hn", res, res)
    chi2 = r2 / s2[pts]
    rms = np.sqrt(r2.sum(axis=1) * (1.0 / n))
    nrms2 = chi2.sum(axis=1) * (1.0 / n)
    ok = (nrms2 <= cfg.max_nrms**2) & (chi2.max(axis=1) <= cfg.max_chi**2)
    ok &= (sv[:, 1] > cfg.collinear_ratio * sv[:, 0]) & (rms <= cfg.rms_abs_max_m)
    if n < cfg.min_leds:
        ok[:] = False
    elif n == 3:
        ok &= chi2.max(axis=1) <= cfg.max_chi_3**2
    if mt.has_normal.any():
        n_cam = (R @ mt.normals[hj][:, :, None])[:, :, 0]
        facing = -np.einsum("hk,hk->h", n_cam, cp)
        limit = cfg.min_facing_cos * np.sqrt(np.einsum("hk,hk->h", cp, cp))
        ok &= ~mt.has_normal[hj] | (facing > limit)
    if cfg.reject_fragile:
        ok &= ~mt.fragile[hj, (1 << n) - 1]
    if n == mt.n_max:
        corr = pts
    else:
        corr = np.full((H, mt.n_max), -1, dtype=np.intp)
        corr[:, :n] = pts
    score = n - (cfg.rms_weight / cfg.max_nrms) * np.sqrt(nrms2)
    return Verified(hj, corr, R, t, rms, np.full(H, n, dtype=np.intp), score, ok)


def refit_without_suspects(
    cfg: IdentifyConfig,
    mt: MarkerTables,
    frame: FrameNoise,
    chosen: Chosen,
    bad: Array,
    pri: PriorArrays | None,
) -> Chosen:
    """The chosen markers that use a suspect point, refitted and gated without it.

    Suspect points (a spot merged with a stray reflection) identify a marker but never
    pose it: a marker whose remaining LEDs fail the gates becomes ambiguous (None).

    Args:
        cfg: the identification's configuration (its gates).
        mt: the marker tables.
        frame: the frame's points and noise.
        chosen: marker → (verified batch, row), or None for ambiguous.
        bad: (K+1,) bools, the suspect points (sentinel K never).
        pri: the markers' priors, or None.

    Returns:
        ``chosen`` with those markers replaced (the same object when none uses one).
    """
    rows = [(j, c) for j, c in chosen.items() if c is not None and bad[c[0].corr[c[1]]].any()]
    if not rows:
        return chosen
    hj = np.array([j for j, _ in rows], dtype=np.intp)
    corr = np.array([c[0].corr[c[1]] for _, c in rows])
    corr[bad[corr]] = -1
    f = fit_hypotheses(mt, frame.P, frame.s2, hj, corr)
    v = gate(mt, cfg, frame.P, hj, corr, f, pri)
    out = dict(chosen)
    for i, (j, _) in enumerate(rows):
        out[j] = (v, i) if v.ok[i] else None
    return out


__all__ = [
    "Fitted",
    "fit_hypotheses",
    "gate",
    "min_points",
    "need",
    "refit_without_suspects",
    "verify",
    "verify_full",
]
