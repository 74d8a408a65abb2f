"""Robust measurement gating for the recorded-data filters: a vector measurement's innovations
tested together, beyond the per-scalar sigma gate of the engine.

For the innovations nu = y - H x_hat with covariance S = H P H^T + R (before the update):

* ``"gate"`` (default): the engine's scalar gate, |nu_j| > gate sigma_j rejects (unchanged);
* ``"huber"``: no rejection; R_jj is multiplied by max(1, |z_j|/k), z_j = nu_j / sqrt(S_jj)
  (:func:`navsofe.gnss.fde.huber_inflation`: Huber's weight as an inflated variance), so an
  outlier is damped in proportion to its size;
* ``"fde"``: iterative exclusion in innovation space -- while nu^T S^-1 nu exceeds the
  chi-square quantile with dim(nu) degrees of freedom at ``p_fa``, the measurement with the
  largest standardised innovation |(S^-1 nu)_j| / sqrt((S^-1)_jj) (the w-test of the innovation,
  Teunissen & Salzmann 1989) is excluded; at most dim(nu) - 1 exclusions. Excluded
  measurements are recorded as rejected innovations.
"""

from __future__ import annotations

import numpy as np

from navsofe.gnss.fde import chi2_threshold, huber_inflation

__all__ = ["robust_update", "innovation_exclusion", "GATING"]

GATING = ("gate", "huber", "fde")


def innovation_exclusion(nu: np.ndarray, S: np.ndarray, p_fa: float = 1e-3) -> np.ndarray:
    """Mask of the innovations kept by the iterative chi-square exclusion (module docstring)."""
    keep = np.ones(len(nu), bool)
    while keep.sum() >= 2:
        idx = np.flatnonzero(keep)
        si = np.linalg.inv(S[np.ix_(idx, idx)])
        a = si @ nu[idx]
        if float(nu[idx] @ a) <= chi2_threshold(len(idx), p_fa):
            break
        keep[idx[int(np.argmax(np.abs(a) / np.sqrt(np.diag(si))))]] = False
    return keep


def robust_update(eng, kind: str, components: list[str], H: np.ndarray, y: np.ndarray, R: np.ndarray,
                  gate: float | None, mode: str = "gate", k: float = 3.0, p_fa: float = 1e-3) -> None:
    """``eng.update`` with the gating ``mode`` of the module docstring."""
    if mode == "gate" or len(y) == 0:
        eng.update(kind, components, H, y, R, gate)
        return
    H = np.atleast_2d(H)
    nu = np.asarray(y, dtype=float) - H @ eng.kf.x
    S = H @ eng.kf.P @ H.T + R
    if mode == "huber":
        R = R.copy()
        z = nu / np.sqrt(np.diag(S))
        R[np.diag_indices_from(R)] *= huber_inflation(z, k)
        eng.update(kind, components, H, y, R, None)
        return
    if mode != "fde":
        raise ValueError(f"unknown gating {mode!r} (expected one of {GATING})")
    keep = innovation_exclusion(nu, S, p_fa)
    if keep.any():
        i = np.flatnonzero(keep)
        eng.update(kind, [components[j] for j in i], H[i], np.asarray(y)[i], R[np.ix_(i, i)], gate)
    from navsofe.ins.integration import Innovation

    for j in np.flatnonzero(~keep):
        eng.innovations.append(Innovation(eng.nav.t, kind, components[j], float(nu[j]), float(np.sqrt(S[j, j])), False))
