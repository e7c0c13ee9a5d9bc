"""Fit and verification of marker hypotheses (step 4 of :mod:`navigation.markers.identify.identifier`).

Part of :class:`navigation.markers.identify.identifier.Identifier` (a mixin, like
:class:`navigation.markers.identify.clusters.ClusterShortcut`: it uses the identifier's marker
tables and configuration).  Paper III.B.2: each hypothesis (marker, LED → point) is fitted
by SVD (Arun/Umeyama with the reflection guard, all hypotheses in one batch,
:func:`navigation.markers.batch_fit.batch_rigid_fit`); optionally every LED is re-associated to
the nearest point under the noise model and the hypothesis refitted; then the gates of
:class:`~navigation.markers.identify.config.IdentifyConfig` apply:

* at least ``min_leds`` LEDs (``prior_min_leds`` when consistent with the marker's
  :class:`~navigation.markers.identify.prior.PosePrior`), not collinear (``collinear_ratio``);
* normalised residuals — each LED's residual over its point's total variance (trace of
  its error ellipsoid, :class:`~navigation.markers.identify.config.NoiseModel`) — within
  ``max_nrms`` (RMS) and ``max_chi`` (largest; ``max_chi_3`` for 3 LEDs), metric RMS within
  ``rms_abs_max_m``;
* for markers with a normal, the LEDs facing the camera, ``n_cam · (−p̂) > min_facing_cos``
  (removes the 180° flip of planar patterns); optionally not fragile.

A hypothesis failing them is retried once without its worst LED (a centroid biased by a
stray reflection merged with the spot).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from navigation.markers.batch_fit import BatchFit, batch_rigid_fit
from navigation.markers.identify.clusters import _Verified
from navigation.markers.identify.prior import PriorArrays, consistent
from navigation.markers.identify.seeds import FAR_M, resolve_duplicates
from planning.se3 import Array

if TYPE_CHECKING:  # pragma: no cover - typing only
    from navigation.markers.identify.config import IdentifyConfig


class HypothesisVerifier:
    """Mixin of :class:`navigation.markers.identify.identifier.Identifier`: :meth:`_verify` (fit,
    re-associate, gate, retry), :meth:`_fit`, :meth:`_gate` and the LED-count rules.

    Expects the identifier's ``config``, ``n_max``, ``leds`` (J, n_max, 3) [m], ``valid``
    (J, n_max), ``normals`` (J, 3), ``has_normal`` (J,), ``fragile`` (J, 2**n_max) and
    ``_bits`` (n_max,) tables.
    """

    config: IdentifyConfig
    n_max: int
    leds: Array
    valid: Array
    normals: Array
    has_normal: Array
    fragile: Array
    _bits: Array

    def _min_points(self, pri: PriorArrays | None) -> int:
        """Fewest points a frame needs for any pose (``prior_min_leds`` with priors)."""
        cfg = self.config
        return cfg.min_leds if pri is None else min(cfg.min_leds, cfg.prior_min_leds)

    def _need(self, pri: PriorArrays | None, hj: Array) -> Array | int:
        """Fewest LEDs of each hypothesis (``prior_min_leds`` for markers with a prior)."""
        cfg = self.config
        if pri is None:
            return cfg.min_leds
        return np.where(pri.valid[hj], min(cfg.min_leds, cfg.prior_min_leds), cfg.min_leds)

    def _fit(self, P: Array, s2: Array, hj: Array, corr: Array) -> tuple[BatchFit, Array, Array]:
        """Batched fit of hypotheses; returns the fit, χ² per LED and the LEDs used."""
        valid = corr >= 0
        Px = np.vstack([P, np.zeros((1, 3))])  # index −1 → the zero row
        if valid.all():
            fit = batch_rigid_fit(self.leds[hj], Px[corr])
        else:
            fit = batch_rigid_fit(self.leds[hj], Px[corr], valid.astype(np.float64))
        r = fit.residuals  # zero on unused rows
        chi2 = np.einsum("hnk,hnk->hn", r, r) / np.append(s2, 1.0)[corr]
        return fit, chi2, valid

    def _verify(
        self,
        P: Array,
        s2: Array,
        NB: Array | None,
        hj: Array,
        corr: Array,
        anchor: Array | None,
        reassociate: bool,
        pri: PriorArrays | None = None,
        retry: bool = True,
    ) -> _Verified:
        """Fit, optionally re-associate and refit, and gate a batch of hypotheses; with
        ``retry``, a failing hypothesis is refitted once without its worst LED."""
        cfg = self.config
        fit, chi2, w = self._fit(P, s2, hj, corr)
        R, t, rms, sv, cen = fit.R, fit.t, fit.rms, fit.sv, fit.centroid
        if reassociate and NB is not None and anchor is not None:
            K = len(P)
            cand = NB[anchor]  # (H, Nb)
            Px = np.vstack([P, np.full((1, 3), FAR_M)])
            pred = np.einsum("hij,hnj->hni", R, self.leds[hj]) + t[:, None, :]
            d = Px[cand][:, None, :, :] - pred[:, :, None, :]  # (H, n_max, Nb, 3)
            c2 = np.einsum("hnbk,hnbk->hnb", d, d) / np.append(s2, 1.0)[cand][:, None, :]
            best = c2.argmin(axis=2)
            rows = np.arange(len(hj))[:, None]
            bval = c2[rows, np.arange(self.n_max)[None, :], best]
            hit = (bval <= cfg.max_chi**2) & self.valid[hj] & (cand[rows, best] < K)
            new = resolve_duplicates(np.where(hit, cand[rows, best], -1), bval)
            # a poor first fit (one LED far off) re-associates badly: never lose LEDs here,
            # the outlier retry below drops the worst one instead
            changed = np.any(new != corr, axis=1) & (
                (new >= 0).sum(axis=1) >= (corr >= 0).sum(axis=1)
            )
            if changed.any():
                corr = np.where(changed[:, None], new, corr)
                f2, c22, w2 = self._fit(P, s2, hj[changed], corr[changed])
                R, t, rms, sv, cen = R.copy(), t.copy(), rms.copy(), sv.copy(), cen.copy()
                R[changed], t[changed], rms[changed], sv[changed] = f2.R, f2.t, f2.rms, f2.sv
                cen[changed] = f2.centroid
                chi2, w = chi2.copy(), w.copy()
                chi2[changed], w[changed] = c22, w2
        v = self._gate(P, hj, corr, R, t, rms, sv, chi2, w, pri, cen)
        # one outlier (e.g. a centroid biased by a stray reflection merged with the spot):
        # drop the worst LED and refit, if enough LEDs remain
        if not retry:
            return v
        retry = np.nonzero(~v.ok & (v.count > self._need(pri, hj)))[0]
        if len(retry):
            c2 = corr[retry].copy()
            c2[np.arange(len(retry)), chi2[retry].argmax(axis=1)] = -1
            f2, chi22, w2 = self._fit(P, s2, hj[retry], c2)
            v2 = self._gate(
                P, hj[retry], c2, f2.R, f2.t, f2.rms, f2.sv, chi22, w2, pri, f2.centroid
            )
            better = v2.ok
            if better.any():
                rows = retry[better]
                v = _Verified(*(np.array(a) for a in v))
                for field_v, field_v2 in zip(v, v2):
                    field_v[rows] = field_v2[better]
        return v

    def _gate(
        self,
        P: Array,
        hj: Array,
        corr: Array,
        R: Array,
        t: Array,
        rms: Array,
        sv: Array,
        chi2: Array,
        w: Array,
        pri: PriorArrays | None = None,
        centroid: Array | None = None,
    ) -> _Verified:
        """Apply the acceptance tests to fitted hypotheses (see :class:`IdentifyConfig`).

        ``w``: (H, n) LEDs used (bools); ``centroid``: (H, 3) centroid of their points
        (computed when not given).  With priors, a hypothesis consistent with its marker's
        prior needs only ``prior_min_leds`` LEDs and scores ``prior_bonus`` more."""
        cfg = self.config
        count = w.sum(axis=1)
        cnt = np.maximum(count, 1)
        nrms2 = chi2.sum(axis=1) / cnt
        maxchi2 = chi2.max(axis=1)
        cons = None if pri is None else consistent(pri, hj, R, t)
        ok = count >= cfg.min_leds
        if cons is not None:
            ok |= cons & (count >= cfg.prior_min_leds)
        ok &= sv[:, 1] > cfg.collinear_ratio * sv[:, 0]
        ok &= nrms2 <= cfg.max_nrms**2
        if cfg.min_leds > 3 and cons is None:
            ok &= maxchi2 <= cfg.max_chi**2
        else:
            ok &= maxchi2 <= np.where(count <= 3, cfg.max_chi_3**2, cfg.max_chi**2)
        ok &= rms <= cfg.rms_abs_max_m
        # LED facing: the marker normal must point toward the camera
        if self.has_normal.any():
            if centroid is None:
                Px = np.vstack([P, np.zeros((1, 3))])
                centroid = (w[:, None, :].astype(np.float64) @ Px[corr])[:, 0] / cnt[:, None]
            n_cam = (R @ self.normals[hj][:, :, None])[:, :, 0]
            facing = -np.einsum("hk,hk->h", n_cam, centroid)
            limit = cfg.min_facing_cos * np.sqrt(np.einsum("hk,hk->h", centroid, centroid))
            ok &= ~self.has_normal[hj] | (facing > limit)
        if cfg.reject_fragile:
            ok &= ~self.fragile[hj, w @ self._bits]
        score = count - (cfg.rms_weight / cfg.max_nrms) * np.sqrt(nrms2)
        if cons is not None:
            score = score + cfg.prior_bonus * cons
        return _Verified(hj, corr, R, t, rms, count.astype(np.intp), score, ok)


__all__ = ["HypothesisVerifier"]
