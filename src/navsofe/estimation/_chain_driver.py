"""The compiled driver of the fast filter-chain covariance (:mod:`navsofe.estimation.chain_driver`):
one call runs a segment of the time line's operations, each a call of the steps of
:mod:`navsofe.estimation._chain_kernels` on tables formed before the loop.

The operations (``ops`` rows ``(code, a, b)``), in time-line order:

* ``PROPAGATE`` step ``a``: the joint covariance and mean (:func:`propagate_chain`) and both
  filters' own covariances (:func:`propagate_filter`) with the step's tables (``tab[a - k0]``:
  truth, first and second filter), the first filter's nominal forcing
  d1 = s(t + h) - Phi_1 s(t) (``d1_mode`` 1: from the nominal ``s0``, ``s1`` (K, n1); 2: ``s1``
  is d1 itself; 0: none);
* ``FIRST`` rows ``a:b`` of the first filter's tables (truth part ``ax``, ``hf``, ``rt1``,
  ``rf1``): its vector update (:func:`update_first`) with a = [ax, hf, 0];
* ``SECOND`` item ``a`` (``items[a]`` = rows q0:q1 of ``A2``, ``H2``, ``G2``, ``R02``, ``rt2``,
  ``rf2``; mode; where its residuals go): the second filter's scalar updates (:func:`update_chain`).
  Mode 0: the rows as they are (whitened before the loop); mode 1: the filter's R formed from
  the first filter's covariance then, R = 0.5 (Q + Q^T) + R0, Q = s G P1 G^T (``scale[a]``),
  and the rows whitened by it (:func:`whiten_rows`, as :func:`navsofe.estimation.chain._whiten`
  for a zero true noise);
* ``RECORD`` output ``a``: PEE, P1, P2 and the errors' mean copied out.
"""

from __future__ import annotations

import numpy as np

from navsofe._numba import jit
from navsofe.estimation._chain_kernels import (
    _cholesky,
    _rows,
    propagate_chain,
    propagate_filter,
    update_chain,
    update_first,
)

__all__ = ["PROPAGATE", "FIRST", "SECOND", "RECORD", "run_ops", "whiten_rows"]

#: operation codes of ``ops[:, 0]``
PROPAGATE, FIRST, SECOND, RECORD = 0, 1, 2, 3


@jit
def whiten_rows(A, H, G, R0, s, P1, a, h, rf):  # pragma: no cover - compiled
    """The rows of a second-filter measurement whitened by its R (true noise zero).

    R = 0.5 (Q + Q^T) + R0, Q = s G P1 G^T. Where R is diagonal the rows stay (``rf`` its
    diagonal); else with R = L L^T, a = L^-1 A, h = L^-1 H and ``rf`` = 1. Returns False when R
    is not positive definite.

    Parameters
    ----------
    A, H, G : ndarray
        The unwhitened rows over the joint state (m, n), over the second filter (m, n2) and
        the map G (m, n1) of the first filter's covariance into R.
    R0 : ndarray, shape (m, m)
        The fixed part of R.
    s : float
        The factor on G P1 G^T.
    P1 : ndarray, shape (n1, n1)
        The first filter's own covariance (internal order).
    a, h, rf : ndarray
        Out: the whitened rows and the filter's noise variances.
    """
    m = A.shape[0]
    R = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            R[i, j] = 0.0
    if s != 0.0:
        n1 = P1.shape[0]
        T = np.zeros((m, n1))  # G P1, over G's nonzero entries
        for i in range(m):
            for k in range(n1):
                g = G[i, k]
                if g != 0.0:
                    for j in range(n1):
                        T[i, j] += g * P1[k, j]
        Q = np.zeros((m, m))
        for i in range(m):
            for j in range(m):
                x = 0.0
                for k in range(n1):
                    x += T[i, k] * G[j, k]
                Q[i, j] = s * x
        for i in range(m):
            for j in range(m):
                R[i, j] = 0.5 * (Q[i, j] + Q[j, i])
    diagonal = True
    for i in range(m):
        for j in range(m):
            R[i, j] += R0[i, j]
            if i != j and R[i, j] != 0.0:
                diagonal = False
    if diagonal:
        for i in range(m):
            rf[i] = R[i, i]
            for j in range(A.shape[1]):
                a[i, j] = A[i, j]
            for j in range(H.shape[1]):
                h[i, j] = H[i, j]
        return True
    L = np.empty((m, m))
    if not _cholesky(R, L):
        return False
    for i in range(m):
        rf[i] = 1.0
    _forward(L, A, a)
    _forward(L, H, h)
    return True


@jit
def _forward(L, B, X):  # pragma: no cover - compiled
    """X = L^-1 B for a lower-triangular L, by forward substitution."""
    for i in range(L.shape[0]):
        for j in range(B.shape[1]):
            x = B[i, j]
            for k in range(i):
                x -= L[i, k] * X[k, j]
            X[i, j] = x / L[i, i]


@jit
def _part(x, r0, r1):  # pragma: no cover - compiled
    """x[r0:r1] (1-D) as a new array."""
    out = np.empty(r1 - r0)
    for i in range(r1 - r0):
        out[i] = x[r0 + i]
    return out


