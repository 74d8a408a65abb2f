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
from navsofe.estimation._chain_kernels import phi_right_t  # compiled, or its NumPy form

__all__ = ["receiver_window", "right_cross", "update_split"]


@jit
def _sym_add(P, N, Q):  # pragma: no cover - compiled
    """P <- 0.5 (N + N^T) + Q (Q symmetric; P may be N's storage only through a copy)."""
    for i in range(P.shape[0]):
        for j in range(i + 1):
            x = 0.5 * (N[i, j] + N[j, i])
            P[i, j] = x + Q[i, j]
            P[j, i] = x + Q[j, i]


@jit
def _vector_gain(P1, H, rf):  # pragma: no cover - compiled
    """The first filter's vector update of its own covariance, in place (as
    :func:`~navsofe.estimation._chain_kernels.update_first`): K = P1 H^T S^-1 from the Cholesky
    factor of S = H P1 H^T + diag(rf), Joseph form. Returns K (n1, q), or an empty (n1, 0)
    array when S is not positive definite (nothing updated)."""
    q = H.shape[0]
    n1 = P1.shape[0]
    HP = np.dot(H, P1)
    S = np.dot(HP, H.T)
    for i in range(q):
        S[i, i] += rf[i]
    L = np.zeros((q, q))
    for j in range(q):  # Cholesky
        v = S[j, j]
        for k in range(j):
            v -= L[j, k] * L[j, k]
        if not v > 0.0:
            return np.empty((n1, 0))
        L[j, j] = np.sqrt(v)
        for i in range(j + 1, q):
            w = S[i, j]
            for k in range(j):
                w -= L[i, k] * L[j, k]
            L[i, j] = w / L[j, j]
    Y = np.empty((q, n1))  # L^-1 H P1, then L^-T of it: K^T
    for i in range(q):
        for j in range(n1):
            x = HP[i, j]
            for k in range(i):
                x -= L[i, k] * Y[k, j]
            Y[i, j] = x / L[i, i]
    for i in range(q - 1, -1, -1):
        for j in range(n1):
            x = Y[i, j]
            for k in range(i + 1, q):
                x -= L[k, i] * Y[k, j]
            Y[i, j] = x / L[i, i]
    K = np.ascontiguousarray(Y.T)
    IKH = -np.dot(K, H)
    for i in range(n1):
        IKH[i, i] += 1.0
    KR = np.empty((n1, q))
    for i in range(n1):
        for j in range(q):
            KR[i, j] = K[i, j] * rf[j]
    Pn = np.dot(np.dot(IKH, P1), IKH.T) + np.dot(KR, Y)
    for i in range(n1):
        for j in range(i + 1):
            x = 0.5 * (Pn[i, j] + Pn[j, i])
            P1[i, j] = x
            P1[j, i] = x
    return K


@jit
def receiver_window(PFF, CFx, CFe, mF, P1, ops, AF, QF, dF, phi1, q1, rA, rH, rrf, rrt, GK):  # pragma: no cover
    """The receiver group's steps and first-filter updates of one window, in place.

    Parameters
    ----------
    PFF, CFx, CFe, mF : ndarray
        P_FF (nF, nF), the cross blocks C_Fx (nF, n_xL), C_Fe (nF, n_eL) and the mean of F.
    P1 : ndarray, shape (n1, n1)
        The first filter's own covariance.
    ops : ndarray of int, shape (N, 3)
        (0, j, f): a step with the tables j (A_F = AF[j], Qd_F = QF[j], the first filter's
        phi1[j], q1[j]) and the mean forcing dF[f]; (1, r0, r1): the first filter's vector
        update with the rows r0:r1 of rA (over F), rH (its own), rrf, rrt (filter and true
        noise variances).
    GK : ndarray, shape (nF, n1)
        The gain's map onto F: K_F = GK K (K the first filter's gain).

    Returns
    -------
    int
        The number of vector updates with H P1 H^T + R not positive definite (skipped).
    """
    bad = 0
    for o in range(ops.shape[0]):
        if ops[o, 0] == 0:
            j, f = ops[o, 1], ops[o, 2]
            A = AF[j]
            _sym_add(PFF, np.dot(np.dot(A, PFF), A.T), QF[j])
            CFx[:, :] = np.dot(A, CFx)
            CFe[:, :] = np.dot(A, CFe)
            m = np.dot(A, mF)
            for i in range(mF.shape[0]):
                mF[i] = m[i] + dF[f, i]
            _sym_add(P1, np.dot(np.dot(phi1[j], P1), phi1[j].T), q1[j])
            continue
        r0, r1 = ops[o, 1], ops[o, 2]
        a = np.ascontiguousarray(rA[r0:r1])
        K = _vector_gain(P1, np.ascontiguousarray(rH[r0:r1]), rrf[r0:r1])
        if K.shape[1] == 0:
            bad += 1
            continue
        KE = np.dot(GK, K)  # (nF, q)
        UF = np.dot(PFF, a.T)  # P_FF a^T
        St = np.dot(a, UF)
        for i in range(r1 - r0):
            St[i, i] += rrt[r0 + i]
        CFx -= np.dot(KE, np.dot(a, CFx))
        CFe -= np.dot(KE, np.dot(a, CFe))
        KU = np.dot(KE, UF.T)
        KS = np.dot(np.dot(KE, St), KE.T)
        for i in range(PFF.shape[0]):
            for j in range(i + 1):
                x = PFF[i, j] - (KU[i, j] + KU[j, i]) + 0.5 * (KS[i, j] + KS[j, i])
                PFF[i, j] = x
                PFF[j, i] = x
        mF -= np.dot(KE, np.dot(a, mF))
    return bad


