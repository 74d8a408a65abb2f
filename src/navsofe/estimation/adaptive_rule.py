"""The adaptive rule in time: the midpoint rule where F is still over a step, sub-stepped
sixth-order Magnus steps where it moves, and a positive semi-definite Qd.

Along a flight most steps see an F that hardly changes (on ``ln93-fighter`` 6,064 of the 7,200
flight steps: the trend columns C_ij t and slow velocity terms), where the midpoint rule's local
error is below 1e-11 of P; the rest (climbs and level-offs, where the baro gains k1-k4 move
between 0 and 1 within a second, and the rolls, where the body-to-true attitude turns) need the
accurate rule. Per step [t, t + h], with the blocks of F in internal order (A = F_cc,
B = F_cd) at both ends,

    m = max( max_ij |A_ij(t + h) - A_ij(t)| s_j / s_i,  max_ij |B_ij(t + h) - B_ij(t)| sigma_j / s_i ) / h,

s the Parlett-Reinsch balancing of |A| (powers of two; the states' natural scales relative to
each other; m is a rate [1/s], so a halved step meets the same threshold where F moves
at the same speed) and sigma_j the driver's size (its initial sigma, or its steady-state sigma
sqrt(q_j / (2 |lambda_j|)) when P0 leaves it at zero). A step is *moving* when m > MOTION_TOL on
the B part or m > MOTION_TOL_A on the A part (s and sigma are taken once per plan,
:func:`motion_scales`); moving steps are three ``"magnus6"`` sub-steps
composed (``"magnus6x3"``), the others the midpoint rule (the same numbers as ``"midpoint"``).

The Magnus Qd is indefinite to within its truncation error (docs/engine.md, "The rule in
time"). The exact Qd is positive semi-definite, so its nearest such matrix in the
correlation-scaled Frobenius norm, Qd+ = D V max(Lambda, 0) V^T D (D = diag(Qd)^1/2,
D^-1 Qd D^-1 = V Lambda V^T, on the states with Qd_ii > 0), is no farther from it than twice
the Magnus Qd: the projection keeps the rule's order and lets the U-D paths factor Qd.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import matrix_balance

__all__ = ["MOTION_TOL", "MOTION_TOL_A", "SCALE_SAMPLES", "coupled_scales", "driver_scales", "motion_scales",
           "step_motion", "moving_steps",
           "project_psd", "adaptive_items"]

#: Threshold on the B part of the step motion m. On ``ln93-fighter`` (1 s steps) the still steps
#: reach 8.7e-8 (the trend columns) with a midpoint local error below 1.4e-11 of P, the moving
#: ones start at 1.6e-7.
MOTION_TOL = 1.2e-7
#: Smallest eigenvalue the projection leaves in the correlation-scaled Qd (a singular Qd would
#: give the U-D factors pivots of the size of the round-off).
PSD_FLOOR = 1e-9
#: Threshold on the A part (the still steps' velocity terms reach 9.7e-7 there).
MOTION_TOL_A = 1e-5


def coupled_scales(A: np.ndarray) -> np.ndarray:
    """Balancing scales s (c,) of the coupled block: ``scipy.linalg.matrix_balance`` of the
    largest |A| over the steps (K, c, c) (powers of two, no permutation)."""
    M = np.abs(np.asarray(A, dtype=float)).max(axis=0)
    if M.size == 0:
        return np.ones(0)
    _, (s, _perm) = matrix_balance(M, permute=False, separate=True)
    return np.asarray(s, dtype=float)


def driver_scales(p0_diag: np.ndarray, lam: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The size sigma_j of each diagonal state: sqrt(P0_jj), or sqrt(q_j / (2 |lambda_j|)) for a
    Markov state that P0 leaves at zero (0 for a bias with neither)."""
    p0 = np.asarray(p0_diag, dtype=float)
    lam = np.asarray(lam, dtype=float)
    q = np.asarray(q, dtype=float)
    steady = np.where(lam < 0, q / (2.0 * np.abs(np.where(lam < 0, lam, -1.0))), 0.0)
    return np.sqrt(np.maximum(p0, steady))


#: Times along the plan at which the scales are taken (the same for any step length).
SCALE_SAMPLES = 16


def motion_scales(dynamics, structure, plan: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s, sigma) of the module docstring for a model along a plan of steps (K, 2): s from the
    largest |A| at :data:`SCALE_SAMPLES` times evenly spread over the plan's span (not its
    steps, so that a halved step finds the same scales), sigma from P0, lambda and q there."""
    from navsofe.estimation.batch_discretize import blocks_from_entries

    t0, t1 = float(plan[0, 0]), float(plan[-1, 0] + plan[-1, 1])
    times = t0 + (t1 - t0) * (np.arange(SCALE_SAMPLES) + 0.5) / SCALE_SAMPLES
    A, _B, lam, _Qcc, q = blocks_from_entries(dynamics.entries_at(times), structure)
    p0 = np.diag(dynamics.initial_covariance())[structure.order[structure.nc:]]
    return coupled_scales(A), driver_scales(p0, lam.min(axis=0), q.max(axis=0))


def step_motion(start: tuple, end: tuple, h: np.ndarray, s: np.ndarray, sigma: np.ndarray):
    """(m_A, m_B) (K,) [1/s] of the module docstring from the blocks (A, B, ...) at the steps'
    starts and ends."""
    A0, B0 = start[0], start[1]
    A1, B1 = end[0], end[1]
    K = len(h)
    dA = np.abs(A1 - A0) * (s[None, None, :] / s[None, :, None])
    dB = np.abs(B1 - B0) * (sigma[None, None, :] / s[None, :, None])
    mA = dA.reshape(K, -1).max(axis=1) if dA.size else np.zeros(K)
    mB = dB.reshape(K, -1).max(axis=1) if dB.size else np.zeros(K)
    return mA / h, mB / h


def moving_steps(start: tuple, end: tuple, h: np.ndarray, s: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Boolean (K,): the steps on which F moves (:func:`step_motion` above its thresholds)."""
    mA, mB = step_motion(start, end, h, s, sigma)
    return (mA > MOTION_TOL_A) | (mB > MOTION_TOL)


