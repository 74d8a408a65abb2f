"""Compiled steps of the fast filter-chain covariance (:mod:`navsofe.estimation.chain_fast`).

The same joint state as the reference, zeta = [x; E], E = [e1; e2] (the truth and both
filters' errors: :mod:`navsofe.estimation.chain`), with the structure of its transition used
instead of a dense A_Ex rebuilt at every step. With W_x = [T1; Tx] (the noise map G_E),
W_s = [T1; S] (both sparse) and B_h = [[Phi_1, 0], [-Tr Phi_1, Phi_2]],

    A_Ex = W_x Phi_t - B_h W_s,      A_EE = [[Phi_1, 0], [Phi_2 Tr - Tr Phi_1, Phi_2]],

so that for any rows M over E and N over W_s (:func:`_h_into`)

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

The products with Phi_t in block form are loops over its coupled rows (their nonzero columns:
the coupled and driving states, :func:`_coupled_t`) that skip the operand's exact zeros, which a
cascade has in whole blocks (Cov(x_ins, x_gps) = 0, Cov(e1, x_ins) = 0, the truth's
uncorrelated Markov and constant states: docs/architectures.md §3: the same sums, bit for
bit); the filters' Phi_1 and Phi_2's coupled rows multiply by ``np.dot``, as before (loops would
round differently, which the receiver's cancelling clock-bias prior amplifies); the truth's own
sandwich is the mismatched filter's (:mod:`navsofe.estimation._joint_kernels`:
``sandwich_from_rows``). The first filter's update works on the rows of E its gain reaches. Without numba (``NAVSOFE_NO_NUMBA``) the block-form
primitives have NumPy forms here and this module's functions run as plain Python/NumPy (slow,
the same numbers: CI's no-numba leg runs them on a small chain).
"""

from __future__ import annotations

import numpy as np

from navsofe._numba import HAVE_NUMBA, jit

if HAVE_NUMBA:  # the block-form primitives of the mismatched filter's joint covariance
    from navsofe.estimation._joint_kernels import phi_right_t, sandwich_from_rows
else:  # pragma: no cover - the same products in NumPy (NAVSOFE_NO_NUMBA)

    def phi_right_t(X, phi_cc, phi_drv, drv, lam, out):
        """out = X Phi^T."""
        nc = phi_cc.shape[0]
        out[:, :nc] = X[:, :nc] @ phi_cc.T + X[:, nc + drv] @ phi_drv.T
        out[:, nc:] = X[:, nc:] * lam

    def sandwich_from_rows(P, R, phi_cc, phi_drv, drv, lam, qcc, qcd, qdd, noise):
        """P <- Phi P Phi^T + Qd (block form), in place, given R = Phi_c P (the coupled rows of Phi P)."""
        nc = phi_cc.shape[0]
        cc = R[:, :nc] @ phi_cc.T + R[:, nc + drv] @ phi_drv.T
        cd = R[:, nc:] * lam + (qcd if noise else 0.0)
        P[:nc, :nc] = 0.5 * (cc + cc.T) + (qcc if noise else 0.0)
        P[:nc, nc:] = cd
        P[nc:, :nc] = cd.T
        P[nc:, nc:] *= np.outer(lam, lam)
        if noise:
            P[nc:, nc:] += np.diag(qdd)


@jit
def map_left(ptr, col, val, X, out):  # pragma: no cover - compiled
    """out = M X for M (nr, n) in sparse rows (row i: col/val[ptr[i]:ptr[i + 1]]) and X (n, k)."""
    k = X.shape[1]
    for i in range(ptr.shape[0] - 1):
        for j in range(k):
            out[i, j] = 0.0
        for p in range(ptr[i], ptr[i + 1]):
            c, w = col[p], val[p]
            for j in range(k):
                out[i, j] += w * X[c, j]


