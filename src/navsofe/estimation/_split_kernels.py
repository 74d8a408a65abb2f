"""Compiled steps of the split filter-chain covariance (:mod:`navsofe.estimation.chain_split`).

The joint state of the chain is split into the receiver group F = [x_F; e1; e2_F] (the truth
states the first filter sees, its error, the second filter's states that estimate the first
filter's outputs) and the rest L = [x_L; e2_L] (docs/architectures.md §3, "The split chain").
Between the second filter's updates F and L have block-diagonal transitions and independent
noise, and the first filter's updates touch F only, so the covariance is kept as P_LL (the
blocks Pxx, PEx, PEE of :mod:`navsofe.estimation._chain_kernels` over [x_L; e2_L]), P_FF and
the cross block P_FL = [C_Fx, C_Fe]. An operation on F alone acts on P_FL from the left, one
on L alone from the right; the two commute, so the receiver's steps and updates of a whole
window run in one call (:func:`receiver_window`), L's steps right-multiply the cross block
(:func:`right_cross`), and the second filter's updates take every block (:func:`update_split`).

Without numba (``NAVSOFE_NO_NUMBA``) these run as plain Python/NumPy (the same numbers).
"""

from __future__ import annotations

import numpy as np

from navsofe._numba import jit
from navsofe.estimation._chain_kernels import (
    _any_nonzero,
    _rows,
    _transpose,
    first_gain,
    map_left,
    phi_right_t,
    propagate_filter,
    scalar_joseph,
    sym_add,
)

__all__ = ["compose_step", "receiver_window", "right_cross", "update_split"]


