"""The EKF's second-order terms (navsofe/estimation/second_order.py; Gaussian second-order filter).

* The remainder's mean and covariance against sampling: e ~ N(0, P), -(1/2) sum_k e_k D_k e.
* The accumulation between updates: N equal steps give N^2 times one step's covariance, and an
  update epoch restarts it.
* The setting: ``auto`` only for the EKF against the nonlinear truth; the scenario key.
The issue's case (LN-93 alignment, 1 nmi, 1 deg azimuth): tests/estimation/test_nonlinear_truth.py.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import navsofe
from navsofe.errors import ScenarioError
from navsofe.estimation.second_order import (
    SecondOrderTerm,
    remainder_bias,
    remainder_covariance,
    second_order_applies,
)


def _random_case(rng, m=3, c=4, n=7, B=2):
    D = rng.standard_normal((m, c, n))
    D[1] = 0.0  # a direction without terms (masked at rest) is skipped
    D[:, :, 5] = 0.0
    states = np.array([0, 2, 6])
    A = rng.standard_normal((B, n, n))
    P = A @ np.swapaxes(A, 1, 2) / n + 0.1 * np.eye(n)
    return D, states, P


def test_remainder_moments_match_sampling():
    """Mean and covariance of q = -(1/2) sum_k e_k D_k e over 400,000 draws of e ~ N(0, P_r)
    against b(P) and Q2(D, P) (Isserlis), run by run: within 1.5 % of the largest entry."""
    rng = np.random.default_rng(5)
    D, states, P = _random_case(rng)
    b = remainder_bias(D, states, P)
    Q = remainder_covariance(D, states, P)
    for r in range(P.shape[0]):
        e = rng.standard_normal((400_000, P.shape[1])) @ np.linalg.cholesky(P[r]).T
        q = -0.5 * np.einsum("sk,kij,sj->si", e[:, states], D, e)
        scale = np.sqrt(np.diagonal(Q[r]))
        assert np.abs(q.mean(axis=0) - b[r]).max() < 0.015 * scale.max()
        S = np.cov(q.T)
        assert np.abs(S - Q[r]).max() < 0.015 * np.abs(Q[r]).max(), (S, Q[r])
    np.testing.assert_allclose(Q, np.swapaxes(Q, 1, 2), rtol=0, atol=1e-15)


def test_accumulation_between_updates_is_coherent():
    """Three equal steps with Phi0_cc = I add 1, 3 and 5 times one step's Q2 (9 in all, the
    sum of fully correlated remainders); an update epoch starts again at 1. Without terms
    (no derivative tables) nothing is added."""
    rng = np.random.default_rng(6)
    D, states, P = _random_case(rng)
    c = D.shape[1]
    deriv = SimpleNamespace(states=states, phi_cc=D[:, :, :c], phi_cd=D[:, :, c:])
    trf = SimpleNamespace(deriv=deriv, base=SimpleNamespace(phi_cc=np.eye(c)))
    Q1 = remainder_covariance(D, states, P)
    so = SecondOrderTerm()
    got = [so.increment(trf, P + 0.01 * j * np.eye(P.shape[1]))[1] for j in range(3)]  # P_u stays the first
    for g, w in zip(got, (1, 3, 5), strict=True):
        np.testing.assert_allclose(g, w * Q1, rtol=1e-12, atol=1e-14)
    so.restart()
    b, q = so.increment(trf, P)
    np.testing.assert_allclose(q, Q1, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b, remainder_bias(D, states, P), rtol=1e-12)
    assert so.increment(SimpleNamespace(deriv=None), P) is None


def test_setting_and_scenario_key(tmp_path):
    assert second_order_applies("auto", "estimate", True)
    assert not second_order_applies("auto", "estimate", False)  # linear truth: e+ = Phi_J e exactly
    assert second_order_applies("on", "estimate", False)
    assert not second_order_applies("off", "estimate", True)
    assert not second_order_applies("auto", "nominal", True)  # the linearised filter never
    assert navsofe.load_scenario("ln93-alignment").filter.second_order == "auto"
    src = navsofe.scenarios.loader.resolve_scenario_path("ln93-alignment").read_text()
    p = tmp_path / "so.toml"
    p.write_text(src + '\n[filter]\nsecond_order = "off"\n')
    assert navsofe.load_scenario(p).filter.second_order == "off"
    p.write_text(src + '\n[filter]\nsecond_order = "maybe"\n')
    with pytest.raises(ScenarioError, match="expected 'auto', 'on' or 'off'"):
        navsofe.load_scenario(p)
    p.write_text(src + '\n[filter]\nlinearization = "nominal"\nsecond_order = "on"\n')
    with pytest.raises(ScenarioError, match="extended Kalman filter"):
        navsofe.load_scenario(p)


def test_result_records_the_second_order_terms():
    """A Monte Carlo result says when the EKF carried its second-order terms
    (``filter_second_order = "on"``); without them the attribute is absent (results unchanged)."""
    for so, want in (("auto", "on"), ("off", None)):
        sc = navsofe.load_scenario("ln93-alignment")
        sc.t_end = 4.0
        sc.truth_dynamics = "nonlinear"
        sc.truth.dynamics.attitude_terms = True
        sc.filter.second_order = so
        ds = navsofe.run(sc, mode="montecarlo", runs=2, seed=1, batch=2, workers=1, progress=False)
        assert ds.attrs.get("filter_second_order") == want
