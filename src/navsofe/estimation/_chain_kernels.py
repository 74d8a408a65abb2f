"""Compiled steps of the fast filter-chain covariance (:mod:`navsofe.estimation.chain_fast`).

The same joint state as the reference, zeta = [x; E], E = [e1; e2] (the truth and both
filters' errors: :mod:`navsofe.estimation.chain`), with the structure of its transition used
instead of a dense A_Ex rebuilt at every step. With W_x = [T1; Tx] (the noise map G_E),
W_s = [T1; S] (both sparse) and B_h = [[Phi_1, 0], [-Tr Phi_1, Phi_2]],

    A_Ex = W_x Phi_t - B_h W_s,      A_EE = [[Phi_1, 0], [Phi_2 Tr - Tr Phi_1, Phi_2]],

so that for any rows M over E and N over W_s (:func:`_apply_h`)

    A_EE M - B_h N = [Phi_1 D1;  Phi_2 (Tr M1 + M2 - N2) - Tr Phi_1 D1],   D1 = M1 - N1.

One step, Y = Phi_t Pxx (only the rows W_x needs):

    X    = A_Ex Pxx + A_EE PEx = W_x Y + h(PEx, W_s Pxx)
    V    = A_Ex PxE + A_EE PEE = W_x (PEx Phi_t^T)^T + h(PEE, W_s PxE)
    PEx+ = X Phi_t^T + W_x Qd
    PEE+ = X A_Ex^T + V A_EE^T + W_x Qd W_x^T = PEx+ W_x^T + h(V^T, W_s X^T)^T
    Pxx+ = Phi_t Pxx Phi_t^T + Qd  (Phi_t in block form: coupled rows C, diagonal states D, of
           Phi_cd only the columns ``drv`` that drive C)

and the mean alike. A scalar update with residual r = a zeta + v (true variance r_t) and the
gain K = [0; KE] (KE = [k1; -Tr k1] for the first filter, [0; k2] for the second) changes only
the E rows: u = P a^T, alpha = a u + r_t, PEx -= KE u_x^T, PEE -= KE u_E^T + u_E KE^T -
alpha KE KE^T, m_E -= KE (a m). The filters' own covariances take scalar Joseph updates.

Each function works with array operations on NumPy arrays, so that without numba
(``NAVSOFE_NO_NUMBA``) the same code runs as plain NumPy.
"""

from __future__ import annotations

import numpy as np

from navsofe._numba import jit

__all__ = ["propagate_chain", "propagate_filter", "update_chain", "update_first"]


