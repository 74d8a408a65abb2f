"""The adaptive rule in time: the midpoint rule where F is still over a step, sub-stepped
sixth-order Magnus steps where it moves, and a positive semi-definite Qd.

Along a flight most steps see an F that hardly changes (on ``ln93-fighter`` about 6,000 of the
7,200 flight steps: the trend columns C_ij t and slow velocity terms), where the midpoint rule's
local error is below 1.4e-11 of P; the rest (climbs and level-offs, where the baro gains k1-k4
move between 0 and 1 within a second, and the rolls and pull-ups, where the attitude and the
specific force turn) need the accurate rule. With the blocks of F in internal order
(A = F_cc, B = F_cd) at the knots t - h, t, t + h, t + 2h around a step [t, t + h], and the
scaled norm |X|_w = max_ij |X_ij| w_j / s_i,

    m_A = |A(t + h) - A(t)|_s / h,            m_B = |B(t + h) - B(t)|_sigma / h,
    c_X = max(|X(t - h) - 2 X(t) + X(t + h)|, |X(t) - 2 X(t + h) + X(t + 2h)|) / h^2,

s the Parlett-Reinsch balancing of |A| (powers of two: the states' natural scales relative to
each other) and sigma_j the driver's size (its initial sigma, or its steady-state sigma
sqrt(q_j / (2 |lambda_j|)) when P0 leaves it at zero), both taken once per plan
(:func:`motion_scales`). The second differences vanish on entries linear in t (the trend
columns, which move at every step but which the midpoint rule takes to 1e-11), so a step is
*moving* when c_A or c_B exceeds CURVE_TOL, or when a steady ramp is fast (m_A > MOTION_TOL_A,
m_B > MOTION_TOL). Moving steps are three ``"magnus6"`` sub-steps composed (``"magnus6x3"``),
the others the midpoint rule (``"midpoint"``'s numbers: bit for bit where the window's
kernel call takes them, to rounding where a still window is left to the step-by-step
discretiser).

The Magnus Qd is indefinite to within its truncation error (docs/engine.md, "The rule in
time"). Qd = [[Q_cc, Q_cd], [Q_cd^T, diag(d)]] (the drivers' block is diagonal by structure)
is positive semi-definite exactly when its Schur complement S = Q_cc - Q_cd diag(d)^+ Q_cd^T
is. The exact S is, so the nearest positive semi-definite matrix to the Magnus S in the
correlation-scaled Frobenius norm, S+ = D V max(Lambda, floor) V^T D (D = diag(Q_cc)^1/2,
D^-1 S D^-1 = V Lambda V^T), is no farther from the exact S than twice the Magnus S is:
Q_cc+ = S+ + Q_cd diag(d)^+ Q_cd^T keeps the rule's order, keeps Q_cd and d, and lets the U-D
paths factor Qd (the floor, 1e-9, keeps their pivots above the round-off).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import matrix_balance

__all__ = ["CURVE_TOL", "MOTION_TOL", "MOTION_TOL_A", "PSD_FLOOR", "SCALE_SAMPLES", "coupled_scales",
           "driver_scales", "motion_scales", "motion_times", "step_motion", "moving_steps", "moving_mask",
           "project_psd", "adaptive_items"]

#: Threshold on the second differences c_A, c_B [1/s^2]. On ``ln93-fighter`` (1 s steps, F
#: linear between the trajectory's 1 Hz samples) the moving steps start at 4.8e-9 and the still
#: ones stay below 1e-12 (the trend columns C_ij t are linear in t): any threshold from 1e-11
#: to 3e-9 picks the same 1,168 of the 7,200 flight steps, whose neighbours the midpoint rule
#: leaves with a local error below 1.4e-11 of P.
CURVE_TOL = 1e-10
#: Threshold on the B part of the step motion m_B [1/s] (a steady ramp; the trend columns'
#: ramp reaches 8.7e-8 on ``ln93-fighter``, its moving steps 1.6e-7 and more).
MOTION_TOL = 1e-6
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


def motion_times(steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The knots t - h, t, t + h, t + 2h of the steps [t, t + h] (K, 2) at which the motion
    test evaluates the model: the unique times (u,) (consecutive steps share their knots) and
    the indices (4, K) of each step's four knots in them."""
    K = len(steps)
    h = steps[:, 1]
    uniq, back = np.unique(np.concatenate([steps[:, 0] + j * h for j in (-1, 0, 1, 2)]), return_inverse=True)
    return uniq, back.reshape(4, K)


def step_motion(at: list, h: np.ndarray, s: np.ndarray, sigma: np.ndarray) -> tuple:
    """(m_A, m_B, c_A, c_B) (K,) of the module docstring from the blocks (A, B, ...) at t - h,
    t, t + h and t + 2h of each step [t, t + h] (``at``: four tuples starting with A and B): the
    scaled largest change of A and of B over the step [1/s] and their largest second
    difference, at either end, over h^2 [1/s^2]."""
    K = len(h)

    def scaled(X, col):
        Y = np.abs(X) * (col[None, None, :] / s[None, :, None])
        return Y.reshape(K, -1).max(axis=1) if Y.size else np.zeros(K)

    out = []
    for blk, col in ((0, s), (1, sigma)):
        F0, F1, F2, F3 = (a[blk] for a in at)
        first = scaled(F2 - F1, col) / h
        second = np.maximum(scaled(F0 - 2.0 * F1 + F2, col), scaled(F1 - 2.0 * F2 + F3, col)) / (h * h)
        out.append((first, second))
    (mA, cA), (mB, cB) = out
    return mA, mB, cA, cB


