"""The compiled matched covariance analysis against independent computations.

* its pieces (block U-D time update with Agee-Turner noise terms, Thornton MWGS, sparse
  Bierman update) against dense Phi P Phi^T + Qd and the Joseph form;
* whole runs against the NumPy event loop (path ``"event-loop"``), which propagates dense
  blocks and re-factors P at every update epoch, on a random navigation-like model, on the
  115-state GPS/INS scenario (time-varying F and H, channel resets) and in single precision.
"""

import numpy as np
import pytest
from structured_models import structured_model

import navsofe
from navsofe.estimation import compiled_covariance
from navsofe.estimation._kernels import HAVE_NUMBA
from navsofe.estimation.covariance import _run_covariance, run_covariance
from navsofe.estimation.discretize import Structure, discretize
from navsofe.estimation.problem import FilterDesign, Problem
from navsofe.estimation.system import Schedule, State, StateSpace, System
from navsofe.models.base import LinearMeasurement, LinearTimeInvariant

# numba is a declared dependency. Under NAVSOFE_NO_NUMBA=1 (the NumPy-only mode) the compiled loop
# does not exist and run_covariance runs the event loop: only the tests of the compiled loop skip;
# Thornton's MWGS (a plain Python loop there), single precision, the extended-precision yardstick
# and the decaying state run on the event loop.
compiled_only = pytest.mark.skipif(not HAVE_NUMBA, reason="NAVSOFE_NO_NUMBA=1: no compiled loop to test")


def _random_ud(rng, n):
    U = np.triu(rng.standard_normal((n, n)) * 0.3, 1) + np.eye(n)
    d = rng.random(n) + 0.1
    return U, d


@compiled_only
def test_agee_turner_rank_one_update(rng):
    from navsofe.estimation._matched_kernels import _agee_turner

    n = 30
    U, d = _random_ud(rng, n)
    for last in (0, 7, n - 1):
        a = np.zeros(n)
        a[: last + 1] = rng.standard_normal(last + 1)
        P = (U * d) @ U.T + 2.5 * np.outer(a, a)
        L, d2 = U.T.copy(), d.copy()
        _agee_turner(L, d2, a.copy(), 2.5, last)
        P2 = (L.T * d2) @ L
        assert np.allclose(np.tril(L, -1).T, np.triu(L.T, 1))
        assert np.max(np.abs(P2 - P)) < 1e-12 * np.max(np.abs(P))


def test_mwgs_block(rng):
    from navsofe.estimation._kernels import mwgs as _mwgs_block

    W = rng.standard_normal((12, 12))
    dw = rng.random(12)
    U, d = np.zeros((12, 12)), np.zeros(12)
    ref = (W * dw) @ W.T
    _mwgs_block(W.copy(), dw, U, d)
    assert np.allclose(np.tril(U, -1), 0) and np.allclose(np.diagonal(U), 1)
    assert np.max(np.abs((U * d) @ U.T - ref)) < 1e-12 * np.max(np.abs(ref))


@compiled_only
def test_block_ud_time_update_equals_dense_propagation(rng):
    """One U-D time update in kernel order equals Phi P Phi^T + Qd, with noisy drivers,
    quiet drivers, Markov states and biases; then a sparse Bierman update equals Joseph."""
    from navsofe.estimation._kernels import bierman_rows as _bierman_rows
    from navsofe.estimation._matched_kernels import _ud_time_update
    from navsofe.estimation.ud import joseph_update, ud_factor

    n = 50
    F, Q = structured_model(rng, n=n, nc=8)
    st = Structure.detect(F, Q)
    tr = discretize(F, Q, 2.0, st)
    c = st.nc
    # kernel order: noisy D states first
    noisy = np.diagonal(st.permute(Q))[c:] != 0
    p = np.concatenate([np.flatnonzero(noisy), np.flatnonzero(~noisy)])
    q = np.concatenate([np.arange(c), c + p])
    chunk = compiled_covariance._Chunk(np.float64, c, p)
    chunk.add_transition(tr)
    phi_cc, phi_drv, drv, lam, ilam, S, G, g, nS = chunk.tables_arrays(ud=True)

    A = rng.standard_normal((n, n))
    P = A @ A.T / n
    U, d = ud_factor(P)
    L = U.T.copy()
    _ud_time_update(L, d, c, phi_cc[0], phi_drv[0], drv[0], lam[0], ilam[0], S[0], G[0], g[0], nS[0], np.empty(n))
    Phi = tr.phi()[np.ix_(q, q)]
    Qd = tr.qd()[np.ix_(q, q)]
    ref = Phi @ P @ Phi.T + Qd
    got = (L.T * d) @ L
    assert np.max(np.abs(got - ref)) < 1e-11 * np.max(np.abs(ref))

    h = np.zeros(n)
    h[[0, 3, c + 2, n - 1]] = rng.standard_normal(4)
    s = _bierman_rows(L, d, h, 0.7, np.empty(n), np.empty(n), np.empty(n), np.empty(n, dtype=np.int64))
    Pj, _ = joseph_update(ref, h, 0.7)
    assert abs(s - (h @ ref @ h + 0.7)) < 1e-11 * s
    got = (L.T * d) @ L
    assert np.max(np.abs(got - Pj)) < 1e-11 * np.max(np.abs(Pj))


