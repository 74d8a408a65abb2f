"""Error budget by source against independent computations.

* the contributions sum to the true variance of the nominal covariance run (1e-9 relative,
  every time, every state and derived output), matched and mismatched filters;
* a contribution equals a separate covariance run (the engine's mismatched path) whose truth
  has only that source switched on and whose filter is the nominal one (so the same gains);
* a contribution agrees with a Monte Carlo of that one source (chi-square bounds).
"""

import copy

import numpy as np
import pytest
from scipy import stats
from test_covariance import SPEC

from navsofe.estimation.budget import make_sources, run_budget
from navsofe.estimation.covariance import run_covariance
from navsofe.estimation.montecarlo import combine_blocks, run_block
from navsofe.estimation.problem import FilterDesign, Prepared, Problem
from navsofe.estimation.system import Dynamics, Measurement, System
from navsofe.scenarios.loader import build_scenario


def _scenario(matched: bool):
    spec = copy.deepcopy(SPEC)
    if matched:
        del spec["filter"]
    return build_scenario(spec, source="budget.toml")


def _sources(problem):
    g = list(problem.truth.dynamics.states.groups)
    names = list(problem.truth.dynamics.states.names)
    # one group per truth state (the lti model puts them all in one group)
    return make_sources(problem, names, names) if len(set(g)) == 1 else make_sources(problem, g, g)


@pytest.mark.parametrize("matched, update", [(True, "ud"), (True, "joseph"), (False, "ud")])
def test_sum_over_sources_is_the_true_variance(matched, update):
    """(ud, matched): the gains of the compiled U-D run; (joseph): the event loop's filter."""
    sc = _scenario(matched)
    sc.filter.update = update
    prob = sc.problem()
    src = _sources(prob)
    kinds = {s.kind for s in src}
    assert kinds == {"initial", "process", "measurement"}
    res = run_budget(prob, src)
    nom = run_covariance(prob)
    total = res.budget.sum(axis=2)
    assert np.all(res.budget >= -1e-12 * total[..., None])
    np.testing.assert_allclose(total, nom.sigma_true**2, rtol=1e-9, atol=0)
    np.testing.assert_allclose(res.sigma_true, nom.sigma_true, rtol=1e-10)
    np.testing.assert_allclose(res.sigma_filter, nom.sigma_filter, rtol=1e-10)
    for name, (_unit, c) in res.derived.items():
        np.testing.assert_allclose(c.sum(axis=1), nom.derived[name][1] ** 2, rtol=1e-9)


class _OnlyDynamics(Dynamics):
    """The truth dynamics with only the initial errors of ``p0_states`` and the process noise
    of ``q_states`` switched on (written here, independently of the budget engine)."""

    def __init__(self, base, p0_states=(), q_states=()):
        self.base = base
        self.states = base.states
        self.time_invariant = base.time_invariant
        n = len(base.states)
        self.mp = np.zeros(n, bool)
        self.mp[list(p0_states)] = True
        self.mq = np.zeros(n, bool)
        self.mq[list(q_states)] = True

    def matrices(self, t):
        F, Q = self.base.matrices(t)
        return F, np.where(np.outer(self.mq, self.mq), Q, 0.0)

    def initial_covariance(self):
        return np.where(np.outer(self.mp, self.mp), self.base.initial_covariance(), 0.0)

    def derived_outputs(self, t):
        return self.base.derived_outputs(t)


class _Silent(Measurement):
    """A truth measurement with its noise switched off (or on)."""

    def __init__(self, base, on):
        self.base, self.on = base, on
        self.name, self.schedule, self.unit, self.threshold = base.name, base.schedule, base.unit, base.threshold

    def components(self, t):
        return self.base.components(t)

    def h(self, x, t):
        return self.base.h(x, t)

    def jacobian(self, x, t):
        return self.base.jacobian(x, t)

    def noise(self, t):
        R = np.atleast_2d(self.base.noise(t))
        return R if self.on else np.zeros_like(R)

    @property
    def linear(self):
        return self.base.linear


def _only(prob, source):
    """The problem whose truth has only ``source`` on, against the nominal filter (its own
    model and covariance, hence the nominal gains)."""
    truth = prob.truth
    p0 = source.states if source.kind == "initial" else ()
    q = source.states if source.kind == "process" else ()
    meas = [_Silent(m, source.kind == "measurement" and m.name == source.measurement) for m in truth.measurements]
    only = System(_OnlyDynamics(truth.dynamics, p0, q), meas)
    f = prob.filter
    design = FilterDesign(f.system, f.mapping, matched=False, update=f.update, dtype=f.dtype,
                          linearization="nominal", path="event-loop")
    return Problem(only, design, prob.t0, prob.t_end, prob.dt, prob.output_interval, prob.measurement_names,
                   name="only", merge_steps=prob.merge_steps)


@pytest.mark.parametrize("matched", [True, False])
def test_each_contribution_equals_a_run_with_only_that_source(matched):
    sc = _scenario(matched)
    prob = sc.problem()
    src = _sources(prob)
    res = run_budget(prob, src)
    for j, s in enumerate(src):
        one = run_covariance(_only(prob, s))
        ref = one.sigma_true**2
        scale = res.budget.sum(axis=2)
        np.testing.assert_allclose(res.budget[:, :, j], ref, rtol=1e-8, atol=1e-10 * scale.max(), err_msg=s.label)


def test_one_source_agrees_with_a_monte_carlo():
    """Monte Carlo with only the range noise on (and the nominal gains): the ensemble variance
    of every state lies within the chi-square 99 % interval of the budget's contribution at
    >= 95 % of the output times."""
    sc = _scenario(True)
    prob = sc.problem()
    src = _sources(prob)
    res = run_budget(prob, src)
    j = next(i for i, s in enumerate(src) if s.label == "measurement:range")
    one = _only(prob, src[j])
    prep = Prepared(one)
    n = 1000
    blocks = [run_block(one, 77, range(a, a + 500), b, prep) for b, a in enumerate(range(0, n, 500))]
    mc = combine_blocks(prep, blocks)
    var = (mc.error_std**2 * (n - 1) + mc.error_mean**2 * n) / n
    s2 = res.budget[:, :, j]
    ok = s2 > 0
    lo = stats.chi2.ppf(0.005, n) / n * s2
    hi = stats.chi2.ppf(0.995, n) / n * s2
    inside = (var >= lo) & (var <= hi)
    assert inside[ok].mean() >= 0.95, inside[ok].mean()


def test_correlated_groups_are_merged():
    spec = copy.deepcopy(SPEC)
    del spec["filter"]
    sc = build_scenario(spec, source="budget.toml")
    prob = sc.problem()
    names = list(prob.truth.dynamics.states.names)
    base = prob.truth.dynamics
    P0 = base.initial_covariance()
    P0[0, 1] = P0[1, 0] = 0.5 * np.sqrt(P0[0, 0] * P0[1, 1])  # pos and vel correlated initially

    class Corr(_OnlyDynamics):
        def initial_covariance(self):
            return P0.copy()

    prob.truth = System(Corr(base, range(5), range(5)), prob.truth.measurements)
    src = make_sources(prob, names, names)
    labels = [s.label for s in src]
    assert "initial:pos+vel" in labels
    assert "process:vel" in labels and "process:pos" not in labels  # pos has no noise