@jit
def _add(A, B, f):  # pragma: no cover - compiled
    """A += f B (2-D, in place; loops, which compile faster than array expressions)."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            A[i, j] += f * B[i, j]


@jit
def _rows(r, c, v, M, k):  # pragma: no cover - compiled
    """W M for a sparse W (k rows) given as coordinates (r, c, v)."""
    n = M.shape[1]
    out = np.zeros((k, n))
    for a in range(r.shape[0]):
        ra, ca, va = r[a], c[a], v[a]
        for j in range(n):
            out[ra, j] += va * M[ca, j]
    return out


@jit
def _cols(r, c, v, M, k):  # pragma: no cover - compiled
    """M W^T for a sparse W (k rows) given as coordinates (r, c, v)."""
    n = M.shape[0]
    out = np.zeros((n, k))
    for a in range(r.shape[0]):
        ra, ca, va = r[a], c[a], v[a]
        for i in range(n):
            out[i, ra] += va * M[i, ca]
    return out


@jit
def _transpose(M):  # pragma: no cover - compiled
    """M^T as a new (contiguous) array."""
    out = np.empty((M.shape[1], M.shape[0]))
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            out[j, i] = M[i, j]
    return out


@jit
def _gather_cols(M, off, idx):  # pragma: no cover - compiled
    """M[:, off + idx] as a new array."""
    out = np.empty((M.shape[0], idx.shape[0]))
    for i in range(M.shape[0]):
        for a in range(idx.shape[0]):
            out[i, a] = M[i, off + idx[a]]
    return out


@jit
def _block(M, r0, r1, c0, c1):  # pragma: no cover - compiled
    """M[r0:r1, c0:c1] as a new (contiguous) array."""
    out = np.empty((r1 - r0, c1 - c0))
    for i in range(r1 - r0):
        for j in range(c1 - c0):
            out[i, j] = M[r0 + i, c0 + j]
    return out


@jit
def _right_phi(M, phi_cc, phi_drv, drv, lam):  # pragma: no cover - compiled
    """M Phi_t^T for M (k, nt)."""
    k, nt = M.shape
    nc = phi_cc.shape[0]
    out = np.empty((k, nt))
    oc = np.dot(_block(M, 0, k, 0, nc), phi_cc.T)
    if drv.shape[0] > 0:
        _add(oc, np.dot(_gather_cols(M, nc, drv), phi_drv.T), 1.0)
    for i in range(k):
        for j in range(nc):
            out[i, j] = oc[i, j]
        for j in range(nc, nt):
            out[i, j] = M[i, j] * lam[j - nc]
    return out


@jit
def _left_phi_coupled(P, phi_cc, phi_drv, drv):  # pragma: no cover - compiled
    """The coupled rows of Phi_t P: Phi_cc P[:nc] + Phi_cd[:, drv] P[nc + drv]."""
    nc = phi_cc.shape[0]
    n = P.shape[1]
    Yc = np.dot(phi_cc, _block(P, 0, nc, 0, n))
    k = drv.shape[0]
    if k > 0:
        R = np.empty((k, n))
        for a in range(k):
            for j in range(n):
                R[a, j] = P[nc + drv[a], j]
        _add(Yc, np.dot(phi_drv, R), 1.0)
    return Yc


@jit
def _phi_rows(r, c, v, Yc, P, lam, k):  # pragma: no cover - compiled
    """W (Phi_t P) from the coupled rows Yc = (Phi_t P)[:nc] and, for a diagonal state j,
    (Phi_t P)[j] = lam_j P[j]."""
    nc = Yc.shape[0]
    n = P.shape[1]
    out = np.zeros((k, n))
    for a in range(r.shape[0]):
        ra, j = r[a], c[a]
        if j < nc:
            for i in range(n):
                out[ra, i] += v[a] * Yc[j, i]
        else:
            f = v[a] * lam[j - nc]
            for i in range(n):
                out[ra, i] += f * P[j, i]
    return out


@jit
def _apply_h(M, N, phi1, phi2, Tr):  # pragma: no cover - compiled
    """A_EE M - B_h N (module docstring) for M, N (n1 + n2, k)."""
    nE, k = M.shape
    n1 = phi1.shape[0]
    D1 = np.empty((n1, k))
    for i in range(n1):
        for j in range(k):
            D1[i, j] = M[i, j] - N[i, j]
    F1 = np.dot(phi1, D1)
    D2 = np.dot(Tr, _block(M, 0, n1, 0, k))
    for i in range(nE - n1):
        for j in range(k):
            D2[i, j] += M[n1 + i, j] - N[n1 + i, j]
    G2 = np.dot(phi2, D2)
    _add(G2, np.dot(Tr, F1), -1.0)
    out = np.empty((nE, k))
    for i in range(n1):
        for j in range(k):
            out[i, j] = F1[i, j]
    for i in range(nE - n1):
        for j in range(k):
            out[n1 + i, j] = G2[i, j]
    return out


@jit
def propagate_chain(Pxx, PEx, PEE, m, phi_cc, phi_drv, drv, lam, qcc, qcd, qdd, phi1, phi2, Tr,
                    wx_r, wx_c, wx_v, ws_r, ws_c, ws_v, d1):  # pragma: no cover - compiled
    """One step of the joint covariance and mean, in place (module docstring).

    Parameters
    ----------
    Pxx, PEx, PEE : ndarray
        Truth (nt, nt), errors-truth (nE, nt) and errors (nE, nE) blocks (truth internal order).
    m : ndarray, shape (nt + nE,)
        The joint mean.
    phi_cc, phi_drv, drv, lam : ndarray
        The truth's Phi: (nc, nc), Phi_cd[:, drv] (nc, k), drv (k,) int, diag(Phi_dd) (nd,).
    qcc, qcd, qdd : ndarray
        The truth's Qd blocks (nc, nc), (nc, nd), diagonal (nd,).
    phi1, phi2, Tr : ndarray
        The filters' Phi (n1, n1), (n2, n2) (internal orders) and Tr (n2, n1).
    wx_r, wx_c, wx_v, ws_r, ws_c, ws_v : ndarray
        W_x and W_s as coordinates (row, column, value).
    d1 : ndarray, shape (n1,)
        The first filter's nominal forcing (zeros when none): e1 += d1, e2 -= Tr d1.
    """
    nc = phi_cc.shape[0]
    nt = Pxx.shape[0]
    nE = PEE.shape[0]
    n1 = phi1.shape[0]
    Yc = _left_phi_coupled(Pxx, phi_cc, phi_drv, drv)  # coupled rows of Phi_t Pxx
    X = _apply_h(PEx, _rows(ws_r, ws_c, ws_v, Pxx, nE), phi1, phi2, Tr)
    _add(X, _phi_rows(wx_r, wx_c, wx_v, Yc, Pxx, lam, nE), 1.0)
    U = _right_phi(PEx, phi_cc, phi_drv, drv, lam)  # PEx Phi_t^T
    V = _apply_h(PEE, _rows(ws_r, ws_c, ws_v, _transpose(PEx), nE), phi1, phi2, Tr)
    _add(V, _rows(wx_r, wx_c, wx_v, _transpose(U), nE), 1.0)
    # PEx+ = X Phi_t^T + W_x Qd
    Xp = _right_phi(X, phi_cc, phi_drv, drv, lam)
    for i in range(nE):
        for j in range(nt):
            PEx[i, j] = Xp[i, j]
    for a in range(wx_r.shape[0]):
        ra, j, va = wx_r[a], wx_c[a], wx_v[a]
        if j < nc:
            for i in range(nc):
                PEx[ra, i] += va * qcc[j, i]
            for i in range(nt - nc):
                PEx[ra, nc + i] += va * qcd[j, i]
        else:
            for i in range(nc):
                PEx[ra, i] += va * qcd[i, j - nc]
            PEx[ra, j] += va * qdd[j - nc]
    # PEE+ = PEx+ W_x^T + h(V^T, W_s X^T)^T
    R = _apply_h(_transpose(V), _rows(ws_r, ws_c, ws_v, _transpose(X), nE), phi1, phi2, Tr)
    N = _cols(wx_r, wx_c, wx_v, PEx, nE)
    for i in range(nE):
        for j in range(i + 1):
            x = 0.5 * (N[i, j] + R[j, i] + N[j, i] + R[i, j])
            PEE[i, j] = x
            PEE[j, i] = x
    # Pxx+ = Phi_t Pxx Phi_t^T + Qd
    Ncc = _right_phi(Yc, phi_cc, phi_drv, drv, lam)  # (nc, nt): [Phi P Phi^T]_cc and _cd
    for i in range(nc):
        for j in range(i + 1):
            x = 0.5 * (Ncc[i, j] + Ncc[j, i]) + qcc[i, j]
            Pxx[i, j] = x
            Pxx[j, i] = x
        for j in range(nc, nt):
            x = Ncc[i, j] + qcd[i, j - nc]
            Pxx[i, j] = x
            Pxx[j, i] = x
    for i in range(nc, nt):
        li = lam[i - nc]
        for j in range(nc, nt):
            Pxx[i, j] *= li * lam[j - nc]
        Pxx[i, i] += qdd[i - nc]
    # mean
    mx = np.empty((nt, 1))
    mE = np.empty((nE, 1))
    for i in range(nt):
        mx[i, 0] = m[i]
    for i in range(nE):
        mE[i, 0] = m[nt + i]
    yc = _left_phi_coupled(mx, phi_cc, phi_drv, drv)
    for i in range(nc):
        m[i] = yc[i, 0]
    for i in range(nc, nt):
        m[i] = lam[i - nc] * mx[i, 0]
    new = _apply_h(mE, _rows(ws_r, ws_c, ws_v, mx, nE), phi1, phi2, Tr)
    _add(new, _phi_rows(wx_r, wx_c, wx_v, yc, mx, lam, nE), 1.0)
    td = np.dot(Tr, d1)
    for i in range(nE):
        m[nt + i] = new[i, 0]
    for i in range(n1):
        m[nt + i] += d1[i]
    for i in range(nE - n1):
        m[nt + n1 + i] -= td[i]


@jit
def propagate_filter(P, phi, qd):  # pragma: no cover - compiled
    """A filter's own covariance over one step, in place: P+ = Phi P Phi^T + Qd (symmetrised)."""
    N = np.dot(np.dot(phi, P), phi.T)
    for i in range(P.shape[0]):
        for j in range(i + 1):
            x = 0.5 * (N[i, j] + N[j, i])
            P[i, j] = x + qd[i, j]
            P[j, i] = x + qd[j, i]


