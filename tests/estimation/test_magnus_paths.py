"""Which covariance path runs a Magnus time rule, and that the rule converges at its order there.

A Magnus step's Qd is not positive semi-definite (the commutator terms of its effective noise),
so the U-D carried kernel, which adds Qd as positive rank-one terms, cannot take it; the event
loop (P as a matrix, U-D factors at the updates) and the covariance form take Qd as it is.
"""

import numpy as np
import pytest

import navsofe
from navsofe.errors import UserError
from navsofe.estimation._kernels import HAVE_NUMBA
from navsofe.estimation.batch_discretize import PlannedDiscretizer
from navsofe.estimation.covariance import choose_path, run_covariance
from navsofe.estimation.discretize import Discretizer
from navsofe.estimation.problem import Prepared


@pytest.fixture(scope="module")
def fighter():
    return navsofe.load_scenario("ln93-fighter")


def _run(sc, rule, dt, t_flight, **filt):
    p = sc.problem()
    p.t_end = p.t0 + 480.0 + t_flight
    p.time_rule, p.dt = rule, dt
    for k, v in filt.items():
        setattr(p.filter, k, v)
    return run_covariance(p)


def _max_rel(a, b):
    return float(np.max(np.abs(a.sigma_filter - b.sigma_filter) / np.maximum(np.abs(b.sigma_filter), 1e-300)))


def test_magnus_qd_is_indefinite_so_ud_runs_the_event_loop(fighter):
    """On the runway (564 s) the sixth-order step's Qd has a correlation-scaled eigenvalue of
    -4.6e-3 at 1 s (down to -8.7e-3 in the climb); ``auto`` then runs the event loop and
    ``ud-carried`` is refused."""
    p = fighter.problem()
    p.time_rule = "magnus6"
    prep = Prepared(p)
    tr = PlannedDiscretizer(p.truth.dynamics, prep.st, prep.disc_t, [(564.0, 1.0)], rule="magnus6")(564.0, 1.0)
    Q = tr.qd()
    S = np.flatnonzero(np.diag(Q) > 0)
    s = np.sqrt(np.diag(Q)[S])
    assert np.linalg.eigvalsh(Q[np.ix_(S, S)] / np.outer(s, s)).min() < -1e-3
    assert choose_path(p) == "event-loop"
    with pytest.raises(UserError, match="ud-carried"):
        choose_path(p, "ud-carried")
    p.time_rule = "midpoint"
    assert choose_path(p) == ("ud-carried" if HAVE_NUMBA else "event-loop")


def test_magnus6_converges_at_short_steps(fighter):
    """Alignment + 100 s of flight (the take-off, where the vertical gains k1-k4 move): the
    sixth-order rule at 1/4 s and 1/16 s agree to 1e-8 (on the U-D carried kernel, whose noise
    factors dropped the negative part of Qd, they differed by 2.8e-5), and the event loop
    equals the covariance form."""
    # without numba (the NumPy event loop, about 1 ms a step) a coarser pair: 1/2 s and 1/4 s
    dt, fine_dt, tol = (0.25, 0.0625, 1e-8) if HAVE_NUMBA else (0.5, 0.25, 2e-6)
    quarter = _run(fighter, "magnus6", dt, 100.0)
    fine = _run(fighter, "magnus6", fine_dt, 100.0, update="joseph")  # the compiled covariance form
    assert _max_rel(quarter, fine) < tol
    joseph = _run(fighter, "magnus6", dt, 100.0, update="joseph")
    assert _max_rel(quarter, joseph) < 1e-9


def test_magnus6_reference_discretisation(fighter):
    """``discretization = "expm"`` runs the Magnus rule too (the Van Loan exponential of the
    same effective model per step), equal to the compiled kernel."""
    fast = _run(fighter, "magnus6", 1.0, 110.0)
    p = fighter.problem()
    p.t_end = p.t0 + 590.0
    p.time_rule, p.discretization = "magnus6", "expm"
    ref = run_covariance(p)
    assert _max_rel(fast, ref) < 1e-9
    p.time_rule = "midpoint"
    assert _max_rel(run_covariance(p), ref) > 1e-3


def test_three_sixth_order_substeps(rng):
    """``"magnus6x3"``: one step is three ``"magnus6"`` sub-steps composed (Phi_3 Phi_2 Phi_1,
    Qd = Phi_3 (Phi_2 Qd_1 Phi_2^T + Qd_2) Phi_3^T + Qd_3), on the kernel and on the reference."""
    from test_magnus import Rotating

    dyn = Rotating(rng)
    t, h = 0.7, 0.9
    for method in ("series", "expm"):
        x3 = PlannedDiscretizer(dyn, dyn.st, Discretizer(dyn.st), [(t, h)], rule="magnus6x3", method=method)(t, h)
        subs = [(t + i * h / 3, h / 3) for i in range(3)]
        m6 = PlannedDiscretizer(dyn, dyn.st, Discretizer(dyn.st), subs, rule="magnus6", method=method)
        Phi, Qd = np.eye(dyn.st.n), np.zeros((dyn.st.n, dyn.st.n))
        for s, hs in subs:
            tr = m6(s, hs)
            Phi, Qd = tr.phi() @ Phi, tr.phi() @ Qd @ tr.phi().T + tr.qd()
        assert np.abs(x3.phi() - Phi).max() <= 1e-13 * np.abs(Phi).max()
        assert np.abs(x3.qd() - Qd).max() <= 1e-13 * np.abs(Qd).max()


def test_fighter_step_halving_under_three_substeps(fighter):
    """Alignment + 160 s of flight (the take-off and the first level-off, where the baro-damped
    vertical channel's gains move within a step and the midpoint rule's halving changes 1.1e-1):
    under ``"magnus6x3"`` halving the 1 s step changes every output by less than 1e-6 (8.8e-8
    measured, at dS4 620 s; the whole flight in benchmarks/time_varying.py)."""
    one = _run(fighter, "magnus6x3", 1.0, 160.0, update="joseph")
    half = _run(fighter, "magnus6x3", 0.5, 160.0, update="joseph")
    assert _max_rel(half, one) < 1e-6
    for k in one.derived:
        assert np.max(np.abs(half.derived[k][1] - one.derived[k][1]) / np.abs(one.derived[k][1]).clip(1e-300)) < 1e-6
