"""The adaptive rule in time (``time_rule = "adaptive"``, :mod:`navsofe.estimation.adaptive_rule`):
the midpoint rule on still steps, three sixth-order Magnus sub-steps where F moves, Qd projected
positive semi-definite so that the U-D carried kernel runs it."""

import numpy as np
import pytest

import navsofe
from navsofe.estimation import adaptive_rule
from navsofe.estimation._kernels import HAVE_NUMBA
from navsofe.estimation.batch_discretize import PlannedDiscretizer, blocks_from_entries
from navsofe.estimation.covariance import choose_path, run_covariance
from navsofe.estimation.problem import Prepared


@pytest.fixture(scope="module")
def fighter():
    return navsofe.load_scenario("ln93-fighter")


def _run(sc, rule, dt, t_flight, method="series"):
    p = sc.problem()
    p.t_end = p.t0 + 480.0 + t_flight
    p.time_rule, p.dt, p.discretization = rule, dt, method
    return run_covariance(p)


def _worst(a, b) -> float:
    """Largest relative difference over the filter sigmas, every derived output and the
    residual sigmas."""
    pairs = [(a.sigma_filter, b.sigma_filter), (a.residual_sigma, b.residual_sigma)]
    pairs += [(a.derived[k][1], b.derived[k][1]) for k in b.derived]
    return max(float(np.max(np.abs(x - y) / np.maximum(np.abs(y), 1e-300))) for x, y in pairs)


def _corr_min_eig(tr) -> float:
    """Smallest eigenvalue of the correlation-scaled Qd of a transition (its nonzero part)."""
    Q = tr.qd()
    S = np.flatnonzero(np.diag(Q) > 0)
    s = np.sqrt(np.diag(Q)[S])
    return float(np.linalg.eigvalsh(Q[np.ix_(S, S)] / np.outer(s, s)).min())


def test_projection_is_the_nearest_psd_schur_complement(rng):
    """An indefinite Qd becomes positive definite (Schur complement of the drivers' diagonal
    block with eigenvalues >= the floor, correlation scale) no farther from the exact Schur
    complement than twice the input's, with Q_cd and the drivers' variances kept; a positive
    definite Qd is left as it is."""
    c, nd = 5, 3
    cd = rng.standard_normal((c, nd))
    cd[:, 2] = 0.0  # a driver not correlated with C
    dd = np.array([2.0, 0.5, 0.7])
    Y = rng.standard_normal((c, 2))
    S0 = Y @ Y.T  # the exact Schur complement, singular
    G = (cd / dd) @ cd.T
    E = rng.standard_normal((c, c))
    d0 = np.sqrt(np.diag(S0 + G))
    cc = S0 + G + 0.05 * (E + E.T) * np.outer(d0, d0)
    cc = 0.5 * (cc + cc.T)
    Q = np.block([[cc, cd], [cd.T, np.diag(dd)]])
    assert np.linalg.eigvalsh(Q).min() < 0
    a, b, e = cc[None].copy(), cd[None].copy(), dd[None].copy()
    adaptive_rule.project_psd(a, b, e)
    assert np.array_equal(b[0], cd) and np.array_equal(e[0], dd)
    S = a[0] - G
    dn = np.sqrt(np.diag(cc))  # the scale of the projection: the input's Q_cc
    assert np.linalg.eigvalsh(S / np.outer(dn, dn)).min() >= adaptive_rule.PSD_FLOOR * (1 - 1e-6)
    assert np.linalg.eigvalsh(np.block([[a[0], cd], [cd.T, np.diag(dd)]])).min() > 0
    assert np.linalg.norm((S - S0) / np.outer(dn, dn)) <= 2 * np.linalg.norm((cc - G - S0) / np.outer(dn, dn))
    good = (S0 + np.eye(c) + G)[None]
    before = good.copy()
    adaptive_rule.project_psd(good, cd[None].copy(), dd[None].copy())
    assert np.array_equal(good, before)


