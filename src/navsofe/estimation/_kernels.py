"""Compiled kernels (numba) shared by every covariance path, with their NumPy fallbacks.

One implementation of each U-D operation the engine runs in a loop:

* :func:`bierman_rows`: Bierman's scalar measurement update (seed eqs 2.37–2.42) on factors
  stored as L = U^T (a column of U is a contiguous row of L), h used sparse. The event loop,
  the Monte Carlo filters and the compiled epoch loop (:mod:`._matched_kernels`) all call it;
  :func:`bierman_numpy` is its loop-free NumPy form, used when numba is absent;
* :func:`mwgs`: Thornton's modified weighted Gram–Schmidt (Maybeck 1979 eqs 7-75 to 7-79);
* :func:`_ud_factor_loop`: the U-D factorisation recursion (seed eqs 2.35–2.36) for
  semi-definite matrices.

Set ``NAVSOFE_NO_NUMBA=1`` to use the NumPy paths; ``benchmarks/covariance_115.py`` measures
the difference.
"""

from __future__ import annotations

import numpy as np

# whether numba is there (NAVSOFE_NO_NUMBA) is decided in one place
from navsofe._numba import HAVE_NUMBA, numba


def bierman_rows(L, d, h, r, f, v, b, nz):  # pragma: no cover - compiled
    """Bierman's scalar update of (U = L^T, d) in place; returns a_n = h P^- h^T + r.

    Seed eqs 2.37–2.42: f = U^T h^T, v_j = d_j f_j, a_0 = r and for k = 1..n
    a_k = a_{k-1} + f_k v_k, d_k+ = d_k a_{k-1}/a_k, p_k = -f_k/a_{k-1},
    U_jk+ = U_jk + b_j p_k, b_j <- b_j + U_jk v_k (j < k), b_k <- v_k. On return ``b``
    holds P^- h^T, so the gain is K = b / a_n. ``f``, ``v``, ``b`` (n,) and ``nz`` (n,
    int64) are work arrays. For a sparse h (fewer than a quarter of its entries nonzero) only
    the nonzero entries enter f, and columns with f_k = 0 are skipped (they add exact zeros).
    """
    n = d.shape[0]
    m = 0
    for i in range(n):
        if h[i] != 0.0:
            nz[m] = i
            m += 1
    if 4 * m > n:  # a dense row: walk every column (fewer instructions than the index list)
        for j in range(n):
            acc = h[j]
            for i in range(j):
                acc += L[j, i] * h[i]
            f[j] = acc
            v[j] = d[j] * acc
            b[j] = 0.0
    else:
        for j in range(n):
            acc = h[j]
            for q in range(m):
                i = nz[q]
                if i >= j:
                    break
                acc += L[j, i] * h[i]
            f[j] = acc
            v[j] = d[j] * acc
            b[j] = 0.0
    a_prev = r
    for k in range(n):
        fk = f[k]
        if fk == 0.0:
            continue
        vk = v[k]
        a_k = a_prev + fk * vk
        d[k] = d[k] * (a_prev / a_k)
        p = -fk / a_prev
        for j in range(k):
            u_old = L[k, j]
            L[k, j] = u_old + b[j] * p
            b[j] += u_old * vk
        b[k] = vk
        a_prev = a_k
    return a_prev


def mwgs(W, dw, U, d):  # pragma: no cover - compiled
    """U (k x k unit upper triangular), d with U diag(d) U^T = W diag(dw) W^T (W overwritten).

    Rows of W are orthogonalised from the last with respect to the weights dw:
    d_j = w_j D w_j^T, U_ij = w_i D w_j^T / d_j, w_i <- w_i - U_ij w_j (Thornton & Bierman
    1975; Maybeck 1979 eqs 7-75 to 7-79). Accumulators start from a product of array
    elements, so a float32 run stays float32.
    """
    k = W.shape[0]
    m = W.shape[1]
    v = np.empty(m, dtype=W.dtype)
    for j in range(k - 1, -1, -1):
        for a in range(m):
            v[a] = dw[a] * W[j, a]
        dj = W[j, 0] * v[0]
        for a in range(1, m):
            dj += W[j, a] * v[a]
        U[j, j] = 1.0
        if dj > 0.0:
            d[j] = dj
            for i in range(j):
                acc = W[i, 0] * v[0]
                for a in range(1, m):
                    acc += W[i, a] * v[a]
                u = acc / dj
                U[i, j] = u
                if u != 0.0:
                    for a in range(m):
                        W[i, a] -= u * W[j, a]
        else:
            d[j] = 0.0
            for i in range(j):
                U[i, j] = 0.0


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


def bierman_numpy(U, d, h, r):
    """:func:`bierman_rows` without a Python loop, on U (..., n, n) stored as is; returns
    (U+, d+, k, a_n), leaving the inputs unchanged.

    The vector b just before column k is b^(k) = U[:, :k] v[:k], an exclusive cumulative sum
    along the rows of U diag(v), which is strictly upper triangular because U is unit upper
    triangular; the arithmetic (including the order of the sums) is the recursion's.
    """
    U = np.asarray(U)
    d = np.asarray(d)
    h = np.asarray(h, dtype=U.dtype)
    r = np.asarray(r, dtype=U.dtype)
    f = np.einsum("...ji,...j->...i", U, h)
    v = d * f
    a = np.cumsum(f * v, axis=-1) + r[..., None]
    a_prev = np.empty_like(a)
    a_prev[..., 0] = r
    a_prev[..., 1:] = a[..., :-1]
    d_new = d * (a_prev / a)
    p = -f / a_prev
    W = U * v[..., None, :]
    B = np.cumsum(W, axis=-1)
    k = B[..., -1] / a[..., -1:]
    B -= W  # exclusive sums: b^(k) = sum_{m<k} U[:, m] v_m
    B *= p[..., None, :]
    B += U
    return B, d_new, k, a[..., -1]