@jit
def _add(A, B, f):  # pragma: no cover - compiled
    """A += f B (2-D, in place; loops, which compile faster than array expressions)."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            A[i, j] += f * B[i, j]


@jit
def _transpose(M):  # pragma: no cover - compiled
    """M^T as a new (contiguous) array."""
    out = np.empty((M.shape[1], M.shape[0]))
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            out[j, i] = M[i, j]
    return out


@jit
def _any_nonzero(M):  # pragma: no cover - compiled
    """Whether M (2-D) has a nonzero entry."""
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            if M[i, j] != 0.0:
                return True
    return False


@jit
def _coupled_t(phi_cc, phi_drv, drv):  # pragma: no cover - compiled
    """(PT, idx): row p of PT (nc + m, nc) is column idx[p] of Phi_c = [Phi_cc, Phi_cd] (the
    coupled and the driving columns of the truth's coupled rows)."""
    nc = phi_cc.shape[0]
    m = drv.shape[0] if nc > 0 else 0
    PT = np.empty((nc + m, nc))
    idx = np.empty(nc + m, dtype=np.int64)
    for p in range(nc):
        idx[p] = p
        for i in range(nc):
            PT[p, i] = phi_cc[i, p]
    for a in range(m):
        idx[nc + a] = nc + drv[a]
        for i in range(nc):
            PT[nc + a, i] = phi_drv[i, a]
    return PT, idx


@jit
def _coupled_right(X, PT, idx, out):  # pragma: no cover - compiled
    """out (r, nc) = X Phi_c^T for X (r, n): the coupled columns of X Phi^T, each entry the sum
    over idx in order with X's zero entries skipped (a skipped term adds 0: the receiver's
    error rows on the INS states, the truth's uncorrelated Markov states), the nonzeros of a
    row listed first without branches."""
    nc = PT.shape[1]
    n_in = idx.shape[0]
    acc = np.empty(nc)
    live = np.empty(n_in, dtype=np.int64)
    for r in range(X.shape[0]):
        c = 0
        for p in range(n_in):
            live[c] = p
            c += X[r, idx[p]] != 0.0
        for i in range(nc):
            acc[i] = 0.0
        for e in range(c):
            p = live[e]
            x = X[r, idx[p]]
            for i in range(nc):
                acc[i] += PT[p, i] * x
        for i in range(nc):
            out[r, i] = acc[i]


@jit
def _coupled_right_t(X, PT, idx, outT):  # pragma: no cover - compiled
    """outT (nc, r) = (X Phi_c^T)^T for X (r, n) with few rows (the errors' blocks): row-axpy
    over the gathered coupled and driving columns of X, the zeros of Phi skipped (each entry
    the same sum in the same order as :func:`_coupled_right`)."""
    nc = PT.shape[1]
    r = X.shape[0]
    n_in = idx.shape[0]
    Xt = np.empty((n_in, r))
    for a in range(r):
        for p in range(n_in):
            Xt[p, a] = X[a, idx[p]]
    for i in range(nc):
        for a in range(r):
            outT[i, a] = 0.0
        for p in range(n_in):
            w = PT[p, i]
            if w != 0.0:
                for a in range(r):
                    outT[i, a] += w * Xt[p, a]


@jit
def _map_cols(ptr, col, val, X, out):  # pragma: no cover - compiled
    """out (nr, r) = M X^T for M in sparse rows and X (r, n): out[i, a] = sum_p val X[a, col]."""
    for i in range(ptr.shape[0] - 1):
        for a in range(X.shape[0]):
            x = 0.0
            for p in range(ptr[i], ptr[i + 1]):
                x += val[p] * X[a, col[p]]
            out[i, a] = x


@jit
def _h_into(M, N, phi1, phi2, phi2c, Tr, linked, out):  # pragma: no cover - compiled
    """out = A_EE M - B_h N (module docstring) for M, N (n1 + n2, k): D1 = M1 - N1,
    out1 = Phi_1 D1, D2 = Tr M1 + M2 - N2, out2 = Phi_2 D2 - Tr out1 (the Tr terms only when
    ``linked``: the second filter estimates the first filter's outputs); Phi_2's coupled rows
    ``phi2c`` (:func:`_coupled_rows`) by np.dot, its decoupled rows as scalings."""
    nE, k = M.shape
    n1 = phi1.shape[0]
    n2 = nE - n1
    D1 = np.empty((n1, k))
    for i in range(n1):
        for j in range(k):
            D1[i, j] = M[i, j] - N[i, j]
    F1 = np.dot(phi1, D1)
    D2 = np.dot(Tr, _rows(M, 0, n1)) if linked else np.zeros((n2, k))
    for i in range(n2):
        for j in range(k):
            D2[i, j] += M[n1 + i, j] - N[n1 + i, j]
    c = phi2c.shape[0]
    if c > 0:
        G = np.dot(phi2c, D2)
        for i in range(c):
            for j in range(k):
                out[n1 + i, j] = G[i, j]
    for i in range(c, n2):
        f = phi2[i, i]
        for j in range(k):
            out[n1 + i, j] = f * D2[i, j]
    if linked:
        TF = np.dot(Tr, F1)
        for i in range(n2):
            for j in range(k):
                out[n1 + i, j] += -1.0 * TF[i, j]
    for i in range(n1):
        for j in range(k):
            out[i, j] = F1[i, j]


@jit
def _rows(M, r0, r1):  # pragma: no cover - compiled
    """M[r0:r1] as a new (contiguous) array."""
    out = np.empty((r1 - r0, M.shape[1]))
    for i in range(r1 - r0):
        for j in range(M.shape[1]):
            out[i, j] = M[r0 + i, j]
    return out


@jit
def _coupled_rows(phi):  # pragma: no cover - compiled
    """c such that rows c: of phi hold only their diagonal entry (a filter's decoupled Markov
    states, last in its internal order)."""
    n = phi.shape[0]
    c = n
    while c > 0:
        i = c - 1
        for j in range(n):
            if j != i and phi[i, j] != 0.0:
                return c
        c -= 1
    return c


@jit
def _add_map_of_phi(ptr, col, val, Yc, Pxx, lam, out, by_column):  # pragma: no cover - compiled
    """out += W_x (Phi_t Pxx) from its coupled rows Yc and the scaled rows lam_d Pxx[d] (the
    decoupled rows of Phi_t Pxx, not formed); ``by_column``: of Phi_t Pxx^T (Pxx's columns:
    W_x (PEx Phi_t^T)^T for Pxx = PEx, Yc its coupled columns as rows)."""
    nc = Yc.shape[0]
    k = Pxx.shape[0] if by_column else Pxx.shape[1]
    for i in range(ptr.shape[0] - 1):
        for p in range(ptr[i], ptr[i + 1]):
            c, w = col[p], val[p]
            if c < nc:
                for j in range(k):
                    out[i, j] += w * Yc[c, j]
            else:
                f = lam[c - nc]
                if by_column:
                    for j in range(k):
                        out[i, j] += w * (Pxx[j, c] * f)
                else:
                    for j in range(k):
                        out[i, j] += w * (f * Pxx[c, j])


@jit
def _times_phi_t(X, PT, idx, lam, out):  # pragma: no cover - compiled
    """out = X Phi_t^T for X (r, n) (out distinct from X): the coupled columns by
    :func:`_coupled_right_t`, the others scaled."""
    nc = PT.shape[1]
    r, n = X.shape
    UcT = np.empty((nc, r))
    _coupled_right_t(X, PT, idx, UcT)
    for a in range(r):
        for i in range(nc):
            out[a, i] = UcT[i, a]
        for j in range(n - nc):
            out[a, nc + j] = X[a, nc + j] * lam[j]


@jit
def _add_map_noise_rows(ptr, col, val, qcc, qcd, qdd, out):  # pragma: no cover - compiled
    """out (nr, n) += W_x Qd for Qd in block form (qcc, qcd, diag qdd) and W_x in sparse rows."""
    nc = qcc.shape[0]
    nd = qdd.shape[0]
    for i in range(ptr.shape[0] - 1):
        for p in range(ptr[i], ptr[i + 1]):
            j, w = col[p], val[p]
            if j < nc:
                for a in range(nc):
                    out[i, a] += w * qcc[j, a]
                for b in range(nd):
                    out[i, nc + b] += w * qcd[j, b]
            else:
                for a in range(nc):
                    out[i, a] += w * qcd[a, j - nc]
                out[i, j] += w * qdd[j - nc]


@jit
def propagate_chain(Pxx, PEx, PEE, m, phi_cc, phi_drv, drv, lam, qcc, qcd, qdd, phi1, phi2, Tr,
                    wx_ptr, wx_col, wx_val, ws_ptr, ws_col, ws_val, d1):  # pragma: no cover - compiled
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
    wx_ptr, wx_col, wx_val, ws_ptr, ws_col, ws_val : ndarray
        W_x and W_s in sparse rows (row i: columns and values ``[ptr[i]:ptr[i + 1]]``).
    d1 : ndarray, shape (n1,)
        The first filter's nominal forcing (zeros when none): e1 += d1, e2 -= Tr d1.

    Notes
    -----
    Every product is a loop on the nonzero structure: the truth's coupled rows
    (:func:`_coupled_left`, :func:`_coupled_right`: only Phi_c's columns, the zeros of the
    operand skipped, so that the exact zeros of the cascade's blocks, Cov(x_ins, x_gps) and
    Cov(e1, x_ins), cost nothing), the maps' entries, and Phi_1, Phi_2's nonzeros.
    """
    nt = Pxx.shape[0]
    nE = PEE.shape[0]
    n1 = phi1.shape[0]
    nc = phi_cc.shape[0]
    linked = _any_nonzero(Tr)
    phi2c = _rows(phi2, 0, _coupled_rows(phi2))  # Phi_2's coupled rows
    PT, idx = _coupled_t(phi_cc, phi_drv, drv)
    YcT = np.empty((nt, nc))  # (Phi_c Pxx)^T = Pxx Phi_c^T (Pxx symmetric), Pxx's zeros skipped
    _coupled_right(Pxx, PT, idx, YcT)
    Yc = _transpose(YcT)  # the coupled rows of Phi_t Pxx
    Wk = np.empty((nE, nt))  # W_s Pxx, then W_s (the maps' products)
    X = np.empty((nE, nt))
    # X = W_x (Phi_t Pxx) + h(PEx, W_s Pxx)
    map_left(ws_ptr, ws_col, ws_val, Pxx, Wk)
    _h_into(PEx, Wk, phi1, phi2, phi2c, Tr, linked, X)
    _add_map_of_phi(wx_ptr, wx_col, wx_val, Yc, Pxx, lam, X, False)
    # V = W_x (PEx Phi_t^T)^T + h(PEE, W_s PEx^T): only the columns of PEx Phi_t^T that W_x reads
    UcT = np.empty((nc, nE))
    _coupled_right_t(PEx, PT, idx, UcT)
    Ws = np.empty((nE, nE))
    _map_cols(ws_ptr, ws_col, ws_val, PEx, Ws)
    V = np.empty((nE, nE))
    _h_into(PEE, Ws, phi1, phi2, phi2c, Tr, linked, V)
    _add_map_of_phi(wx_ptr, wx_col, wx_val, UcT, PEx, lam, V, True)
    # PEx+ = X Phi_t^T + W_x Qd
    _times_phi_t(X, PT, idx, lam, PEx)
    _add_map_noise_rows(wx_ptr, wx_col, wx_val, qcc, qcd, qdd, PEx)
    # PEE+ = PEx+ W_x^T + h(V^T, W_s X^T)^T
    VT = _transpose(V)
    _map_cols(ws_ptr, ws_col, ws_val, X, Ws)
    R = np.empty((nE, nE))
    _h_into(VT, Ws, phi1, phi2, phi2c, Tr, linked, R)
    N = np.empty((nE, nE))
    _map_cols(wx_ptr, wx_col, wx_val, PEx, N)  # (PEx+ W_x^T)^T
    for i in range(nE):
        for j in range(i + 1):
            x = 0.5 * (N[j, i] + R[j, i] + N[i, j] + R[i, j])
            PEE[i, j] = x
            PEE[j, i] = x
    # Pxx+ = Phi_t Pxx Phi_t^T + Qd from the coupled rows Yc
    sandwich_from_rows(Pxx, Yc, phi_cc, phi_drv, drv, lam, qcc, qcd, qdd, True)
    # mean: the same maps on one column
    mx = np.empty((nt, 1))
    mE = np.empty((nE, 1))
    for i in range(nt):
        mx[i, 0] = m[i]
    for i in range(nE):
        mE[i, 0] = m[nt + i]
    yc = np.empty((1, nc))
    _coupled_right(_transpose(mx), PT, idx, yc)  # Phi_c m_x, as a row
    yc = _transpose(yc)
    w1 = np.empty((nE, 1))
    map_left(ws_ptr, ws_col, ws_val, mx, w1)
    new = np.empty((nE, 1))
    _h_into(mE, w1, phi1, phi2, phi2c, Tr, linked, new)
    _add_map_of_phi(wx_ptr, wx_col, wx_val, yc, mx, lam, new, False)
    for i in range(nc):
        m[i] = yc[i, 0]
    for i in range(nt - nc):
        m[nc + i] = lam[i] * mx[nc + i, 0]
    for i in range(nE):
        m[nt + i] = new[i, 0]
    for i in range(n1):
        m[nt + i] += d1[i]
    if linked:
        for i in range(nE - n1):
            x = 0.0
            for p in range(n1):
                x += Tr[i, p] * d1[p]
            m[nt + n1 + i] -= x


@jit
def sym_add(P, N, Q):  # pragma: no cover - compiled
    """P <- 0.5 (N + N^T) + Q (Q symmetric; N not P's storage)."""
    for i in range(P.shape[0]):
        for j in range(i + 1):
            x = 0.5 * (N[i, j] + N[j, i])
            P[i, j] = x + Q[i, j]
            P[j, i] = x + Q[j, i]


@jit
def propagate_filter(P, phi, qd):  # pragma: no cover - compiled
    """A filter's own covariance over one step, in place: P+ = Phi P Phi^T + Qd (symmetrised)."""
    sym_add(P, np.dot(np.dot(phi, P), phi.T), qd)


@jit
def scalar_joseph(Pf, Hf, q, r, uf):  # pragma: no cover - compiled
    """A filter's scalar Joseph update with row q of Hf and noise variance r, in place:
    uf = P h^T, s = h uf + r and, when s > 0, P <- P - k uf^T - uf k^T + s k k^T (k = uf / s,
    the optimal gain). Returns s (no update when s <= 0)."""
    nf = Pf.shape[0]
    s = r
    for i in range(nf):
        x = 0.0
        for j in range(nf):
            x += Pf[i, j] * Hf[q, j]
        uf[i] = x
        s += Hf[q, i] * x
    if not s > 0.0:
        return s
    for i in range(nf):
        ki = uf[i] / s
        for j in range(i + 1):
            kj = uf[j] / s
            x = Pf[i, j] - ki * uf[j] - uf[i] * kj + s * ki * kj
            Pf[i, j] = x
            Pf[j, i] = x
    return s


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
        s = scalar_joseph(Pf, Hf, q, rf[q], uf)
        if not s > 0.0:
            bad += 1
            res[q] = np.nan
            res_true[q] = np.nan
            continue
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
def first_gain(P1, H, rf):  # pragma: no cover - compiled
    """The first filter's vector update of its own covariance, in place: K = P1 H^T S^-1 from the
    Cholesky factor of S = H P1 H^T + diag(rf), Joseph form P1+ = (I - K H) P1 (I - K H)^T + K R K^T.
    Returns K (n1, q), or an empty (n1, 0) array when S is not positive definite (nothing updated)."""
    q = H.shape[0]
    n1 = P1.shape[0]
    HP = np.dot(H, P1)
    S = np.dot(HP, H.T)
    for i in range(q):
        S[i, i] += rf[i]
    L = np.empty((q, q))
    if not _cholesky(S, L):
        return np.empty((n1, 0))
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
    return K


@jit
def update_first(Pxx, PEx, PEE, m, P1, Tr, A, H, rf, rt):  # pragma: no cover - compiled
    """The first filter's vector update (diagonal R = diag(rf)) and the joint one, in place.

    The gain K = P1 H^T S^-1 (S = H P1 H^T + R, by its Cholesky factor), Joseph form
    P1+ = (I - K H) P1 (I - K H)^T + K R K^T; KE = [K; -Tr K], U = P a^T, S_t = a U + diag(rt),
    PEx -= KE U_x^T, PEE -= KE U_E^T + U_E KE^T - KE S_t KE^T, m_E -= KE (a m). Only the rows
    of E that KE reaches (the first filter's, and the second filter's that Tr links to it)
    change, and those rows and columns of PEE. Returns 1 when S is not positive definite
    (nothing updated), else 0.
    """
    q = H.shape[0]
    n1 = P1.shape[0]
    nt = Pxx.shape[0]
    nE = PEE.shape[0]
    K = first_gain(P1, H, rf)
    if K.shape[1] == 0:
        return 1
    rows = np.empty(nE, dtype=np.int64)  # the rows of KE that may be nonzero, and their places
    pos = np.full(nE, -1, dtype=np.int64)
    nl = 0
    for i in range(nE):
        reach = i < n1
        if not reach:
            for p in range(n1):
                if Tr[i - n1, p] != 0.0:
                    reach = True
                    break
        if reach:
            rows[nl] = i
            pos[i] = nl
            nl += 1
    KE = np.empty((nl, q))
    for a in range(nl):
        i = rows[a]
        for j in range(q):
            if i < n1:
                KE[a, j] = K[i, j]
            else:
                x = 0.0
                for p in range(n1):
                    x += Tr[i - n1, p] * K[p, j]
                KE[a, j] = -x
    UxT, UE_T = _joint_times_rows(Pxx, PEx, PEE, A)  # (P a^T)^T: x and E parts, (q, nt), (q, nE)
    nzp = np.empty((q, nt + nE), dtype=np.int64)  # the nonzero entries of each row a (a skipped term adds 0)
    nzc = np.zeros(q, dtype=np.int64)
    for i in range(q):
        c = 0
        for p in range(nt + nE):
            nzp[i, c] = p
            c += A[i, p] != 0.0
        nzc[i] = c
    St = np.empty((q, q))
    for i in range(q):
        for j in range(q):
            x = 0.0
            for e in range(nzc[i]):
                p = nzp[i, e]
                x += A[i, p] * (UxT[j, p] if p < nt else UE_T[j, p - nt])
            St[i, j] = x
        St[i, i] += rt[i]
    KX = np.dot(KE, UxT)  # the products as before, on KE's rows (the same rounding)
    for a in range(nl):  # PEx -= KE U_x^T
        i = rows[a]
        for j in range(nt):
            PEx[i, j] -= KX[a, j]
    KU = np.dot(KE, UE_T)  # (nl, nE)
    KS = np.dot(np.dot(KE, St), _transpose(KE))  # (nl, nl)
    for i in range(nE):
        pi = pos[i]
        for j in range(i + 1):
            pj = pos[j]
            if pi < 0 and pj < 0:
                continue
            kij = KU[pi, j] if pi >= 0 else 0.0
            kji = KU[pj, i] if pj >= 0 else 0.0
            sij = KS[pi, pj] if pi >= 0 and pj >= 0 else 0.0
            sji = KS[pj, pi] if pi >= 0 and pj >= 0 else 0.0
            x = PEE[i, j] - 0.5 * (kij + kji + kji + kij) + 0.5 * (sij + sji)
            PEE[i, j] = x
            PEE[j, i] = x
    r = np.zeros(q)
    for i in range(q):
        for e in range(nzc[i]):
            j = nzp[i, e]
            r[i] += A[i, j] * m[j]
    for a in range(nl):
        x = 0.0
        for j in range(q):
            x += KE[a, j] * r[j]
        m[nt + rows[a]] -= x
    return 0
