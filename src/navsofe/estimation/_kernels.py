"""Compiled kernels (numba) for the innermost loops, with NumPy fallbacks.

Only Bierman's scalar update is compiled: it is a sequential recursion over the columns
(seed eqs 2.40–2.41) that NumPy can only vectorise with full-matrix passes. The benchmark
``benchmarks/covariance_115.py --no-numba`` measures the difference.
Set ``NAVSOFE_NO_NUMBA=1`` to use the NumPy path.
"""

from __future__ import annotations

import os

import numpy as np

try:  # pragma: no cover - exercised when numba is installed
    if os.environ.get("NAVSOFE_NO_NUMBA"):
        raise ImportError
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False


def _bierman_loop(U, d, h, r):  # pragma: no cover - compiled
    """In-place Bierman update of one factor pair; returns (k, a_n). Seed eqs 2.37–2.42."""
    n = d.shape[0]
    f = np.empty(n, dtype=U.dtype)
    for j in range(n):
        s = h[j]
        for i in range(j):
            s += U[i, j] * h[i]
        f[j] = s
    v = d * f
    b = np.zeros(n, dtype=U.dtype)
    a_prev = r
    for k in range(n):
        a_k = a_prev + f[k] * v[k]
        d[k] = d[k] * (a_prev / a_k)
        p = -f[k] / a_prev
        vk = v[k]
        for j in range(k):
            u_old = U[j, k]
            U[j, k] = u_old + b[j] * p
            b[j] = b[j] + u_old * vk
        b[k] = vk
        a_prev = a_k
    return b / a_prev, a_prev


def _ud_factor_loop(P, U, d):  # pragma: no cover - compiled
    """Seed eqs 2.35-2.36 on the upper triangle of P (overwritten), zero or negative
    (round-off) pivots giving d_j = 0 and a zero column."""
    n = d.shape[0]
    for j in range(n - 1, -1, -1):
        dj = P[j, j]
        if dj > 0.0:
            d[j] = dj
            for i in range(j):
                U[i, j] = P[i, j] / dj
            for k in range(j):
                a = U[k, j] * dj
                if a != 0.0:
                    for i in range(k + 1):
                        P[i, k] -= U[i, j] * a
        else:
            d[j] = 0.0
            for i in range(j):
                U[i, j] = 0.0


if HAVE_NUMBA:
    _ud_factor_compiled = numba.njit(cache=True, nogil=True)(_ud_factor_loop)
    _bierman_compiled = numba.njit(cache=True, nogil=True)(_bierman_loop)

    @numba.njit(cache=True, nogil=True)
    def _bierman_batch(U, d, h, r, mask, k_out, a_out):  # pragma: no cover - compiled
        for i in range(U.shape[0]):
            if mask[i]:
                k, a = _bierman_compiled(U[i], d[i], h[i], r[i])
                k_out[i] = k
                a_out[i] = a


def bierman_inplace(U: np.ndarray, d: np.ndarray, h: np.ndarray, r,
                    mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Bierman update of (U, d) in place, single or batched; returns (k, a_n).

    ``U`` (n, n) or (B, n, n), ``d`` (n,) or (B, n), ``h`` likewise, ``r`` scalar or (B,).
    ``mask`` (B,): update only these members of a batch (rejected measurements leave the
    others untouched; their k is zero).
    """
    if HAVE_NUMBA:
        if U.ndim == 2:
            k, a = _bierman_compiled(U, d, np.ascontiguousarray(h, dtype=U.dtype), U.dtype.type(r))
            return k, np.asarray(a)
        B = U.shape[0]
        k = np.zeros(d.shape, dtype=U.dtype)
        a = np.zeros(B, dtype=U.dtype)
        hb = np.ascontiguousarray(np.broadcast_to(h, d.shape), dtype=U.dtype)
        rb = np.ascontiguousarray(np.broadcast_to(r, (B,)), dtype=U.dtype)
        m = np.ones(B, dtype=np.bool_) if mask is None else np.ascontiguousarray(mask, dtype=np.bool_)
        _bierman_batch(U, d, hb, rb, m, k, a)
        return k, a
    from navsofe.estimation.ud import _bierman_numpy

    U2, d2, k, a = _bierman_numpy(U, d, h, r)
    if mask is not None and U.ndim == 3:
        U2 = np.where(mask[:, None, None], U2, U)
        d2 = np.where(mask[:, None], d2, d)
        k = np.where(mask[:, None], k, 0.0)
    U[...] = U2
    d[...] = d2
    return k, a


def ud_factor_semidefinite(P: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Compiled seed-recursion UD factors of a semi-definite P (None without numba)."""
    if not HAVE_NUMBA:
        return None
    A = np.array(P, dtype=np.float64 if P.dtype != np.float32 else np.float32, order="C")
    n = A.shape[0]
    U = np.eye(n, dtype=A.dtype)
    d = np.zeros(n, dtype=A.dtype)
    _ud_factor_compiled(A, U, d)
    return U, d
