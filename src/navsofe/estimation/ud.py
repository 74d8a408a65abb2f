"""UD-factorised covariance algorithms (seed §2.6, eqs 2.34–2.43; Bierman 1977; Maybeck 1979 §7.7).

P = U D U^T with U unit upper triangular and D diagonal (stored as a vector ``d``).

* :func:`ud_factor` / :func:`ud_to_cov`: factor and re-form P (seed eqs 2.35–2.36).
* :func:`ud_update`: Bierman's scalar measurement update (seed eqs 2.37–2.42).
* :func:`ud_propagate`: Thornton's modified weighted Gram–Schmidt time update.
* :func:`joseph_update`: the Joseph-form scalar update, the reference the tests compare with.
* :func:`decorrelate`: turns a vector measurement with full R into independent scalars.

:func:`ud_update` and :func:`joseph_update` accept a batch: U (..., n, n), d (..., n), h (..., n).
"""

from __future__ import annotations

import numpy as np


def ud_factor(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Factor a symmetric positive (semi-)definite P into (U, d) with P = U diag(d) U^T.

    Seed eqs 2.35–2.36, computed column by column from the last. (The seed's eq 2.36 prints
    the numerator of U_ij as P_jj - ...; the correct term, from P = U D U^T, is P_ij - ...)
    For a positive-definite P the factors are obtained from a Cholesky factorisation of the
    row/column-reversed matrix (the same factors, O(n^3/3) in LAPACK); a semi-definite P
    (zero-variance states) falls back to the explicit recursion, with zero pivots giving zero
    columns.
    """
    P = np.asarray(P)
    n = P.shape[-1]
    sub = _zero_state_split(P)
    if sub is not None:  # exactly-zero rows/columns factor trivially (d = 0, U column e_j)
        keep = sub
        Us, ds = ud_factor(P[..., keep[:, None], keep[None, :]])
        U = np.zeros(P.shape, dtype=Us.dtype)
        U[..., np.arange(n), np.arange(n)] = 1.0
        U[..., keep[:, None], keep[None, :]] = Us
        d = np.zeros(P.shape[:-1], dtype=Us.dtype)
        d[..., keep] = ds
        return U, d
    rev = slice(None, None, -1)
    try:
        L = np.linalg.cholesky(P[..., rev, rev])  # J P J = L L^T
    except np.linalg.LinAlgError:
        if P.ndim != 2:
            return _stack_factor(P)
        return _ud_factor_recursive(P)
    C = L[..., rev, rev]  # upper triangular, P = C C^T
    diag = np.diagonal(C, axis1=-2, axis2=-1)
    U = C / diag[..., None, :]
    d = diag * diag
    U[..., np.arange(n), np.arange(n)] = 1.0
    return U, d


def _zero_state_split(P: np.ndarray) -> np.ndarray | None:
    """Indices of the states to factor when some rows/columns of P are exactly zero.

    Zero-variance states (an INS error that is not excited, ...) make P singular, which
    would send every factorisation to the slow recursion. Their rows and columns are zero,
    so the recursion gives d_j = 0 and U[:, j] = e_j for them and the UD factors of the
    remaining submatrix (kept in order, so U stays upper triangular) for the others.
    None when there is nothing to split off.
    """
    dg = np.diagonal(P, axis1=-2, axis2=-1)
    zero = np.all(dg == 0, axis=tuple(range(dg.ndim - 1)))
    if not zero.any() or zero.all():
        return None
    if np.any(P[..., zero, :]):
        return None
    return np.nonzero(~zero)[0]


def _stack_factor(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    flat = P.reshape((-1,) + P.shape[-2:])
    outs = [_ud_factor_recursive(p) for p in flat]
    U = np.stack([o[0] for o in outs]).reshape(P.shape)
    d = np.stack([o[1] for o in outs]).reshape(P.shape[:-1])
    return U, d


def _ud_factor_recursive(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Seed eqs 2.35–2.36 literally, tolerant of zero pivots (compiled when numba is there)."""
    from navsofe.estimation._kernels import ud_factor_semidefinite

    if P.ndim == 2:
        fast = ud_factor_semidefinite(0.5 * (np.asarray(P) + np.asarray(P).T))
        if fast is not None:
            return fast
    return _ud_factor_recursive_numpy(P)


def _ud_factor_recursive_numpy(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Seed eqs 2.35–2.36 literally (vectorised over i), tolerant of zero pivots."""
    P = np.array(P, dtype=P.dtype if P.dtype in (np.float32, np.float64) else float)
    P = 0.5 * (P + P.T)
    n = P.shape[0]
    U = np.eye(n, dtype=P.dtype)
    d = np.zeros(n, dtype=P.dtype)
    tiny = np.finfo(P.dtype).tiny
    for j in range(n - 1, -1, -1):
        d[j] = P[j, j]
        if d[j] > tiny:
            U[:j, j] = P[:j, j] / d[j]
        else:
            d[j] = 0.0
            U[:j, j] = 0.0
        # Remove column j's contribution from the leading block: P_ik -= U_ij d_j U_kj.
        col = U[:j, j]
        P[:j, :j] -= d[j] * np.outer(col, col)
    return U, d


def ud_to_cov(U: np.ndarray, d: np.ndarray) -> np.ndarray:
    """P = U diag(d) U^T (seed eq 2.34)."""
    return (U * d[..., None, :]) @ np.swapaxes(U, -1, -2)


def ud_update(
    U: np.ndarray, d: np.ndarray, h: np.ndarray, r: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bierman's scalar measurement update of the factors; returns (U+, d+, k).

    Seed eqs 2.37–2.42: f = U^T h^T, v_j = d_j f_j, a_0 = r and for k = 1..n
    a_k = a_{k-1} + f_k v_k, d_k+ = d_k a_{k-1}/a_k, p_k = -f_k/a_{k-1},
    U_jk+ = U_jk + b_j p_k, b_j <- b_j + U_jk v_k (j < k), b_k <- v_k; K = b/a_n.

    The recursion is evaluated without a Python loop: the vector b just before column k
    is b^(k) = U[:, :k] v[:k], an exclusive cumulative sum along the rows of U diag(v),
    which is strictly upper triangular because U is unit upper triangular. The arithmetic
    (including the order of the sums) is the same as the loop's.
    The gain k = P^- h^T / (h P^- h^T + r) is returned; apply it to the state as seed eq 2.43.
    """
    U_new, d_new, k, _ = bierman_update(U, d, h, r)
    return U_new, d_new, k


def bierman_update(U, d, h, r):
    """:func:`ud_update` that also returns a_n = h P^- h^T + r, the innovation variance.

    Uses the compiled loop of :mod:`navsofe.estimation._kernels` when numba is available
    (on copies: the inputs are not modified), the vectorised NumPy form otherwise.
    """
    from navsofe.estimation import _kernels

    if _kernels.HAVE_NUMBA and np.asarray(U).dtype in (np.float32, np.float64):
        U2 = np.array(U, copy=True, order="C")
        d2 = np.array(d, copy=True, dtype=U2.dtype)
        k, a = _kernels.bierman_inplace(U2, d2, np.asarray(h), np.asarray(r, dtype=U2.dtype))
        return U2, d2, k, a
    return _bierman_numpy(U, d, h, r)


def _bierman_numpy(U, d, h, r):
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


def ud_propagate(U: np.ndarray, d: np.ndarray, Phi: np.ndarray, Qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Thornton's time update: factors of Phi U D U^T Phi^T + Qd by modified weighted Gram–Schmidt.

    W = [Phi U, Uq] with weights diag(d, dq), where Qd = Uq diag(dq) Uq^T. Rows of W are
    orthogonalised from the last with respect to the weights (Thornton & Bierman 1975;
    Maybeck 1979 eqs 7-75 to 7-79): d_j+ = w_j D w_j^T, U_ij+ = w_i D w_j^T / d_j+, w_i <- w_i - U_ij+ w_j.
    """
    Uq, dq = ud_factor(Qd)
    W = np.hstack([Phi @ U, Uq])
    wts = np.concatenate([d, dq])
    n = W.shape[0]
    U_new = np.eye(n, dtype=W.dtype)
    d_new = np.zeros(n, dtype=W.dtype)
    for j in range(n - 1, -1, -1):
        wj = W[j]
        dw = wts * wj
        dj = float(wj @ dw)
        d_new[j] = dj
        if j == 0:
            break
        if dj > 0.0:
            u = (W[:j] @ dw) / dj
            U_new[:j, j] = u
            W[:j] -= np.outer(u, wj)
    return U_new, d_new


def joseph_update(P: np.ndarray, h: np.ndarray, r: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joseph-form scalar update P+ = (I - k h) P (I - k h)^T + k r k^T; returns (P+, k).

    Seed eqs 2.31–2.33 in the Joseph form (Bucy & Joseph 1968), valid for any gain, expanded
    for a scalar measurement so that it costs O(n^2): with u = P h^T and s = h u + r,
    P+ = P - k u^T - u k^T + s k k^T (symmetric by construction). Accepts a batch.
    """
    P = np.asarray(P)
    h = np.asarray(h, dtype=P.dtype)
    r = np.asarray(r, dtype=P.dtype)
    u = np.einsum("...ij,...j->...i", P, h)
    s = np.einsum("...i,...i->...", h, u) + r
    k = u / s[..., None]
    ku = k[..., :, None] * u[..., None, :]
    Pn = P - ku - np.swapaxes(ku, -1, -2) + s[..., None, None] * (k[..., :, None] * k[..., None, :])
    return Pn, k


def decorrelate(H: np.ndarray, R: np.ndarray, z: np.ndarray | None = None):
    """Whitening for sequential scalar processing: with R = L L^T, use L^-1 H, L^-1 z and unit R.

    Returns (H', r', z') where r' is the vector of scalar variances (ones when R is full,
    R's diagonal unchanged when R is already diagonal, so that units are kept).
    """
    R = np.atleast_2d(np.asarray(R, dtype=float))
    if np.count_nonzero(R - np.diag(np.diagonal(R))) == 0:
        return H, np.diagonal(R).copy(), z
    L = np.linalg.cholesky(R)
    Hs = np.linalg.solve(L, H)
    zs = None if z is None else np.linalg.solve(L, np.asarray(z).T).T
    return Hs, np.ones(R.shape[0]), zs
