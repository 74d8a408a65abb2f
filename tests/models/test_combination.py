"""Filter states that are time-varying combinations of truth states (models/combination.py and
the engine's StateMap path): the covariance analysis against an independent brute-force
propagation of the augmented state [x; x_hat], and the Monte Carlo against the covariance."""

from __future__ import annotations

import numpy as np
from scipy import stats
from scipy.linalg import expm

from navsofe.estimation.covariance import run_covariance
from navsofe.estimation.montecarlo import combine_blocks, run_block
from navsofe.estimation.problem import FilterDesign, Prepared, Problem
from navsofe.estimation.system import Schedule, State, StateSpace, System
from navsofe.models.base import LinearMeasurement, LinearTimeInvariant
from navsofe.models.combination import CombinationFilter, CombinationMeasurement, CombinationState

T_RESET = 50.0
OMEGA = 0.02  # rad/s: the combination turns by 2 rad over the run


def angle(t: float, before: bool = False) -> float:
    """The direction of the combination; it jumps by 1 rad at the reset (a new 'satellite')."""
    after = t > T_RESET + 1e-9 or (abs(t - T_RESET) <= 1e-9 and not before)
    return OMEGA * t + (1.0 if after else 0.0)


class ResetLTI(LinearTimeInvariant):
    """The truth: x0' = x1, x1' = x2 + w1, x2 Markov; x3, x4 random constants re-drawn at T_RESET."""

    def reset(self, t):
        if abs(t - T_RESET) < 1e-9:
            return [([3, 4], np.diag([4.0, 1.0]))]
        return []

    def reset_times(self):
        return [T_RESET]


def small_problem(t_end: float = 100.0) -> tuple[Problem, CombinationFilter]:
    states = StateSpace([State(n, "m") for n in ("p", "v", "b", "s1", "s2")])
    F = np.zeros((5, 5))
    F[0, 1] = 1.0
    F[1, 2] = 1.0
    F[2, 2] = -1.0 / 30.0
    Q = np.diag([0.0, 1e-3, 2.0 * 0.01**2 / 30.0, 0.0, 0.0])
    P0 = np.diag([10.0, 1.0, 0.01**2, 4.0, 1.0])
    P0[3, 4] = P0[4, 3] = 0.5
    truth_dyn = ResetLTI(states, F, Q, P0)

    def H(t):
        a = angle(t)
        return np.array([[1.0, 0.0, 0.0, np.cos(a), np.sin(a)]])

    meas = LinearMeasurement("z", H, 0.25, Schedule(period=2.0))
    truth = System(truth_dyn, [meas])

    def row(t, before=False):
        a = angle(t, before)
        return np.array([0.0, 0.0, 0.0, np.cos(a), np.sin(a)])

    combo = CombinationState(State("c", "m"), row, [3, 4], q=1e-3)
    # the filter drops the Markov state b (model mismatch) and adds Q on v to cover it
    fd = CombinationFilter(truth_dyn, [0, 1], [combo], q_add=np.array([0.0, 5e-3]))
    fsys = System(fd, [CombinationMeasurement(meas, fd, R=np.array([[0.3]]))])
    design = FilterDesign(fsys, fd.map, matched=False, update="joseph")
    return Problem(truth, design, 0.0, t_end, 2.0, 10.0, name="combination"), fd


def _van_loan(F, Q, h):
    n = F.shape[0]
    A = np.zeros((2 * n, 2 * n))
    A[:n, :n] = -F
    A[:n, n:] = Q
    A[n:, n:] = F.T
    E = expm(A * h)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