@jit
def _copy(dst, src):  # pragma: no cover - compiled
    """dst[:, :] = src (2-D)."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = src[i, j]


@jit
def _sparse_left(ptr, col, val, X):  # pragma: no cover - compiled
    """M X for M (nr, n) in sparse rows (row i: col/val[ptr[i]:ptr[i + 1]]) and X (n, k)."""
    out = np.empty((ptr.shape[0] - 1, X.shape[1]))
    map_left(ptr, col, val, X, out)
    return out


@jit
def _sparse_right_t(X, ptr, col, val):  # pragma: no cover - compiled
    """X W^T (k, nr) for W (nr, n) in sparse rows."""
    return _transpose(_sparse_left(ptr, col, val, _transpose(X)))


@jit
def receiver_window(PFF, CFx, CFe, mF, P1, ops, a_ptr, a_col, a_val, QF, dF, phi1, q1, rA, rH, rrf, rrt, GK,
                    gain_rows):  # pragma: no cover - compiled
    """The receiver group's steps and first-filter updates of one window, in place.

    Parameters
    ----------
    PFF, CFx, CFe, mF : ndarray
        P_FF (nF, nF), the cross blocks C_Fx (nF, n_xL), C_Fe (nF, n_eL) and the mean of F.
    P1 : ndarray, shape (n1, n1)
        The first filter's own covariance.
    ops : ndarray of int, shape (N, 3)
        (0, j, f): a step with the tables j (A_F in sparse rows a_ptr[j], a_col[j], a_val[j],
        Qd_F = QF[j], the first filter's phi1[j], q1[j]) and the mean forcing dF[f]; (1, r0, r1):
        the first filter's vector update with the rows r0:r1 of rA (over F), rH (its own),
        rrf, rrt (filter and true noise variances).
    GK : ndarray, shape (nF, n1)
        The gain's map onto F: K_F = GK K (K the first filter's gain); ``gain_rows`` its
        nonzero rows (e1, e2_F): the rows of the cross block an update changes.

    Returns
    -------
    int
        The number of vector updates with H P1 H^T + R not positive definite (skipped).
    """
    bad = 0
    nF = PFF.shape[0]
    nx, ne = CFx.shape[1], CFe.shape[1]
    ng = gain_rows.shape[0]
    G = np.empty((ng, GK.shape[1]))
    for i in range(ng):
        for j in range(GK.shape[1]):
            G[i, j] = GK[gain_rows[i], j]
    cols = np.empty(nF, dtype=np.int64)
    for o in range(ops.shape[0]):
        if ops[o, 0] == 0:
            j, f = ops[o, 1], ops[o, 2]
            ptr, col, val = a_ptr[j], a_col[j], a_val[j]
            sym_add(PFF, _sparse_right_t(_sparse_left(ptr, col, val, PFF), ptr, col, val), QF[j])
            _copy(CFx, _sparse_left(ptr, col, val, CFx))
            _copy(CFe, _sparse_left(ptr, col, val, CFe))
            m = np.zeros(nF)
            for i in range(nF):
                for p in range(ptr[i], ptr[i + 1]):
                    m[i] += val[p] * mF[col[p]]
            for i in range(nF):
                mF[i] = m[i] + dF[f, i]
            propagate_filter(P1, phi1[j], q1[j])
            continue
        r0, r1 = ops[o, 1], ops[o, 2]
        q = r1 - r0
        a = _rows(rA, r0, r1)
        K = first_gain(P1, _rows(rH, r0, r1), rrf[r0:r1])
        if K.shape[1] == 0:
            bad += 1
            continue
        KG = np.dot(G, K)  # the gain's nonzero rows (ng, q)
        nc = 0
        for c in range(nF):  # a's nonzero columns
            for i in range(q):
                if a[i, c] != 0.0:
                    cols[nc] = c
                    nc += 1
                    break
        aX = np.zeros((q, nx))  # a C_Fx, a C_Fe, a m_F
        aE = np.zeros((q, ne))
        am = np.zeros(q)
        for i in range(q):
            for e in range(nc):
                c = cols[e]
                w = a[i, c]
                for k in range(nx):
                    aX[i, k] += w * CFx[c, k]
                for k in range(ne):
                    aE[i, k] += w * CFe[c, k]
                am[i] += w * mF[c]
        UF = np.dot(PFF, a.T)  # P_FF a^T (products as update_first: the same rounding)
        St = np.dot(a, UF)
        for i in range(q):
            St[i, i] += rrt[r0 + i]
        dX = np.dot(KG, aX)
        dE = np.dot(KG, aE)
        KS = np.dot(np.dot(KG, St), KG.T)
        KU = np.dot(KG, UF.T)  # (ng, nF)
        for g in range(ng):
            r = gain_rows[g]
            for k in range(nx):
                CFx[r, k] -= dX[g, k]
            for k in range(ne):
                CFe[r, k] -= dE[g, k]
            for k in range(q):
                mF[r] -= KG[g, k] * am[k]
        for g in range(ng):  # P_FF - K U^T - U K^T + K S_t K^T on the gain's rows and columns
            r = gain_rows[g]
            for c in range(nF):
                PFF[r, c] -= KU[g, c]
                PFF[c, r] -= KU[g, c]
            for h in range(ng):
                PFF[r, gain_rows[h]] += 0.5 * (KS[g, h] + KS[h, g])
    return bad


@jit
def right_cross(CFx, CFe, phi_cc, phi_drv, drv, lam, phi2, wx_ptr, wx_col, wx_val, ws_ptr, ws_col,
                ws_val):  # pragma: no cover - compiled
    """The cross block P_FL over one step of L, in place: P_FL <- P_FL A_L^T with
    A_L = [[Phi_t, 0], [W_x Phi_t - Phi_2 W_s, Phi_2]] (L's truth transition in block form,
    the second filter's Phi_2 on e2_L, W_x = Tx, W_s = S on those rows):

        C_Fx+ = C_Fx Phi_t^T,     C_Fe+ = C_Fx+ W_x^T + (C_Fe - C_Fx W_s^T) Phi_2^T.
    """
    E = np.dot(CFe, phi2.T)
    if not _any_nonzero(CFx):  # Cov(F, x_L) = 0 (a cascade without Markov states: docs §3)
        _copy(CFe, E)
        return
    Y = np.empty((CFx.shape[0], CFx.shape[1]))
    phi_right_t(CFx, phi_cc, phi_drv, drv, lam, Y)
    D = np.dot(_sparse_right_t(CFx, ws_ptr, ws_col, ws_val), phi2.T)
    W = _sparse_right_t(Y, wx_ptr, wx_col, wx_val)
    for i in range(E.shape[0]):
        for j in range(E.shape[1]):
            CFe[i, j] = W[i, j] + E[i, j] - D[i, j]
    _copy(CFx, Y)


@jit
def _add_row(u, M, j, w):  # pragma: no cover - compiled
    """u += w M[j, :]."""
    for i in range(u.shape[0]):
        u[i] += M[j, i] * w


@jit
def _add_column(ux, ue, uF, Mx, Me, MF, j, w, x_first):  # pragma: no cover - compiled
    """Column j of P over (x_L, e2_L, F) times w into (ux, ue, uF): for an x_L state
    (``x_first``) the rows j of Pxx, the column j of PEx and of C_Fx; for an e2_L state the
    row j of PEx, of PEE, the column j of C_Fe."""
    if x_first:
        _add_row(ux, Mx, j, w)
        for i in range(ue.shape[0]):
            ue[i] += Me[i, j] * w
    else:
        _add_row(ux, Mx, j, w)
        _add_row(ue, Me, j, w)
    for i in range(uF.shape[0]):
        uF[i] += MF[i, j] * w


@jit
def update_split(Pxx, PEx, PEE, mL, PFF, CFx, CFe, mF, P2, AL, AF, H2, rf, rt, iL, fpos, eF, res,
                 res_true):  # pragma: no cover - compiled
    """The second filter's sequential scalar updates on every block, in place.

    Parameters
    ----------
    Pxx, PEx, PEE, mL : ndarray
        P_LL in blocks over [x_L; e2_L] and L's mean [m_x; m_e].
    PFF, CFx, CFe, mF : ndarray
        P_FF, the cross blocks and F's mean.
    P2 : ndarray, shape (n2, n2)
        The second filter's own covariance (scalar Joseph updates).
    AL, AF : ndarray, shapes (q, n_xL + n_eL), (q, nF)
        The residual rows a on L's and F's states.
    H2 : ndarray, shape (q, n2)
        The second filter's rows; rf, rt (q,) its and the true noise variances.
    iL : ndarray of int
        e2 indices of e2_L's states (the gain on L: k[iL]).
    fpos, eF : ndarray of int
        Positions in F of e2_F's states and their e2 indices (the gain on F: K_F[fpos] = k[eF]).
    res, res_true : ndarray, shape (q,)
        Out: the filter's and the true residual variance (NaN where skipped).

    Returns
    -------
    int
        The number of scalars with h P2 h^T + r <= 0 (skipped).
    """
    nx = Pxx.shape[0]
    ne = PEE.shape[0]
    nF = PFF.shape[0]
    n2 = P2.shape[0]
    bad = 0
    uf = np.empty(n2)
    kL = np.empty(ne)
    kF = np.zeros(nF)
    ux = np.empty(nx)
    ue = np.empty(ne)
    uF = np.empty(nF)
    for q in range(AL.shape[0]):
        s = scalar_joseph(P2, H2, q, rf[q], uf)
        if not s > 0.0:
            bad += 1
            res[q] = np.nan
            res_true[q] = np.nan
            continue
        for e in range(ne):
            kL[e] = uf[iL[e]] / s
        for e in range(fpos.shape[0]):
            kF[fpos[e]] = uf[eF[e]] / s
        # u = P a^T by blocks (Pxx, PEE, PFF symmetric: their rows for their columns)
        for i in range(nx):
            ux[i] = 0.0
        for i in range(ne):
            ue[i] = 0.0
        for i in range(nF):
            uF[i] = 0.0
        alpha = rt[q]
        rm = 0.0
        for j in range(nx):  # column j of P over (x_L, e2_L, F): rows of Pxx, columns of PEx, C_Fx
            w = AL[q, j]
            if w != 0.0:
                rm += w * mL[j]
                _add_column(ux, ue, uF, Pxx, PEx, CFx, j, w, True)
        for j in range(ne):
            w = AL[q, nx + j]
            if w != 0.0:
                rm += w * mL[nx + j]
                _add_column(ux, ue, uF, PEx, PEE, CFe, j, w, False)
        for j in range(nF):
            w = AF[q, j]
            if w != 0.0:
                rm += w * mF[j]
                _add_row(ux, CFx, j, w)
                _add_row(ue, CFe, j, w)
                _add_row(uF, PFF, j, w)
        for i in range(nx):
            alpha += AL[q, i] * ux[i]
        for i in range(ne):
            alpha += AL[q, nx + i] * ue[i]
        for i in range(nF):
            alpha += AF[q, i] * uF[i]
        for i in range(ne):
            for j in range(nx):
                PEx[i, j] -= kL[i] * ux[j]
            for j in range(ne):
                PEE[i, j] -= kL[i] * ue[j] + ue[i] * kL[j] - alpha * kL[i] * kL[j]
            mL[nx + i] -= kL[i] * rm
        for i in range(nF):
            for j in range(nx):
                CFx[i, j] -= kF[i] * ux[j]
            for j in range(ne):
                CFe[i, j] -= kF[i] * ue[j] + uF[i] * kL[j] - alpha * kF[i] * kL[j]
            for j in range(nF):
                PFF[i, j] -= kF[i] * uF[j] + uF[i] * kF[j] - alpha * kF[i] * kF[j]
            mF[i] -= kF[i] * rm
        res[q] = s
        res_true[q] = alpha
    return bad


@jit
def compose_step(acc_cc, acc_cd, acc_lam, acc_qcc, acc_qcd, acc_qdd, acc_p2, first, phi_cc, phi_drv, drv, lam,
                 qcc, qcd, qdd, phi2, P2, phi2_full, q2_full):  # pragma: no cover - compiled
    """L's transition over a run of steps, one step more, in place: Phi <- Phi_b Phi, Qd <- Phi_b Qd
    Phi_b^T + Qd_b in block form (coupled rows: acc_cc (nc, nc), acc_cd (nc, nd) dense;
    diagonal states: acc_lam; the noise acc_qcc, acc_qcd, acc_qdd), Phi_2 on e2_L <- phi2 Phi_2
    (``first``: the step itself); and the second filter's own covariance P2 over the step.

    With Phi_b = [[A, B], [0, diag(l)]] and Qd = [[Qcc, Qcd], [Qcd^T, diag(qdd)]]:
    cc <- A cc, cd <- A cd + B diag(lam), lam <- l lam; T1 = A Qcc + B Qcd^T, T2 = A Qcd + B diag(qdd),
    Qcc <- T1 A^T + T2 B^T + qcc_b, Qcd <- T2 diag(l) + qcd_b, qdd <- l^2 qdd + qdd_b.
    """
    nc = phi_cc.shape[0]
    nd = lam.shape[0]
    propagate_filter(P2, phi2_full, q2_full)
    B = np.zeros((nc, nd))
    for i in range(nc):
        for a in range(drv.shape[0]):
            B[i, drv[a]] = phi_drv[i, a]
    if first:
        _copy(acc_cc, phi_cc)
        _copy(acc_cd, B)
        _copy(acc_qcc, qcc)
        _copy(acc_qcd, qcd)
        _copy(acc_p2, phi2)
        for j in range(nd):
            acc_lam[j] = lam[j]
            acc_qdd[j] = qdd[j]
        return
    T1 = np.dot(phi_cc, acc_qcc) + np.dot(B, acc_qcd.T)
    T2 = np.dot(phi_cc, acc_qcd)
    for i in range(nc):
        for j in range(nd):
            T2[i, j] += B[i, j] * acc_qdd[j]
    Q = np.dot(T1, phi_cc.T) + np.dot(T2, B.T)
    for i in range(nc):
        for j in range(i + 1):
            x = 0.5 * (Q[i, j] + Q[j, i])
            acc_qcc[i, j] = x + qcc[i, j]
            acc_qcc[j, i] = x + qcc[j, i]
        for j in range(nd):
            acc_qcd[i, j] = T2[i, j] * lam[j] + qcd[i, j]
    for j in range(nd):
        acc_qdd[j] = lam[j] * lam[j] * acc_qdd[j] + qdd[j]
    cd = np.dot(phi_cc, acc_cd)
    for i in range(nc):
        for j in range(nd):
            acc_cd[i, j] = cd[i, j] + B[i, j] * acc_lam[j]
    _copy(acc_cc, np.dot(phi_cc, acc_cc))
    for j in range(nd):
        acc_lam[j] = lam[j] * acc_lam[j]
    _copy(acc_p2, np.dot(phi2, acc_p2))