def moving_steps(at: list, h: np.ndarray, s: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Boolean (K,): the steps on which F moves (:func:`step_motion` above its thresholds)."""
    mA, mB, cA, cB = step_motion(at, h, s, sigma)
    return (cA > CURVE_TOL) | (cB > CURVE_TOL) | (mA > MOTION_TOL_A) | (mB > MOTION_TOL)


def moving_mask(dynamics, structure, steps: np.ndarray, scales: tuple) -> tuple[np.ndarray, tuple]:
    """The moving steps (K,) among ``steps`` (K, 2) of a model (``scales``:
    :func:`motion_scales`), and its blocks (A, B, l, Qcc, q) at the steps' midpoints (the still
    steps' midpoint rule): one ``entries_at`` call for the knots (:func:`motion_times`) and the
    midpoints."""
    from navsofe.estimation.batch_discretize import blocks_from_entries, midpoint_times

    uniq, back = motion_times(steps)
    U = len(uniq)
    both = blocks_from_entries(dynamics.entries_at(np.concatenate([uniq, midpoint_times(steps)])), structure)
    blocks = tuple(x[:U] for x in both)
    mids = tuple(x[U:] for x in both)
    h = steps[:, 1]
    if not (np.all(back[0] == back[1] - 1) and np.all(back[2] == back[1] + 1) and np.all(back[3] == back[1] + 2)):
        at = [tuple(x[back[j]] for x in blocks[:2]) for j in range(4)]
        return moving_steps(at, h, *scales), mids
    # each step's knots are consecutive times: the differences of neighbouring times, once each
    s, sigma = scales
    parts = []
    for X, col in ((blocks[0], s), (blocks[1], sigma)):
        w = col[None, None, :] / s[None, :, None]
        d1 = np.abs(np.diff(X, axis=0)) * w
        d2 = np.abs(X[:-2] - 2.0 * X[1:-1] + X[2:]) * w
        d1 = d1.reshape(len(d1), -1).max(axis=1) if X[0].size else np.zeros(len(d1))
        d2 = d2.reshape(len(d2), -1).max(axis=1) if X[0].size else np.zeros(len(d2))
        parts.append((d1[back[1]] / h, np.maximum(d2[back[1] - 1], d2[back[2] - 1]) / (h * h)))
    (mA, cA), (mB, cB) = parts
    move = (cA > CURVE_TOL) | (cB > CURVE_TOL) | (mA > MOTION_TOL_A) | (mB > MOTION_TOL)
    return move, mids


def project_psd(qd_cc: np.ndarray, qd_cd: np.ndarray, qd_dd: np.ndarray) -> None:
    """Make each step's Qd (K stacked blocks, internal order) positive semi-definite, in place,
    by the nearest positive semi-definite Schur complement (module docstring).

    Qd = [[Q_cc, Q_cd], [Q_cd^T, diag(d)]] with d >= 0 is positive semi-definite if and only if
    S = Q_cc - Q_cd diag(d)^+ Q_cd^T is (and Q_cd vanishes where d does); S is replaced by
    D V max(Lambda, PSD_FLOOR) V^T D (D = diag(Q_cc)^1/2, D^-1 S D^-1 = V Lambda V^T, on the
    coupled states with Q_cc,ii > 0) where it has an eigenvalue below PSD_FLOOR, and Q_cc by
    S + Q_cd diag(d)^+ Q_cd^T. Q_cd and d (the diagonal drivers' block, diagonal by structure)
    are kept; steps already positive definite are left as they are, bit for bit.
    """
    K = qd_cc.shape[0]
    inv = np.where(qd_dd > 0, 1.0 / np.where(qd_dd > 0, qd_dd, 1.0), 0.0)
    W = qd_cd * inv[:, None, :]
    G = W @ np.swapaxes(qd_cd, 1, 2)  # Q_cd diag(d)^+ Q_cd^T
    S = qd_cc - G
    S = 0.5 * (S + np.swapaxes(S, 1, 2))
    active = np.diagonal(qd_cc, axis1=1, axis2=2) > 0
    for key in np.unique(active, axis=0):
        sel = np.flatnonzero(np.all(active == key, axis=1))
        a = np.flatnonzero(key)
        if not len(a) or not K:
            continue
        sub = S[sel][:, a[:, None], a[None, :]]
        sd = np.sqrt(np.diagonal(qd_cc[sel][:, a[:, None], a[None, :]], axis1=1, axis2=2))
        scale = sd[:, :, None] * sd[:, None, :]
        w, V = np.linalg.eigh(sub / scale)
        low = np.flatnonzero(np.any(w < PSD_FLOOR, axis=1))
        if not len(low):
            continue
        R = (V[low] * np.maximum(w[low], PSD_FLOOR)[:, None, :]) @ np.swapaxes(V[low], 1, 2)
        fixed = R * scale[low]
        fixed = 0.5 * (fixed + np.swapaxes(fixed, 1, 2))
        rows = sel[low]
        full = S[rows]
        full[:, a[:, None], a[None, :]] = fixed
        qd_cc[rows] = full + G[rows]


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
    from navsofe.estimation.batch_discretize import TransitionBatch, attach_noise_roots

    K = len(steps)
    scales = getattr(planned, "_motion_scales", None)
    if scales is None:
        scales = planned._motion_scales = motion_scales(planned.dynamics, planned.structure, planned.plan)
    move, mids = moving_mask(planned.dynamics, planned.structure, steps, scales)
    still = None
    if not move.all():  # the midpoint rule on the still steps, their model already evaluated
        still = planned._rule_batch(steps[~move], method, "midpoint", tuple(x[~move] for x in mids))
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