def _lti_problem(rng, n=60, nc=9, duration=400.0, dtype=np.float64, update="ud"):
    F, Q = structured_model(rng, n=n, nc=nc)
    P0 = np.diag(rng.random(n) + 0.05)
    P0[0, 0] = 1e8  # a badly scaled state, as the GPS clock is
    states = StateSpace([State(f"x{i}", "1") for i in range(n)])
    dyn = LinearTimeInvariant(states, F, Q, P0)
    H1 = np.zeros((3, n))
    H1[:, :4] = rng.standard_normal((3, 4))
    H1[:, 0] = 1.0
    H2 = np.zeros((1, n))
    H2[0, 5] = 1.0
    meas = [
        LinearMeasurement("a", H1, np.diag([1.0, 2.0, 0.5]), Schedule(period=10.0)),
        LinearMeasurement("b", H2, np.eye(1) * 0.01, Schedule(period=2.0)),
    ]
    system = System(dyn, meas)
    prob = Problem(system, FilterDesign(system, np.eye(n), matched=True), 0.0, duration, 1.0, 4.0)
    prob.filter.update = update
    prob.filter.dtype = dtype
    return prob


def _close(a, b, tol):
    scale = np.maximum(np.abs(b), 1e-12 * np.max(np.abs(b)))
    return np.max(np.abs(a - b) / scale) < tol


@compiled_only
@pytest.mark.parametrize("update", ["ud", "joseph"])
def test_compiled_equals_event_loop_lti(rng, update):
    prob = _lti_problem(rng, update=update)
    ref = _run_covariance(prob, path="event-loop")
    got = run_covariance(prob)
    assert _close(got.sigma_filter, ref.sigma_filter, 1e-8)
    assert _close(got.sigma_true, ref.sigma_true, 1e-8)
    assert _close(got.residual_sigma, ref.residual_sigma, 1e-8)
    assert np.max(np.abs(got.final["p_filter"] - ref.final["p_filter"])) < 1e-8 * np.max(np.abs(ref.final["p_filter"]))


def _extended_precision_reference(prob):
    """Dense Joseph-form covariance analysis in np.longdouble (64-bit mantissa), written
    here from the problem's F, Q, H, R: the yardstick for the float64 engines."""
    system = prob.truth
    n = len(system.states)
    F, Q = system.dynamics.matrices(0.0)
    tr = discretize(F, Q, 2.0, Structure.dense(n))
    Phi, Qd = tr.phi().astype(np.longdouble), tr.qd().astype(np.longdouble)
    P = system.dynamics.initial_covariance().astype(np.longdouble)
    rows = {m.name: (m.H_at(0.0).astype(np.longdouble), np.diagonal(m.noise(0.0)).astype(np.longdouble))
            for m in system.measurements}
    eye = np.eye(n, dtype=np.longdouble)
    sig = [np.sqrt(np.diagonal(P))]
    for k in range(1, int(prob.t_end / 2) + 1):
        P = Phi @ P @ Phi.T + Qd
        for name in (["a"] if (2 * k) % 10 == 0 else []) + ["b"]:
            H, R = rows[name]
            for h, r in zip(H, R, strict=True):
                u = P @ h
                gain = u / (h @ u + r)
                A = eye - np.outer(gain, h)
                P = A @ P @ A.T + np.outer(gain, gain) * r
        if (2 * k) % 4 == 0:
            sig.append(np.sqrt(np.diagonal(P)))
    return np.array(sig, dtype=float)