if HAVE_NUMBA:
    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    bierman_rows = _jit(bierman_rows)
    mwgs = _jit(mwgs)
    _ud_factor_compiled = numba.njit(cache=True, nogil=True)(_ud_factor_loop)

    @_jit
    def bierman_single(U, d, h, r):  # pragma: no cover - compiled
        """Bierman update of one factor pair (U stored as is) in place; returns (k, a_n)."""
        n = d.shape[0]
        f = np.empty(n, dtype=U.dtype)
        v = np.empty(n, dtype=U.dtype)
        b = np.empty(n, dtype=U.dtype)
        nz = np.empty(n, dtype=np.int64)
        a = bierman_rows(U.T, d, h, r, f, v, b, nz)
        return b / a, a

    @_jit
    def bierman_batch(U, d, h, r, mask, k_out, a_out):  # pragma: no cover - compiled
        """Bierman updates of the batch members i with mask[i], in place (U (B, n, n))."""
        n = d.shape[1]
        f = np.empty(n, dtype=U.dtype)
        v = np.empty(n, dtype=U.dtype)
        b = np.empty(n, dtype=U.dtype)
        nz = np.empty(n, dtype=np.int64)
        for i in range(U.shape[0]):
            if mask[i]:
                a = bierman_rows(U[i].T, d[i], h[i], r[i], f, v, b, nz)
                k_out[i] = b / a
                a_out[i] = a


    @_jit
    def ud_sequence(P, x, H0, res0, R, gated, threshold, out_res, out_sigma, out_ok):  # pragma: no cover
        """:meth:`navsofe.estimation.sequential.SequentialFilter.update` (U-D) for one vector
        measurement, on P (n, n) and x (n,) in place.

        A non-diagonal R = L L^T is whitened first (L^-1 H, L^-1 res, unit variances:
        :func:`navsofe.estimation.whitening.decorrelate`). Residual j is then
        res[j] - H[j] (x - x_start). Ungated: P factored once, the scalars by Bierman's
        update, P re-formed at the end. Gated: each scalar first checked against
        ``threshold`` sigma, sigma^2 = h P h^T + r, then P factored, updated and re-formed.
        """
        n = x.shape[0]
        m = res0.shape[0]
        H = H0.copy()
        res = res0.copy()
        rv = np.empty(m)
        diag = True
        for i in range(m):
            for j in range(m):
                if i != j and R[i, j] != 0.0:
                    diag = False
        if diag:
            for i in range(m):
                rv[i] = R[i, i]
        else:  # Cholesky R = L L^T, then forward substitution
            Lc = np.zeros((m, m))
            for j in range(m):
                s = R[j, j]
                for k in range(j):
                    s -= Lc[j, k] * Lc[j, k]
                Lc[j, j] = np.sqrt(s)
                for i in range(j + 1, m):
                    s = R[i, j]
                    for k in range(j):
                        s -= Lc[i, k] * Lc[j, k]
                    Lc[i, j] = s / Lc[j, j]
            for i in range(m):
                for k in range(i):
                    res[i] -= Lc[i, k] * res[k]
                    for c in range(n):
                        H[i, c] -= Lc[i, k] * H[k, c]
                res[i] /= Lc[i, i]
                for c in range(n):
                    H[i, c] /= Lc[i, i]
                rv[i] = 1.0
        x0 = x.copy()
        U = np.empty((n, n))
        d = np.empty(n)
        A = np.empty((n, n))
        f = np.empty(n)
        v = np.empty(n)
        b = np.empty(n)
        nz = np.empty(n, dtype=np.int64)
        factored = False
        for j in range(m):
            rj = res[j]
            for i in range(n):
                rj -= H[j, i] * (x[i] - x0[i])
            out_res[j] = rj
            if gated:
                s = 0.0
                for i in range(n):
                    if H[j, i] != 0.0:
                        acc = 0.0
                        for k in range(n):
                            acc += P[i, k] * H[j, k]
                        s += H[j, i] * acc
                sigma = np.sqrt(s + rv[j])
                out_sigma[j] = sigma
                if abs(rj) > threshold * sigma:
                    out_ok[j] = False
                    continue
            if not factored:
                for i in range(n):
                    for k in range(n):
                        A[i, k] = 0.5 * (P[i, k] + P[k, i])
                        U[i, k] = 1.0 if i == k else 0.0
                _ud_factor_compiled(A, U, d)
                factored = True
            a = bierman_rows(U.T, d, H[j], rv[j], f, v, b, nz)
            for i in range(n):
                x[i] += b[i] / a * rj
            if not gated:
                out_sigma[j] = np.sqrt(a)
            out_ok[j] = True
            if gated:  # re-form P before the next scalar's gate
                for i in range(n):
                    for k in range(i, n):
                        acc = 0.0
                        for q in range(k, n):
                            acc += U[i, q] * d[q] * U[k, q]
                        P[i, k] = acc
                        P[k, i] = acc
                factored = False
        if factored:
            for i in range(n):
                for k in range(i, n):
                    acc = 0.0
                    for q in range(k, n):
                        acc += U[i, q] * d[q] * U[k, q]
                    P[i, k] = acc
                    P[k, i] = acc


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
