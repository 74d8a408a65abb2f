"""ud_factor with exactly-zero-variance states (the LN-93 static P0 has 57 of them):
the split-off path must give the factors of the literal recursion (seed eqs 2.35-2.36)."""

from __future__ import annotations

import numpy as np

from navsofe.estimation.ud import _ud_factor_recursive, ud_factor, ud_to_cov


def _psd_with_zero_states(n, zero, rng, batch=None):
    shape = (n, n) if batch is None else (batch, n, n)
    A = rng.standard_normal(shape)
    P = A @ np.swapaxes(A, -1, -2) + n * np.eye(n)
    P[..., zero, :] = 0.0
    P[..., :, zero] = 0.0
    return P


def test_zero_states_match_the_recursion():
    rng = np.random.default_rng(0)
    n, zero = 12, [0, 3, 4, 11]
    P = _psd_with_zero_states(n, zero, rng)
    U, d = ud_factor(P)
    U_ref, d_ref = _ud_factor_recursive(P)
    np.testing.assert_allclose(U, U_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d, d_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ud_to_cov(U, d), P, rtol=1e-12, atol=1e-12)
    assert np.all(d[zero] == 0.0) and np.allclose(np.triu(U), U)


def test_zero_states_batched():
    rng = np.random.default_rng(1)
    P = _psd_with_zero_states(9, [2, 5], rng, batch=3)
    U, d = ud_factor(P)
    for b in range(3):
        U_ref, d_ref = _ud_factor_recursive(P[b])
        np.testing.assert_allclose(U[b], U_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(d[b], d_ref, rtol=1e-12, atol=1e-12)


def test_zero_diagonal_with_nonzero_row_uses_the_recursion():
    # not PSD-consistent (zero variance, nonzero covariance): left to the general path
    P = np.diag([1.0, 0.0, 2.0])
    P[0, 1] = P[1, 0] = 1e-30
    U, d = ud_factor(P)
    U_ref, d_ref = _ud_factor_recursive(P)
    np.testing.assert_allclose(d, d_ref)
    np.testing.assert_allclose(U, U_ref)
