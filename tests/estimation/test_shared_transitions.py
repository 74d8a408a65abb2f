"""A reduced filter's transitions cut from the truth's (estimation/shared_transitions.py) against
the filter's own discretisation: the line-of-sight design (kept states plus random-walk
combination states) static and on the fighter flight; a retuned filter is not shared."""

from __future__ import annotations

import numpy as np

from navsofe.estimation.batch_discretize import PlannedDiscretizer
from navsofe.estimation.discretize import discretize
from navsofe.estimation.problem import Prepared
from navsofe.scenarios.loader import load_scenario

BLOCKS = ("phi_cc", "phi_cd", "lam", "qd_cc", "qd_cd", "qd_dd")


def _assert_same(a, b, rtol):
    for name in BLOCKS:
        x, y = getattr(a, name), getattr(b, name)
        scale = max(float(np.max(np.abs(y))), 1e-300) if y.size else 1.0
        assert float(np.max(np.abs(x - y), initial=0.0)) <= rtol * scale, name


def test_static_los_filter_transitions_equal_its_own_van_loan():
    p = load_scenario("gps-ins-static-reduced-los").problem()
    p.t_end = 40.0
    prep = Prepared(p)
    assert prep.shared is not None
    fdyn = p.filter.system.dynamics
    for ts, h in prep.step_plan()[:10]:
        tr_f = prep.transitions(ts, h)[1]
        F, Q = fdyn.matrices(ts + 0.5 * h)
        _assert_same(tr_f, discretize(F, Q, h, prep.sf), 1e-12)


def test_fighter_los_filter_transitions_equal_its_own_planned_discretisation():
    p = load_scenario("gps-ins-fighter-reduced-los").problem()
    p.t0, p.t_end = 1500.0, 1508.0  # in the manoeuvres: F changes at every step
    prep = Prepared(p)
    assert prep.shared is not None
    plan = prep.step_plan()
    own = PlannedDiscretizer(p.filter.system.dynamics, prep.sf, prep.disc_f, plan, rule=p.time_rule,
                             method=p.discretization)
    for ts, h in plan:
        _assert_same(prep.transitions(ts, h)[1], own(ts, h), 1e-12)


def test_a_retuned_filter_keeps_its_own_discretisation():
    p = load_scenario("gps-ins-static-compact").problem()  # added Q on the velocity errors
    assert Prepared(p).shared is None


def test_a_batch_cut_at_once_equals_its_steps_cut_one_by_one():
    """The fighter's truth steps come from TransitionBatch: the filter's arrays of the whole
    batch, gathered on its first step, equal those of each step cut on its own (bit for bit),
    flags included, and a stack of them slices the cut arrays."""
    from navsofe.estimation.batch_discretize import TransitionBatch, stack_transitions
    from navsofe.estimation.discretize import Transition

    p = load_scenario("gps-ins-fighter-reduced-los").problem()
    p.t0, p.t_end = 1500.0, 1520.0
    prep = Prepared(p)
    plan = prep.step_plan()[:12]
    steps = [prep.transitions(ts, h)[0] for ts, h in plan]
    batch = TransitionBatch(steps[0].nc, *(np.array([getattr(tr, name) for tr in steps]) for name in BLOCKS))
    truth = batch.transitions()  # as the planned discretiser gives them (also without numba)
    cut = [prep.shared(tr, h) for tr, (_ts, h) in zip(truth, plan, strict=True)]
    for tr, f, (_ts, h) in zip(truth, cut, plan, strict=True):
        alone = Transition(tr.nc, tr.phi_cc, tr.phi_cd, tr.lam, tr.qd_cc, tr.qd_cd, tr.qd_dd)  # no batch row
        ref = prep.shared(alone, h)
        for name in BLOCKS:
            np.testing.assert_array_equal(getattr(f, name), getattr(ref, name))
        assert (f.has_cd, f.has_qcd) == (ref.has_cd, ref.has_qcd)
    np.testing.assert_array_equal(stack_transitions(cut, "lam"), np.array([f.lam for f in cut]))