def test_compiled_ud_is_the_most_accurate(rng):
    """P0 = 1e8 on one state: every scalar update then cancels digits in covariance form.
    Against an extended-precision reference the compiled U-D run (factors never re-formed)
    is accurate to 1e-10 and better than the event loop, which re-forms P at each epoch (and
    is itself within 1e-6 of the reference: the part that runs without numba)."""
    prob = _lti_problem(rng, duration=200.0)
    ref = _extended_precision_reference(prob)
    err = {}
    for update in ("ud", "joseph"):
        prob.filter.update = update
        for compiled in (True, False) if HAVE_NUMBA else (False,):
            s = _run_covariance(prob, path=None if compiled else "event-loop").sigma_filter
            err[update, compiled] = np.max(np.abs(s / ref - 1))
    assert max(err["ud", False], err["joseph", False]) < 1e-6, err
    if HAVE_NUMBA:
        assert err["ud", True] < 1e-10
        assert err["ud", True] <= min(err.values())


def test_compiled_single_precision(rng):
    prob64 = _lti_problem(rng)
    ref = run_covariance(prob64)
    prob32 = _lti_problem(np.random.default_rng(12345), dtype=np.float32)
    got = run_covariance(prob32)
    assert _close(got.sigma_filter[-1], ref.sigma_filter[-1], 2e-3)


@compiled_only
def test_all_diagonal_and_all_coupled_models(rng):
    for nc in (0, None):
        n = 12
        if nc == 0:
            F = np.diag(-1.0 / (rng.random(n) * 100 + 1))
            Q = np.diag(rng.random(n))
        else:
            F = rng.standard_normal((n, n)) * 1e-2
            A = rng.standard_normal((n, n))
            Q = A @ A.T * 1e-3
        states = StateSpace([State(f"x{i}", "1") for i in range(n)])
        dyn = LinearTimeInvariant(states, F, Q, np.eye(n))
        H = np.zeros((2, n))
        H[0, 0] = H[1, 1] = H[1, 2] = 1.0
        system = System(dyn, [LinearMeasurement("m", H, np.eye(2), Schedule(period=3.0))])
        for update in ("ud", "joseph"):
            prob = Problem(system, FilterDesign(system, np.eye(n), matched=True, update=update), 0.0, 60.0, 1.0, 6.0)
            assert _close(run_covariance(prob).sigma_filter, _run_covariance(prob, path="event-loop").sigma_filter, 1e-9)


@compiled_only
def test_tiny_transition_hands_over_to_the_covariance_form(rng):
    """A Markov state with tau = 0.1 s over 100 s steps (exp(-1000) underflows): the U-D
    block update would divide by it, so the run goes on in covariance form, with the
    event loop's result."""
    n = 4
    F = np.zeros((n, n))
    F[0, 1] = 1.0
    F[2, 2] = -1.0 / 0.1
    F[3, 3] = -1e-3
    Q = np.diag([0.0, 1e-4, 1.0, 1e-2])
    states = StateSpace([State(f"x{i}", "1") for i in range(n)])
    dyn = LinearTimeInvariant(states, F, Q, np.eye(n))
    H = np.zeros((1, n))
    H[0, 0] = H[0, 2] = H[0, 3] = 1.0
    system = System(dyn, [LinearMeasurement("m", H, np.eye(1), Schedule(period=100.0))])
    prob = Problem(system, FilterDesign(system, np.eye(n), matched=True), 0.0, 1000.0, 1.0, 100.0)
    got = run_covariance(prob)
    assert "covariance form after" in got.form
    assert _close(got.sigma_filter, _run_covariance(prob, path="event-loop").sigma_filter, 1e-10)