@jit
def update_chain(Pxx, PEx, PEE, m, Pf, off, A, Hf, rf, rt, res, res_true):  # pragma: no cover
    """Sequential scalar updates of one filter and of the joint covariance, in place.

    Parameters
    ----------
    Pxx, PEx, PEE, m : ndarray
        The joint covariance blocks and mean (:func:`propagate_chain`).
    Pf : ndarray, shape (nf, nf)
        The updating filter's own covariance (internal order): scalar Joseph updates,
        P+ = P - k u^T - u k^T + s k k^T with u = P h^T, s = h u + r, k = u / s.
    off : int
        Where the filter's error starts within E (KE = k there, zero elsewhere: the second
        filter, ``off = n1``).
    A : ndarray, shape (q, nt + nE)
        Residual rows a over zeta (truth internal order, then E).
    Hf : ndarray, shape (q, nf)
        The filter's own rows.
    rf, rt : ndarray, shape (q,)
        The filter's and the true noise variances (whitened scalars).
    res, res_true : ndarray, shape (q,)
        Out: the filter's residual variance s and the true one alpha (NaN where s <= 0: no update).

    Returns
    -------
    int
        The number of scalars with s <= 0 (skipped).
    """
    nt = Pxx.shape[0]
    nE = PEE.shape[0]
    nf = Pf.shape[0]
    bad = 0
    uf = np.empty(nf)
    for q in range(A.shape[0]):
        s = rf[q]
        for i in range(nf):
            x = 0.0
            for j in range(nf):
                x += Pf[i, j] * Hf[q, j]
            uf[i] = x
            s += Hf[q, i] * x
        if not s > 0.0:
            bad += 1
            res[q] = np.nan
            res_true[q] = np.nan
            continue
        # Joseph form with the optimal gain k = uf / s: P - k uf^T - uf k^T + s k k^T
        for i in range(nf):
            ki = uf[i] / s
            for j in range(i + 1):
                kj = uf[j] / s
                x = Pf[i, j] - ki * uf[j] - uf[i] * kj + s * ki * kj
                Pf[i, j] = x
                Pf[j, i] = x
        # u = P a^T over the joint state
        UxT, UE_T = _joint_times_rows(Pxx, PEx, PEE, A[q:q + 1])
        ux = UxT[0]
        uE = UE_T[0]
        alpha = rt[q]
        for i in range(nt):
            alpha += A[q, i] * ux[i]
        for i in range(nE):
            alpha += A[q, nt + i] * uE[i]
        r_mean = 0.0
        for i in range(nt + nE):
            r_mean += A[q, i] * m[i]
        # KE = k at off: only those rows of PEx, rows and columns of PEE
        for a in range(nf):
            ka = uf[a] / s
            ia = off + a
            for j in range(nt):
                PEx[ia, j] -= ka * ux[j]
            m[nt + ia] -= ka * r_mean
        for a in range(nf):
            ka = uf[a] / s
            ia = off + a
            for j in range(nE):
                PEE[ia, j] -= ka * uE[j]
                PEE[j, ia] -= ka * uE[j]
            for b in range(nf):
                PEE[ia, off + b] += alpha * ka * uf[b] / s
        res[q] = s
        res_true[q] = alpha
    return bad


