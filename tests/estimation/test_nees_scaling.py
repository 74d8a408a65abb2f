"""NEES with states of very different units and exactly-zero-variance states."""

from __future__ import annotations

import numpy as np

from navsofe.estimation.montecarlo import _nees


def test_nees_is_unit_invariant_and_skips_zero_states():
    rng = np.random.default_rng(0)
    n = 6
    A = rng.standard_normal((n, n))
    P = A @ A.T + np.eye(n)
    E = rng.standard_normal((50, n))
    ref = np.einsum("bi,ij,bj->b", E, np.linalg.inv(P), E)
    # rescale: state 0 in rad (1e-9), state 5 in m (1e8): a 34-order spread
    s = np.array([1e-9, 1.0, 1.0, 1e3, 1e-6, 1e8])
    Ps = P * np.outer(s, s)
    np.testing.assert_allclose(_nees(E * s, Ps), ref, rtol=1e-8)
    # an extra zero-variance state changes nothing
    Pz = np.zeros((n + 1, n + 1))
    Pz[1:, 1:] = Ps
    Ez = np.concatenate([np.zeros((50, 1)), E * s], axis=1)
    np.testing.assert_allclose(_nees(Ez, Pz), ref, rtol=1e-8)
    # batched covariances
    Pb = np.broadcast_to(Pz, (50, n + 1, n + 1))
    np.testing.assert_allclose(_nees(Ez, Pb), ref, rtol=1e-8)


def test_nees_of_a_rank_deficient_shared_covariance_counts_its_rank():
    rng = np.random.default_rng(2)
    A = np.array([1e-6, 1.0, 1e4, 1.0, 1e9])[:, None] * rng.standard_normal((5, 4))
    P = A @ A.T  # rank 4
    E = rng.standard_normal((20000, 4)) @ A.T
    assert abs(_nees(E, P).mean() - 4.0) < 0.1