@compiled_only
@pytest.mark.parametrize("update", ["ud", "joseph"])
def test_compiled_equals_event_loop_gps_ins(update):
    """115 states, time-varying LN-93 F and GPS H, a channel reset at 862 s, exactly-zero
    variances receiving noise below the smallest double."""
    sc = navsofe.load_scenario("gps-ins-static")
    prob = sc.problem()
    prob.t_end = 1300.0  # covers a reset (862 s) and the 1000-1200 s stretch where Agee-Turner underflows
    prob.filter.update = update
    ref = _run_covariance(prob, path="event-loop")
    got = run_covariance(prob)
    tol = 1e-7 if update == "ud" else 2e-3  # covariance form: the 1e14 ft^2 clock P0 costs digits
    assert _close(got.sigma_filter, ref.sigma_filter, tol)
    assert _close(got.residual_sigma, ref.residual_sigma, tol)
    for name, (_u, s_true, s_filter) in ref.derived.items():
        assert _close(got.derived[name][1], s_true, tol)
        assert _close(got.derived[name][2], s_filter, tol)


def _decaying_state_problem():
    """x1: a noise-free Markov state (tau = 1 s, P0 = 1) driving x0, correlated with it
    through the measurement x0 + x1. Its variance decays as exp(-2t) and its U column
    (regression of x0 on x1) grows as exp(t), exactly."""
    n = 3
    F = np.zeros((n, n))
    F[0, 0] = -1e-3
    F[0, 1] = 0.1
    F[1, 1] = -1.0
    F[0, 2] = 0.1
    Q = np.diag([1.0, 0.0, 0.0])
    states = StateSpace([State(f"x{i}", "1") for i in range(n)])
    dyn = LinearTimeInvariant(states, F, Q, np.eye(n))
    H = np.array([[1.0, 1.0, 0.0]])
    system = System(dyn, [LinearMeasurement("m", H, np.eye(1), Schedule(period=2.0))])
    return Problem(system, FilterDesign(system, np.eye(n), matched=True), 0.0, 1000.0, 1.0, 20.0)


def test_decaying_noise_free_state():
    """The variance of x1 underflows to zero while the factors are carried; the run stays
    finite and equals the event loop."""
    prob = _decaying_state_problem()
    got = run_covariance(prob).sigma_filter
    assert np.all(np.isfinite(got))
    if HAVE_NUMBA:
        ref = _run_covariance(prob, path="event-loop").sigma_filter
        assert _close(got, ref, 1e-9)


def test_factors_out_of_range_hand_over_to_the_covariance_form(monkeypatch):
    st = compiled_covariance._State(np.eye(3), 1, True, np.float64)
    assert st.sound()
    st.L[2, 0] = 1e95
    assert not st.sound()
    st.L[2, 0] = np.nan
    assert not st.sound()
    if not HAVE_NUMBA:
        return  # the rest is the compiled loop's hand-over
    prob = _decaying_state_problem()
    ref = _run_covariance(prob, path="event-loop")
    calls = {"n": 0}

    def sound_twice(self):  # the first two chunks are sound, then the factors "overflow"
        calls["n"] += 1
        return calls["n"] <= 2

    monkeypatch.setattr(compiled_covariance, "CHUNK_EVENTS", 64)
    monkeypatch.setattr(compiled_covariance._State, "sound", sound_twice)
    got = run_covariance(prob)
    assert got.form.startswith("U-D factors until t = 254 s")  # events 0, 2, ... s: two chunks of 64
    assert _close(got.sigma_filter, ref.sigma_filter, 1e-9)
    assert _close(got.residual_sigma, ref.residual_sigma, 1e-9)


@compiled_only
def test_ln93_static_nav_hands_over_and_matches_the_event_loop():
    """10 h static navigation: the noise-free LN-93 Markov states decay (P -> 0) while they
    stay correlated with the navigation errors, so their U columns outgrow the range; the
    run goes on in covariance form and agrees with the event loop."""
    sc = navsofe.load_scenario("ln93-static-nav")
    prob = sc.problem()
    got = run_covariance(prob)
    ref = _run_covariance(prob, path="event-loop")
    assert "covariance form after" in got.form
    assert _close(got.sigma_filter, ref.sigma_filter, 1e-7)