@jit
def run_ops(ops, o0, o1, Pxx, PEx, PEE, m, P1, P2, Tr, wx_ptr, wx_col, wx_val, ws_ptr, ws_col, ws_val,
            phi_cc, phi_drv, drv, lam, qcc, qcd, qdd, phi1, q1, phi2, q2, tab, k0, d1_mode, s0, s1,
            ax, hf, rt1, rf1, items, scale, A2, H2, G2, R02, rt2, rf2, res, res_t,
            out_PEE, out_P1, out_P2, out_m):  # pragma: no cover - compiled
    """Run operations o0:o1 of ``ops`` (module docstring) on the joint covariance blocks and mean
    and the filters' own covariances, in place.

    Parameters
    ----------
    ops : ndarray of int64, shape (N, 3)
        The operations (code, a, b).
    o0, o1 : int
        The segment.
    Pxx, PEx, PEE, m, P1, P2, Tr, wx_ptr, wx_col, wx_val, ws_ptr, ws_col, ws_val : ndarray
        The state of :func:`propagate_chain` and the filters' own covariances.
    phi_cc, phi_drv, drv, lam, qcc, qcd, qdd : ndarray
        The truth's step tables, stacked (leading index: a table; ``drv`` shared).
    phi1, q1, phi2, q2 : ndarray
        The filters' (Phi, Qd) tables, stacked.
    tab : ndarray of int64, shape (k, 3)
        Step k0 + i's tables: truth, first filter, second filter.
    k0 : int
        The segment's first step.
    d1_mode : int
        0: no nominal forcing; 1: d1 = s1[k] - Phi_1 s0[k]; 2: d1 = s1[k].
    s0, s1 : ndarray, shape (K, n1)
        The first filter's nominal at the steps' starts and ends (or d1).
    ax, hf, rt1, rf1 : ndarray
        The first filter's rows (truth part, own rows, true and filter noise variances).
    items : ndarray of int64, shape (U, 4)
        The second filter's updates: rows q0, q1, mode, first residual index.
    scale : ndarray, shape (U,)
        s of each update's R (mode 1).
    A2, H2, G2, R02, rt2, rf2 : ndarray
        The second filter's rows (R02 (rows, m): row i of its update's R0).
    res, res_t : ndarray
        Out: the second filter's residual variances, its own and the true one (NaN: no update).
    out_PEE, out_P1, out_P2, out_m : ndarray
        Out: the records at the output times.

    Returns
    -------
    tuple of int
        (updates met with h P h^T + r <= 0, the op where a second filter's R was not positive
        definite, else -1).
    """
    nt = Pxx.shape[0]
    nE = PEE.shape[0]
    n1 = P1.shape[0]
    n2 = P2.shape[0]
    n = nt + nE
    nonpos = 0
    d1 = np.zeros(n1)
    for o in range(o0, o1):
        code = ops[o, 0]
        if code == 0:
            k = ops[o, 1]
            jt = tab[k - k0, 0]
            j1 = tab[k - k0, 1]
            j2 = tab[k - k0, 2]
            f1 = phi1[j1]
            if d1_mode == 1:  # Phi_1 s0 as NumPy forms it (BLAS): s is large, d1 its small difference
                d1 = s1[k] - np.dot(f1, s0[k])
            elif d1_mode == 2:
                d1 = s1[k].copy()
            propagate_chain(Pxx, PEx, PEE, m, phi_cc[jt], phi_drv[jt], drv, lam[jt], qcc[jt], qcd[jt], qdd[jt],
                            f1, phi2[j2], Tr, wx_ptr, wx_col, wx_val, ws_ptr, ws_col, ws_val, d1)
            propagate_filter(P1, f1, q1[j1])
            propagate_filter(P2, phi2[j2], q2[j2])
        elif code == 1:
            r0 = ops[o, 1]
            r1 = ops[o, 2]
            a = np.zeros((r1 - r0, n))
            for i in range(r1 - r0):
                for j in range(nt):
                    a[i, j] = ax[r0 + i, j]
                for j in range(n1):
                    a[i, nt + j] = hf[r0 + i, j]
            nonpos += update_first(Pxx, PEx, PEE, m, P1, Tr, a, _rows(hf, r0, r1), _part(rf1, r0, r1),
                                   _part(rt1, r0, r1))
        elif code == 2:
            u = ops[o, 1]
            q0 = items[u, 0]
            q1_ = items[u, 1]
            w = items[u, 3]
            mq = q1_ - q0
            a = _rows(A2, q0, q1_)
            h = _rows(H2, q0, q1_)
            rf = _part(rf2, q0, q1_)
            rt = _part(rt2, q0, q1_)
            if items[u, 2] == 1:
                R0 = _rows(R02, q0, q1_)
                if not whiten_rows(_rows(A2, q0, q1_), _rows(H2, q0, q1_), _rows(G2, q0, q1_), R0, scale[u], P1,
                                   a, h, rf):
                    return nonpos, o
            r_s = np.empty(mq)
            r_t = np.empty(mq)
            nonpos += update_chain(Pxx, PEx, PEE, m, P2, n1, a, h, rf, rt, r_s, r_t)
            for i in range(mq):
                res[w + i] = r_s[i]
                res_t[w + i] = r_t[i]
        else:
            kk = ops[o, 1]
            for i in range(nE):
                for j in range(nE):
                    out_PEE[kk, i, j] = PEE[i, j]
                out_m[kk, i] = m[nt + i]
            for i in range(n1):
                for j in range(n1):
                    out_P1[kk, i, j] = P1[i, j]
            for i in range(n2):
                for j in range(n2):
                    out_P2[kk, i, j] = P2[i, j]
    return nonpos, -1