def brute_force(problem: Problem, fd: CombinationFilter):
    """Dense augmented [x; x_hat] covariance and the filter's own covariance, step by step."""
    tdyn = problem.truth.dynamics
    mt = problem.truth.measurements[0]
    mf = problem.filter.system.measurements[0]
    nt, nf = 5, len(fd.states)
    Ft, Qt = tdyn.matrices(0.0)
    Ff, Qf = fd.matrices(0.0)
    P = np.zeros((nt + nf, nt + nf))
    P[:nt, :nt] = tdyn.initial_covariance()
    # x_hat0 = M0 E[x0] = 0: the estimate starts uncorrelated with x0, with zero variance
    Pf = fd.initial_covariance()
    times, sig_true, sig_f = [], [], []
    t = 0.0
    for tn in np.arange(2.0, problem.t_end + 1e-9, 2.0):
        Pt, Qd = _van_loan(Ft, Qt, tn - t)
        Pfh, Qdf = _van_loan(Ff, Qf, tn - t)
        A = np.zeros_like(P)
        A[:nt, :nt] = Pt
        A[nt:, nt:] = Pfh
        P = A @ P @ A.T
        P[:nt, :nt] += Qd
        Pf = Pfh @ Pf @ Pfh.T + Qdf
        t = tn
        if abs(t - T_RESET) < 1e-9:
            J = np.eye(nt + nf)
            J[[3, 4], [3, 4]] = 0.0
            J[nt + nf - 1, nt + nf - 1] = 0.0  # the combination estimate restarts at 0
            P = J @ P @ J.T
            P[3:5, 3:5] += np.diag([4.0, 1.0])
            m = fd.map.matrix(t)[-1]
            var = float(m @ tdyn.initial_covariance() @ m)
            Pf[-1, :] = 0.0
            Pf[:, -1] = 0.0
            Pf[-1, -1] = var
        Ht = mt.jacobian(None, t)[0]
        hf = mf.jacobian(None, t)[0]
        rf = float(mf.noise(t)[0, 0])
        s = hf @ Pf @ hf + rf
        k = Pf @ hf / s
        Pf = Pf - np.outer(k, hf @ Pf)
        U = np.eye(nt + nf)
        U[nt:, :nt] = np.outer(k, Ht)
        U[nt:, nt:] -= np.outer(k, hf)
        P = U @ P @ U.T
        P[nt:, nt:] += 0.25 * np.outer(k, k)
        if abs(t / 10.0 - round(t / 10.0)) < 1e-9:
            W = np.hstack([fd.map.matrix(t), -np.eye(nf)])
            times.append(t)
            sig_true.append(np.sqrt(np.diag(W @ P @ W.T)))
            sig_f.append(np.sqrt(np.diag(Pf)))
    return np.array(times), np.array(sig_true), np.array(sig_f)


def test_combination_states_true_covariance_equals_brute_force():
    problem, fd = small_problem()
    res = run_covariance(problem)
    times, sig_true, sig_f = brute_force(problem, fd)
    k = np.searchsorted(res.times, times)
    np.testing.assert_allclose(res.times[k], times)
    np.testing.assert_allclose(res.sigma_filter[k], sig_f, rtol=1e-9)
    np.testing.assert_allclose(res.sigma_true[k], sig_true, rtol=1e-9)
    # the map moved and jumped: the combination's true sigma differs from the filter's
    assert np.max(np.abs(res.sigma_true[:, 2] / res.sigma_filter[:, 2] - 1)) > 0.01


def test_combination_states_monte_carlo_agrees_with_covariance():
    problem, _fd = small_problem()
    problem.filter.linearization = "nominal"
    cov = run_covariance(problem)
    prep = Prepared(problem)
    mc = combine_blocks(prep, [run_block(problem, 11, range(0, 1000), 0, prep)])
    n = mc.n_runs
    var = (mc.error_std**2 * (n - 1) + mc.error_mean**2 * n) / n  # about the known zero mean
    s2 = cov.sigma_true[1:] ** 2
    lo = stats.chi2.ppf(0.005, n) / n * s2
    hi = stats.chi2.ppf(0.995, n) / n * s2
    inside = (var[1:] >= lo) & (var[1:] <= hi)
    assert inside.mean() >= 0.95, inside.mean()