def project_psd(qd_cc: np.ndarray, qd_cd: np.ndarray, qd_dd: np.ndarray) -> None:
    """Replace each step's Qd (K stacked blocks, internal order) by its nearest positive
    semi-definite matrix in the correlation-scaled Frobenius norm (module docstring), in place.

    Works on S = the coupled states and the diagonal states correlated with them; the other
    diagonal states keep max(qd_dd, 0). States with a zero variance are left out (their row is
    zero in a positive semi-definite Qd).
    """
    K, c = qd_cc.shape[0], qd_cc.shape[1]
    cols = np.flatnonzero(np.any(qd_cd != 0, axis=(0, 1)))
    m = c + len(cols)
    Q = np.zeros((K, m, m))
    Q[:, :c, :c] = qd_cc
    Q[:, :c, c:] = qd_cd[:, :, cols]
    Q[:, c:, :c] = np.swapaxes(Q[:, :c, c:], 1, 2)
    Q[:, np.arange(c, m), np.arange(c, m)] = qd_dd[:, cols]
    Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
    d = np.diagonal(Q, axis1=1, axis2=2)
    active = d > 0
    for key in np.unique(active, axis=0):
        sel = np.flatnonzero(np.all(active == key, axis=1))
        a = np.flatnonzero(key)
        if not len(a):
            continue
        sub = Q[sel][:, a[:, None], a[None, :]]
        sd = np.sqrt(np.diagonal(sub, axis1=1, axis2=2))
        R = sub / (sd[:, :, None] * sd[:, None, :])
        w, V = np.linalg.eigh(R)
        if np.all(w >= PSD_FLOOR):
            continue
        R = (V * np.maximum(w, PSD_FLOOR)[:, None, :]) @ np.swapaxes(V, 1, 2)
        sub = R * (sd[:, :, None] * sd[:, None, :])
        sub = 0.5 * (sub + np.swapaxes(sub, 1, 2))
        full = Q[sel]
        full[:, a[:, None], a[None, :]] = sub
        Q[sel] = full
    inactive = ~active
    Q[inactive[:, :, None] | inactive[:, None, :]] = 0.0
    qd_cc[:] = Q[:, :c, :c]
    qd_cd[:, :, cols] = Q[:, :c, c:]
    qd_dd[:, cols] = np.diagonal(Q, axis1=1, axis2=2)[:, c:]
    np.maximum(qd_dd, 0.0, out=qd_dd)


def adaptive_items(planned, steps: np.ndarray, method: str) -> list:
    """Transitions of the steps (K, 2) under the adaptive rule (module docstring) for a
    :class:`~navsofe.estimation.batch_discretize.PlannedDiscretizer` ``planned``; None where a
    still window is left to its step-by-step fallback (as under ``"midpoint"``).

    Parameters
    ----------
    planned : PlannedDiscretizer
        Gives the model, its structure and the rules' batches.
    steps : ndarray, shape (K, 2)
        (start, length) [s] of each step.
    method : {"series", "expm"}
        The kernel or the Van Loan reference (the same steps move under both).

    Returns
    -------
    list
        K :class:`~navsofe.estimation.discretize.Transition` or None.
    """
    from navsofe.estimation.batch_discretize import (
        TransitionBatch,
        attach_noise_roots,
        blocks_from_entries,
    )

    K = len(steps)
    h = steps[:, 1]
    ends = blocks_from_entries(planned.dynamics.entries_at(np.concatenate([steps[:, 0], steps[:, 0] + h])),
                               planned.structure)
    start, end = tuple(x[:K] for x in ends), tuple(x[K:] for x in ends)
    scales = getattr(planned, "_motion_scales", None)
    if scales is None:
        scales = planned._motion_scales = motion_scales(planned.dynamics, planned.structure, planned.plan)
    move = moving_steps(start, end, h, *scales)
    still = planned._rule_batch(steps[~move], method, "midpoint") if not move.all() else None
    if not move.any():
        if still is None:
            return [None] * K
        items = still.transitions()
        attach_noise_roots(still, items)
        return items
    fast = planned._rule_batch(steps[move], method, "magnus6x3")
    project_psd(fast.qd_cc, fast.qd_cd, fast.qd_dd)
    if still is None and not move.all():  # a still part constant over the window: the fallback
        fast_items = fast.transitions()
        attach_noise_roots(fast, fast_items)
        items: list = [None] * K
        for k, tr in zip(np.flatnonzero(move).tolist(), fast_items, strict=True):
            items[k] = tr
        return items
    parts = [(move, fast)] + ([(~move, still)] if still is not None else [])
    arrays = []
    for name in ("phi_cc", "phi_cd", "lam", "qd_cc", "qd_cd", "qd_dd"):
        ref = getattr(fast, name)
        out = np.empty((K,) + ref.shape[1:])
        for sel, b in parts:
            out[sel] = getattr(b, name)
        arrays.append(out)
    batch = TransitionBatch(fast.nc, *arrays)
    items = batch.transitions()
    for sel, _b in parts:  # noise roots of the two parts found apart (the projected Qd may be singular)
        idx = np.flatnonzero(sel)
        sub = TransitionBatch(fast.nc, *(a[idx] for a in arrays))
        attach_noise_roots(sub, [items[k] for k in idx.tolist()])
    return items