@jit
def _sparse_right_t(X, ptr, col, val):  # pragma: no cover - compiled
    """X W^T (k, nr) for W (nr, n) in sparse rows."""
    out = np.zeros((X.shape[0], ptr.shape[0] - 1))
    for i in range(ptr.shape[0] - 1):
        for p in range(ptr[i], ptr[i + 1]):
            c, w = col[p], val[p]
            for r in range(X.shape[0]):
                out[r, i] += w * X[r, c]
    return out


@jit
def right_cross(CFx, CFe, phi_cc, phi_drv, drv, lam, phi2, wx_ptr, wx_col, wx_val, ws_ptr, ws_col,
                ws_val):  # pragma: no cover - compiled
    """The cross block P_FL over one step of L, in place: P_FL <- P_FL A_L^T with
    A_L = [[Phi_t, 0], [W_x Phi_t - Phi_2 W_s, Phi_2]] (L's truth transition in block form,
    the second filter's Phi_2 on e2_L, W_x = Tx, W_s = S on those rows):

        C_Fx+ = C_Fx Phi_t^T,     C_Fe+ = C_Fx+ W_x^T + (C_Fe - C_Fx W_s^T) Phi_2^T.
    """
    Y = np.empty_like(CFx)
    phi_right_t(CFx, phi_cc, phi_drv, drv, lam, Y)
    D = CFe - _sparse_right_t(CFx, ws_ptr, ws_col, ws_val)
    CFe[:, :] = _sparse_right_t(Y, wx_ptr, wx_col, wx_val) + np.dot(D, phi2.T)
    CFx[:, :] = Y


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
    for q in range(AL.shape[0]):
        s = rf[q]
        for i in range(n2):
            x = 0.0
            for j in range(n2):
                x += P2[i, j] * H2[q, j]
            uf[i] = x
            s += H2[q, i] * x
        if not s > 0.0:
            bad += 1
            res[q] = np.nan
            res_true[q] = np.nan
            continue
        for i in range(n2):
            ki = uf[i] / s
            for j in range(i + 1):
                kj = uf[j] / s
                x = P2[i, j] - ki * uf[j] - uf[i] * kj + s * ki * kj
                P2[i, j] = x
                P2[j, i] = x
        for e in range(ne):
            kL[e] = uf[iL[e]] / s
        for e in range(fpos.shape[0]):
            kF[fpos[e]] = uf[eF[e]] / s
        ax = AL[q, :nx]
        ae = AL[q, nx:]
        af = AF[q]
        ux = np.dot(Pxx, ax) + np.dot(ae, PEx) + np.dot(af, CFx)
        ue = np.dot(PEx, ax) + np.dot(PEE, ae) + np.dot(af, CFe)
        uF = np.dot(CFx, ax) + np.dot(CFe, ae) + np.dot(PFF, af)
        alpha = rt[q] + np.dot(ax, ux) + np.dot(ae, ue) + np.dot(af, uF)
        rm = np.dot(ax, mL[:nx]) + np.dot(ae, mL[nx:]) + np.dot(af, mF)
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