@jit
def _joint_times_rows(Pxx, PEx, PEE, A):  # pragma: no cover - compiled
    """(P a^T)^T for the rows a of A over the joint state (sparse a): its x part (q, nt) and its
    E part (q, nE)."""
    q = A.shape[0]
    nt = Pxx.shape[0]
    nE = PEE.shape[0]
    ux = np.zeros((q, nt))
    uE = np.zeros((q, nE))
    for r in range(q):
        for j in range(nt):
            aj = A[r, j]
            if aj != 0.0:  # Pxx and PEE symmetric: their rows, contiguous, for their columns
                for i in range(nt):
                    ux[r, i] += Pxx[j, i] * aj
                for i in range(nE):
                    uE[r, i] += PEx[i, j] * aj
        for j in range(nE):
            aj = A[r, nt + j]
            if aj != 0.0:
                for i in range(nt):
                    ux[r, i] += PEx[j, i] * aj
                for i in range(nE):
                    uE[r, i] += PEE[j, i] * aj
    return ux, uE


@jit
def _cholesky(S, L):  # pragma: no cover - compiled
    """Lower Cholesky factor of S into L; False when S is not positive definite."""
    m = S.shape[0]
    for i in range(m):
        for j in range(m):
            L[i, j] = 0.0
    for j in range(m):
        v = S[j, j]
        for k in range(j):
            v -= L[j, k] * L[j, k]
        if not v > 0.0:
            return False
        L[j, j] = np.sqrt(v)
        for i in range(j + 1, m):
            w = S[i, j]
            for k in range(j):
                w -= L[i, k] * L[j, k]
            L[i, j] = w / L[j, j]
    return True


