"""Random navigation-like models for the engine tests."""

import numpy as np


def structured_model(rng, n=60, nc=9, frac_bias=0.4):
    """A navigation-like model: a coupled core driven by biases and Markov states."""
    F = np.zeros((n, n))
    F[:nc, :nc] = rng.standard_normal((nc, nc)) * 2e-3
    F[:nc, nc:] = rng.standard_normal((nc, n - nc)) * (rng.random((nc, n - nc)) < 0.3)
    taus = rng.choice([1.0, 60.0, 500.0, 3600.0], n - nc)
    lam = -1.0 / taus
    lam[rng.random(n - nc) < frac_bias] = 0.0
    F[np.arange(nc, n), np.arange(nc, n)] = lam
    Q = np.zeros((n, n))
    A = rng.standard_normal((nc, nc))
    Q[:nc, :nc] = (A @ A.T) * 1e-4
    q = rng.random(n - nc) * (lam != 0)
    Q[np.arange(nc, n), np.arange(nc, n)] = q
    perm = rng.permutation(n)
    return F[np.ix_(perm, perm)], Q[np.ix_(perm, perm)]