def test_moving_steps_are_the_climbs_and_level_offs(fighter):
    """On ``ln93-fighter`` around the climb at 2390 s: the steps where the vertical gains move
    (2390-2407 s, where the midpoint rule's local error is 2e-4 to 3e-1 of P, and their two
    neighbours) take three Magnus sub-steps, whose Qd is positive definite after the projection
    where the plain Magnus step's is not; the level flight around them (local error 1e-12) takes
    the midpoint rule."""
    p = fighter.problem()
    prep = Prepared(p)
    dyn, st = p.truth.dynamics, prep.st
    plan = np.array([(t, 1.0) for t in np.arange(2380.0, 2416.0)])
    move, _mid = adaptive_rule.moving_mask(dyn, st, plan, adaptive_rule.motion_scales(dyn, st, plan))
    assert set(np.arange(2390.0, 2408.0)) <= set(plan[move, 0]) <= set(np.arange(2389.0, 2409.0))
    ad, mid, x3 = (PlannedDiscretizer(dyn, st, prep.disc_t, plan, rule=r) for r in ("adaptive", "midpoint", "magnus6x3"))
    for (t, h), moving in zip(plan.tolist(), move.tolist(), strict=True):
        a, ref = ad(t, h), (x3 if moving else mid)(t, h)
        assert np.allclose(a.phi(), ref.phi(), rtol=0, atol=1e-13 * np.abs(ref.phi()).max())
        if moving:
            assert _corr_min_eig(a) > 0.0
        else:
            assert np.allclose(a.qd(), ref.qd(), rtol=0, atol=1e-13 * np.abs(ref.qd()).max())
    m6 = PlannedDiscretizer(dyn, st, prep.disc_t, plan, rule="magnus6")
    assert min(_corr_min_eig(m6(t, h)) for t, h in plan[move].tolist()) < 0.0


def test_fighter_step_halving_under_the_adaptive_rule(fighter):
    """Alignment + 330 s of flight (the take-off, the climb and two level-offs, where the
    baro-damped vertical channel's gains k1-k4 move within a step and halving the midpoint
    rule's step changes 1e-1): under ``"adaptive"`` halving the 1 s step changes every output
    by less than 1e-6 (9e-8 measured; the whole flight in benchmarks/time_varying.py), on the
    U-D carried kernel."""
    flight = 330.0 if HAVE_NUMBA else 160.0  # without numba: the take-off and the first level-off
    one = _run(fighter, "adaptive", 1.0, flight)
    half = _run(fighter, "adaptive", 0.5, flight)
    assert _worst(half, one) < 1e-6
    assert _worst(_run(fighter, "midpoint", 1.0, flight), one) > 1e-2
    p = fighter.problem()
    p.time_rule = "adaptive"
    assert choose_path(p) == ("ud-carried" if HAVE_NUMBA else "event-loop")


def test_adaptive_reference_discretisation(fighter):
    """``discretization = "expm"`` of the same rule (the Van Loan exponential of each step's or
    sub-step's model, the same moving steps, the same projection) equals the compiled kernel."""
    fast = _run(fighter, "adaptive", 1.0, 110.0)
    ref = _run(fighter, "adaptive", 1.0, 110.0, method="expm")
    assert _worst(fast, ref) < 1e-10


def test_motion_test_on_consecutive_knots_equals_the_general_form(fighter):
    """The differences taken once per knot (a regular plan) pick the same moving steps as the
    four knots gathered per step; a plan whose knots are not consecutive takes the general
    form."""
    p = fighter.problem()
    prep = Prepared(p)
    dyn, st = p.truth.dynamics, prep.st
    for plan in (np.array([(t, 1.0) for t in np.arange(2370.0, 2480.0)]),
                 np.array([(t, 0.5) for t in np.arange(3600.0, 3640.0, 0.5)])):
        scales = adaptive_rule.motion_scales(dyn, st, plan)
        move, _mid = adaptive_rule.moving_mask(dyn, st, plan, scales)
        uniq, back = adaptive_rule.motion_times(plan)
        knots = blocks_from_entries(dyn.entries_at(uniq), st)
        ref = adaptive_rule.moving_steps([tuple(x[back[j]] for x in knots[:2]) for j in range(4)], plan[:, 1],
                                         *scales)
        assert np.array_equal(move, ref) and move.any() and not move.all()
    odd = np.array([(0.0, 1.0), (1.0, 0.25), (1.25, 1.0)]) + 2390.0
    move, mid = adaptive_rule.moving_mask(dyn, st, odd, adaptive_rule.motion_scales(dyn, st, odd))
    assert move.shape == (3,) and mid[0].shape[0] == 3