@jit
def update_first(Pxx, PEx, PEE, m, P1, Tr, A, H, rf, rt):  # pragma: no cover - compiled
    """The first filter's vector update (diagonal R = diag(rf)) and the joint one, in place.

    The gain K = P1 H^T S^-1 (S = H P1 H^T + R, by its Cholesky factor), Joseph form
    P1+ = (I - K H) P1 (I - K H)^T + K R K^T; KE = [K; -Tr K], U = P a^T, S_t = a U + diag(rt),
    PEx -= KE U_x^T, PEE -= KE U_E^T + U_E KE^T - KE S_t KE^T, m_E -= KE (a m). Returns 1 when
    S is not positive definite (nothing updated), else 0.
    """
    q = H.shape[0]
    n1 = P1.shape[0]
    nt = Pxx.shape[0]
    nE = PEE.shape[0]
    HP = np.dot(H, P1)
    S = np.dot(HP, H.T)
    for i in range(q):
        S[i, i] += rf[i]
    L = np.empty((q, q))
    if not _cholesky(S, L):
        return 1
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
    K = _transpose(Y)  # (n1, q)
    IKH = np.dot(K, H)
    for i in range(n1):
        for j in range(n1):
            IKH[i, j] = -IKH[i, j]
        IKH[i, i] += 1.0
    KR = np.empty((n1, q))
    for i in range(n1):
        for j in range(q):
            KR[i, j] = K[i, j] * rf[j]
    Pn = np.dot(np.dot(IKH, P1), IKH.T)
    _add(Pn, np.dot(KR, Y), 1.0)
    for i in range(n1):
        for j in range(i + 1):
            x = 0.5 * (Pn[i, j] + Pn[j, i])
            P1[i, j] = x
            P1[j, i] = x
    KE = np.empty((nE, q))
    TK = np.dot(Tr, K)
    for j in range(q):
        for i in range(n1):
            KE[i, j] = K[i, j]
        for i in range(nE - n1):
            KE[n1 + i, j] = -TK[i, j]
    UxT, UE_T = _joint_times_rows(Pxx, PEx, PEE, A)  # (P a^T)^T: x and E parts, (q, nt), (q, nE)
    St = np.empty((q, q))
    for i in range(q):
        for j in range(q):
            x = 0.0
            for p in range(nt):
                x += A[i, p] * UxT[j, p]
            for p in range(nE):
                x += A[i, nt + p] * UE_T[j, p]
            St[i, j] = x
        St[i, i] += rt[i]
    _add(PEx, np.dot(KE, UxT), -1.0)
    KU = np.dot(KE, UE_T)
    KS = np.dot(np.dot(KE, St), _transpose(KE))
    for i in range(nE):
        for j in range(i + 1):
            x = PEE[i, j] - 0.5 * (KU[i, j] + KU[j, i] + KU[j, i] + KU[i, j]) + 0.5 * (KS[i, j] + KS[j, i])
            PEE[i, j] = x
            PEE[j, i] = x
    r = np.zeros(q)
    for i in range(q):
        for j in range(nt + nE):
            r[i] += A[i, j] * m[j]
    for i in range(nE):
        x = 0.0
        for j in range(q):
            x += KE[i, j] * r[j]
        m[nt + i] -= x
    return 0
