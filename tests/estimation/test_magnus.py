"""The Magnus time rules of a time-varying model's step against an independent ODE solution."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from structured_models import structured_model

import navsofe
from navsofe.estimation.batch_discretize import PlannedDiscretizer
from navsofe.estimation.covariance import run_covariance
from navsofe.estimation.discretize import Discretizer, Structure
from navsofe.estimation.system import MatrixEntries


class Rotating:
    """F(t), Qc(t) of one structure whose coupled block, driver columns and noise turn with t
    (a fast 1 /s coupled mode, like the LN-93 vertical channel)."""

    def __init__(self, rng, n=14, nc=5):
        F0, Q0 = structured_model(rng, n=n, nc=nc)
        self.F0, self.Q0 = F0, Q0
        self.st = Structure.detect(F0, Q0)
        c = self.st.order[: nc]
        self.F0[c[0], c[0]] = -1.0
        self.G = np.where(F0 != 0, rng.standard_normal(F0.shape), 0.0)
        self.G[self.st.order[nc:][:, None], self.st.order[nc:][None, :]] = 0.0  # diagonal rows fixed
        self.F0[c[:, None], c[None, :]] += np.where(np.eye(nc, dtype=bool), 0.0, 0.5)  # couple the core

    def matrices(self, t):
        return self.F0 + 0.3 * np.sin(1.3 * t) * self.G, self.Q0 * (1.0 + 0.5 * np.cos(0.7 * t))

    def entries_at(self, times):
        mats = [self.matrices(float(t)) for t in times]
        return MatrixEntries.from_dense(np.asarray(times), [m[0] for m in mats], [m[1] for m in mats])


def exact(dyn, t, h):
    """Phi and Qd over [t, t + h] by an adaptive Runge-Kutta (DOP853) of
    Phi' = F Phi, Qd' = F Qd + Qd F^T + Qc at a tolerance of 1e-13, internal order."""
    n = dyn.F0.shape[0]

    def rhs(s, y):
        F, Q = dyn.matrices(s)
        P, D = y[: n * n].reshape(n, n), y[n * n:].reshape(n, n)
        return np.concatenate([(F @ P).ravel(), (F @ D + D @ F.T + Q).ravel()])

    y0 = np.concatenate([np.eye(n).ravel(), np.zeros(n * n)])
    sol = solve_ivp(rhs, (t, t + h), y0, method="DOP853", rtol=1e-13, atol=1e-16)
    y = sol.y[:, -1]
    return dyn.st.permute(y[: n * n].reshape(n, n)), dyn.st.permute(y[n * n:].reshape(n, n))


@pytest.mark.parametrize(("rule", "order"), [("midpoint", 2), ("magnus4", 4), ("magnus6", 6)])
def test_local_error_order(rng, rule, order):
    """One step's error (Phi and Qd) falls as h^(order + 1): halving h divides it by
    2^(order + 1)."""
    dyn = Rotating(rng)
    errs = []
    for h in (0.2, 0.1):
        pd = PlannedDiscretizer(dyn, dyn.st, Discretizer(dyn.st), [(1.0, h)], rule=rule)
        tr = pd(1.0, h)
        Phi, Qd = exact(dyn, 1.0, h)
        errs.append(np.array([np.abs(tr.phi() - Phi).max(), np.abs(tr.qd() - Qd).max()]))
    ratio = errs[0] / errs[1]
    assert np.all((0.7 * 2.0 ** (order + 1) < ratio) & (ratio < 1.5 * 2.0 ** (order + 1))), (errs, ratio)
    if rule == "magnus6":
        assert errs[1].max() < 1e-9


@pytest.mark.parametrize("rule", ["magnus4", "magnus6"])
def test_series_and_expm_agree_under_magnus(rng, rule):
    """The compiled kernel with the Magnus step's C-D noise block equals the Van Loan
    reference of the same effective model (and a step outside the plan too)."""
    dyn = Rotating(rng)
    plan = [(0.5 * k, 0.5) for k in range(6)] + [(3.0, 1.0)]
    fast = PlannedDiscretizer(dyn, dyn.st, Discretizer(dyn.st), plan, rule=rule, window=4)
    ref = PlannedDiscretizer(dyn, dyn.st, Discretizer(dyn.st), plan, rule=rule, method="expm")
    for t, h in plan + [(4.1, 0.3)]:
        a, b = fast(t, h), ref(t, h)
        assert np.abs(a.phi() - b.phi()).max() <= 1e-12 * np.abs(b.phi()).max()
        assert np.abs(a.qd() - b.qd()).max() <= 1e-12 * np.abs(b.qd()).max()
        L, S, rest, sd = a.noise_sqrt()  # the stacked noise roots of the window
        Qd = a.qd()
        assert np.allclose(L @ L.T, Qd[np.ix_(S, S)], rtol=0, atol=1e-12 * np.abs(Qd).max())


def test_fighter_step_halving_by_rule():
    """ln93-fighter, alignment + 220 s of flight (the largest difference of the whole flight
    is at 620 s): halving the 1 s step moves the outputs by 1.1e-1 under the midpoint rule,
    3.0e-3 under the fourth-order and 5.8e-5 under the sixth-order Magnus step
    (docs/benchmarks.md has the whole flight)."""
    def max_rel(a, b):
        pairs = [(a.sigma_filter, b.sigma_filter)] + [(a.derived[k][1], b.derived[k][1]) for k in b.derived]
        return max(float(np.max(np.abs(x - y) / np.maximum(np.abs(y), 1e-300))) for x, y in pairs)

    sc = navsofe.load_scenario("ln93-fighter")
    out = {}
    for rule in ("midpoint", "magnus4", "magnus6"):
        for dt in (1.0, 0.5):
            p = sc.problem()
            p.t_end = p.t0 + 700.0
            p.time_rule = rule
            p.dt = dt
            out[rule, dt] = run_covariance(p)
    assert max_rel(out["midpoint", 1.0], out["midpoint", 0.5]) > 3e-2
    assert max_rel(out["magnus4", 1.0], out["magnus4", 0.5]) < 6e-3
    assert max_rel(out["magnus6", 1.0], out["magnus6", 0.5]) < 1.2e-4


def test_unknown_time_rule_is_refused():
    p = navsofe.load_scenario("demo").problem()
    p.time_rule = "euler"
    with pytest.raises(ValueError, match="time_rule"):
        run_covariance(p)
