"""The filter chain (navsofe.estimation.chain) against a brute-force propagation of the
augmented state [x; x1_hat; x2_hat] and against its own Monte Carlo (small models)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from navsofe.estimation.chain import (
    FilterChain,
    LinkedMeasurement,
    SecondFilter,
    run_chain_covariance,
    run_chain_montecarlo,
)
from navsofe.estimation.problem import FilterDesign, Problem
from navsofe.estimation.system import Schedule, State, StateSpace, System
from navsofe.models.base import LinearMeasurement, LinearTimeInvariant

TAU_C, Q_V, Q_C, R1 = 20.0, 0.02, 0.5, 1.0
TAU_M, Q_P, Q_M, R2A, R2B = 30.0, 1e-3, 0.1, 0.05, 4.0


class _First(LinearTimeInvariant):
    """Constant-velocity filter whose states are deviations from a nominal s(t) it does not follow."""

    def nominal_state(self, t):
        return np.array([3.0 * np.sin(0.05 * t), 0.15 * np.cos(0.05 * t)])

    def derived_outputs(self, t):
        return [("pos", "m", np.array([1.0, 0.0]))]


class _Second(LinearTimeInvariant):
    def derived_outputs(self, t):
        return [("pos", "m", np.array([1.0, 0.0]))]


def _mats():
    Ft = np.array([[0, 1, 0], [0, -0.01, 0], [0, 0, -1 / TAU_C]])
    Qt = np.diag([0.0, Q_V, Q_C])
    Pt0 = np.diag([4.0, 0.04, Q_C * TAU_C / 2])
    F1 = np.array([[0, 1], [0, 0.0]])
    Q1 = np.diag([0.0, 2 * Q_V])
    P1 = np.diag([9.0, 0.1])
    F2 = np.array([[0, 0], [0, -1 / TAU_M]])
    Q2 = np.diag([Q_P, Q_M])
    P2 = np.diag([25.0, Q_M * TAU_M / 2])
    T1 = np.array([[1.0, 0, 0], [0, 1, 0]])
    Tx = np.array([[1.0, 0, 0], [-1.0, 0, 0]])  # [p; output error of the first = x1_p - p]
    Tr = np.array([[0.0, 0], [1, 0]])
    return Ft, Qt, Pt0, F1, Q1, P1, F2, Q2, P2, T1, Tx, Tr


def _chain(t_end=120.0):
    Ft, Qt, Pt0, F1, Q1, P1, F2, Q2, P2, T1, Tx, Tr = _mats()
    truth = System(LinearTimeInvariant(StateSpace([State(n, "m") for n in "pvc"], "t"), Ft, Qt, Pt0),
                   [LinearMeasurement("z1", np.array([[1.0, 0, 1]]), R1, Schedule(period=1.0))])
    f1 = System(_First(StateSpace([State("p", "m"), State("v", "m/s")], "r"), F1, Q1, P1),
                [LinearMeasurement("z1", np.array([[1.0, 0]]), R1, Schedule(period=1.0))])
    prob = Problem(truth, FilterDesign(f1, T1), 0.0, t_end, 1.0, 10.0)
    la = LinkedMeasurement("out", Schedule(period=5.0), lambda t: ["p"],
                           lambda t: (np.zeros((1, 3)), np.array([[1.0, 0]]), np.zeros((1, 1))),
                           lambda t, p1: (np.array([[1.0, 1.0]]), np.array([[R2A]])))
    lb = LinkedMeasurement("aux", Schedule(period=5.0, start=2.0), lambda t: ["p"],
                           lambda t: (np.array([[1.0, 0, 0]]), np.zeros((1, 2)), np.array([[R2B]])),
                           lambda t, p1: (np.array([[1.0, 0.0]]), np.array([[R2B]])))
    sec = SecondFilter(_Second(StateSpace([State("p", "m"), State("m", "m")], "i"), F2, Q2, P2), Tx, Tr, [la, lb])
    return FilterChain(prob, sec)


def _vanloan(F, Q, h):
    n = len(F)
    M = np.block([[-F, Q], [np.zeros((n, n)), F.T]]) * h
    E = expm(M)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


def _brute(t_end=120.0):
    """Covariance and mean of s = [x; x1_hat; x2_hat], then of the errors."""
    Ft, Qt, Pt0, F1, Q1, P1, F2, Q2, P2, T1, Tx, Tr = _mats()
    n = 7
    S = np.zeros((n, n))
    S[:3, :3] = Pt0
    mu = np.zeros(n)
    P1f, P2f = P1.copy(), P2.copy()
    first = _First(StateSpace([State("p", "m"), State("v", "m/s")]), F1, Q1, P1)
    times = np.arange(0.0, t_end + 1e-9, 1.0)
    out = {}
    Pt, Qd = _vanloan(Ft, Qt, 1.0)
    Pf1, Qd1 = _vanloan(F1, Q1, 1.0)
    Pf2, Qd2 = _vanloan(F2, Q2, 1.0)
    for k in range(1, len(times)):
        t0, t1 = times[k - 1], times[k]
        A = np.zeros((n, n))
        A[:3, :3], A[3:5, 3:5], A[5:, 5:] = Pt, Pf1, Pf2
        S = A @ S @ A.T
        S[:3, :3] += Qd
        mu = A @ mu
        mu[3:5] -= first.nominal_state(t1) - Pf1 @ first.nominal_state(t0)
        P1f = Pf1 @ P1f @ Pf1.T + Qd1
        P2f = Pf2 @ P2f @ Pf2.T + Qd2
        # first filter: x1 += k1 (p + c + v - h1 x1)
        h1 = np.array([1.0, 0])
        k1 = P1f @ h1 / (h1 @ P1f @ h1 + R1)
        P1f = (np.eye(2) - np.outer(k1, h1)) @ P1f @ (np.eye(2) - np.outer(k1, h1)).T + R1 * np.outer(k1, k1)
        U = np.eye(n)
        U[3:5, :3] += np.outer(k1, [1.0, 0, 1])
        U[3:5, 3:5] -= np.outer(k1, h1)
        g = np.zeros(n)
        g[3:5] = k1
        S = U @ S @ U.T + R1 * np.outer(g, g)
        mu = U @ mu
        for name, start in (("out", 0.0), ("aux", 2.0)):
            if abs((t1 - start) / 5.0 - round((t1 - start) / 5.0)) > 1e-9 or t1 < start:
                continue
            if name == "out":
                h2, r2, c = np.array([1.0, 1.0]), R2A, np.r_[0, 0, 0, 1.0, 0]
                rt = 0.0
            else:
                h2, r2, c = np.array([1.0, 0.0]), R2B, np.r_[1.0, 0, 0, 0, 0]
                rt = R2B
            k2 = P2f @ h2 / (h2 @ P2f @ h2 + r2)
            P2f = (np.eye(2) - np.outer(k2, h2)) @ P2f @ (np.eye(2) - np.outer(k2, h2)).T + r2 * np.outer(k2, k2)
            U = np.eye(n)
            U[5:, :5] += np.outer(k2, c)
            U[5:, 5:] -= np.outer(k2, h2)
            g = np.zeros(n)
            g[5:] = k2
            S = U @ S @ U.T + rt * np.outer(g, g)
            mu = U @ mu
        if abs(t1 / 10.0 - round(t1 / 10.0)) < 1e-9:
            E = np.zeros((4, n))  # [e1 (2); e2 (2)]
            E[:2, :3], E[:2, 3:5] = T1, -np.eye(2)
            E[2:, :3], E[2:, 3:5], E[2:, 5:] = Tx, Tr, -np.eye(2)
            out[round(t1)] = (E @ S @ E.T, E @ mu, P1f.copy(), P2f.copy())
    return out


def test_chain_covariance_matches_brute_force_augmented_state():
    res = run_chain_covariance(_chain())
    ref = _brute()
    for k, t in enumerate(res.times):
        if t not in ref:
            continue
        C, mu, P1f, P2f = ref[t]
        np.testing.assert_allclose(res.sigma_true[k], np.sqrt(np.diag(C)[2:]), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(res.mean[k], mu[2:], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(res.sigma_filter[k], np.sqrt(np.diag(P2f)), rtol=1e-9)
        unit, s_true, s_filt, m1 = res.first_derived["pos"]
        np.testing.assert_allclose([s_true[k], s_filt[k], m1[k]], [np.sqrt(C[0, 0]), np.sqrt(P1f[0, 0]), mu[0]],
                                   rtol=1e-9, atol=1e-12)
    assert len(ref) >= 10 and np.any(res.mean != 0)


def test_chain_monte_carlo_agrees_with_covariance():
    """chi2 99 % band of the ensemble second moment about the predicted mean, >= 95 % of points."""
    from scipy.stats import chi2

    chain = _chain(t_end=100.0)
    cov = run_chain_covariance(chain)
    N = 1500
    mc = run_chain_montecarlo(chain, runs=N, seed=3, batch=500)
    lo, hi = chi2.ppf(0.005, N) / N, chi2.ppf(0.995, N) / N
    ok = []
    for k in range(1, len(cov.times)):
        for i in range(2):
            var = cov.sigma_true[k, i] ** 2
            second = mc.error_std[k, i] ** 2 * (N - 1) / N + (mc.error_mean[k, i] - cov.mean[k, i]) ** 2
            ok.append(lo <= second / var <= hi)
    assert np.mean(ok) >= 0.95
    np.testing.assert_allclose(mc.sigma_filter[1:], cov.sigma_filter[1:], rtol=1e-9)
    # the deterministic mean error is reproduced
    k = len(cov.times) - 1
    assert abs(mc.error_mean[k, 0] - cov.mean[k, 0]) < 4 * cov.sigma_true[k, 0] / np.sqrt(N)


def test_chain_refuses_bad_maps():
    ch = _chain()
    ch.second.first_map = np.zeros((2, 3))
    with pytest.raises(ValueError, match="maps must be"):
        run_chain_covariance(ch)
