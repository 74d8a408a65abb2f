"""The step axis of the series kernel split over threads gives the same numbers bit for bit."""

import numpy as np
from structured_models import structured_model

from navsofe.estimation import kernel_threads
from navsofe.estimation.batch_discretize import discretize_batch
from navsofe.estimation.discretize import Structure


def test_threads_give_identical_transitions(rng, monkeypatch):
    F0, Q0 = structured_model(rng, n=40, nc=8)
    st = Structure.detect(F0, Q0)
    K = 101
    F = np.repeat(F0[None], K, axis=0)
    F[:, F0 != 0] *= 1.0 + 0.3 * rng.standard_normal((K, np.count_nonzero(F0)))
    h = 0.2 + rng.random(K)
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "1")
    one = discretize_batch(F, Q0, h, st)
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "3")
    assert kernel_threads.kernel_threads(K) == 3
    three = discretize_batch(F, Q0, h, st)
    for name in ("phi_cc", "phi_cd", "lam", "qd_cc", "qd_cd", "qd_dd"):
        assert np.array_equal(getattr(one, name), getattr(three, name)), name


def test_thread_count_rules(monkeypatch):
    monkeypatch.delenv("NAVSOFE_KERNEL_THREADS", raising=False)
    assert kernel_threads.kernel_threads(kernel_threads.MIN_STEPS_PER_THREAD - 1) == 1
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "bad")
    assert kernel_threads.kernel_threads(1000) == 1
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "2")
    assert kernel_threads.kernel_threads(1000) == 2


def test_a_forked_child_makes_its_own_pool(rng, monkeypatch):
    """A Monte Carlo worker forked after the parent used its pool (threads forced by the
    environment) runs the kernel in its own threads instead of waiting on the parent's."""
    import multiprocessing

    F0, Q0 = structured_model(rng, n=20, nc=5)
    st = Structure.detect(F0, Q0)
    F = np.repeat(F0[None], 64, axis=0)
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "2")
    parent = discretize_batch(F, Q0, 0.5, st)
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        child = pool.apply_async(discretize_batch, (F, Q0, 0.5, st)).get(timeout=120)
    assert np.array_equal(child.qd_cc, parent.qd_cc)


def _assert_prefetch_changes_nothing(monkeypatch, dyn, st, disc_t, plan, **kw) -> None:
    """The plan's transitions one window at a time (one kernel thread) and with the next window
    discretised in the background (two): the background thread runs only with two, and the
    transitions are equal bit for bit."""
    from navsofe.estimation.batch_discretize import PlannedDiscretizer

    got = {}
    for env in ("1", "2"):
        monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", env)
        pd = PlannedDiscretizer(dyn, st, disc_t, plan, **kw)
        trs, ahead = [], 0
        for t, h in plan.tolist():
            trs.append(pd(t, h))
            ahead += pd._ahead is not None
        assert (ahead > 0) == (env == "2")
        got[env] = trs
    for a, b in zip(got["1"], got["2"], strict=True):
        assert np.array_equal(a.phi(), b.phi()) and np.array_equal(a.qd(), b.qd())


def test_prefetched_windows_are_the_same_transitions(monkeypatch):
    """``ln93-fighter`` (``pure_entries``), 200 steps of the climb at 2390 s in windows of 32:
    with the next window discretised in the background thread the transitions equal those
    computed one window at a time, bit for bit, under the midpoint and the adaptive rule."""
    import navsofe
    from navsofe.estimation.problem import Prepared

    p = navsofe.load_scenario("ln93-fighter").problem()
    prep = Prepared(p)
    dyn, st = p.truth.dynamics, prep.st
    assert dyn.pure_entries
    plan = np.array([(t, 1.0) for t in np.arange(2300.0, 2500.0)])
    for rule in ("midpoint", "adaptive"):
        _assert_prefetch_changes_nothing(monkeypatch, dyn, st, prep.disc_t, plan, window=32, rule=rule)


def test_gps_ins_truth_prefetches_the_same_transitions(monkeypatch):
    """``gps-ins-fighter``'s truth (LN-93 and the GPS error model side by side, no couplings)
    declares ``pure_entries``, so its windows are discretised ahead too: 64 steps of the flight
    in windows of 16, bit for bit equal with and without the background thread; a composite
    with couplings does not declare it (its F comes from ``matrices()``, whose Qc is cached)."""
    import navsofe
    from navsofe.estimation.problem import Prepared
    from navsofe.models.base import CompositeDynamics

    p = navsofe.load_scenario("gps-ins-fighter").problem()
    prep = Prepared(p)
    dyn, st = p.truth.dynamics, prep.st
    assert dyn.pure_entries and all(part.pure_entries for part in dyn.parts)
    assert not CompositeDynamics(dyn.parts, couplings={(0, 1): lambda t: 0.0}).pure_entries
    plan = np.array([(t, 2.0) for t in np.arange(2300.0, 2428.0, 2.0)])
    _assert_prefetch_changes_nothing(monkeypatch, dyn, st, prep.disc_t, plan, window=16)


def test_a_retuned_reduced_filter_prefetches_the_same_transitions(monkeypatch):
    """``gps-ins-fighter-compact``'s filter (kept truth states with added Q and combination
    states: its own discretisation) has the truth's ``pure_entries``, so its windows are
    discretised ahead too: 32 steps of the flight in windows of 8, bit for bit equal."""
    import navsofe
    from navsofe.estimation.problem import Prepared

    p = navsofe.load_scenario("gps-ins-fighter-compact").problem()
    prep = Prepared(p)
    dyn = p.filter.system.dynamics
    assert dyn.pure_entries and dyn.base.pure_entries and prep.shared is None
    plan = np.array([(t, 1.0) for t in np.arange(2300.0, 2332.0)])
    _assert_prefetch_changes_nothing(monkeypatch, dyn, prep.sf, prep.disc_f, plan, window=8)
