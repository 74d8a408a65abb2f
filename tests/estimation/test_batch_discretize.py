"""The compiled many-step discretisation against the dense Van Loan reference."""

import numpy as np
import pytest
from structured_models import structured_model

import navsofe
from navsofe.estimation._kernels import HAVE_NUMBA
from navsofe.estimation.batch_discretize import (
    PlannedDiscretizer,
    blocks_from_entries,
    discretize_batch,
)
from navsofe.estimation.covariance import run_covariance
from navsofe.estimation.discretize import Discretizer, Structure, Transition, discretize, van_loan
from navsofe.estimation.system import MatrixEntries


def varying_stack(rng, K=4, n=60, nc=9):
    """K models with one structure: the coupled block, its drivers and Qc vary."""
    F0, Q0 = structured_model(rng, n=n, nc=nc)
    st = Structure.detect(F0, Q0)
    Fs, Qs = [], []
    for _ in range(K):
        F = F0.copy()
        F[F != 0] *= 1.0 + 0.3 * rng.standard_normal(np.count_nonzero(F0))
        Q = Q0 * (1.0 + 0.2 * rng.random())
        Fs.append(F)
        Qs.append(Q)
    return st, np.array(Fs), np.array(Qs)


def reference(F, Q, dt):
    """Dense Van Loan over dt/8, doubled three times (Qd(2h) = Phi Qd Phi^T + Qd): one
    exponential of a 10 s step of these random models loses digits (1e-7 in Qd)."""
    Phi, Qd = van_loan(F, Q, dt / 8)
    for _ in range(3):
        Phi, Qd = Phi @ Phi, Phi @ Qd @ Phi.T + Qd
    return Phi, Qd


@pytest.mark.parametrize(("dt", "fast", "tol"), [(0.01, True, 1e-12), (1.0, True, 1e-12), (10.0, False, 1e-9)])
def test_series_matches_dense_van_loan(rng, dt, fast, tol):
    st, F, Q = varying_stack(rng)
    if not HAVE_NUMBA:  # the NumPy fallback: one exponential per step, itself good to ~1e-7 at 10 s
        tol = max(tol, 1e-6)
    if fast:  # a fast coupled mode too (the LN-93 vertical channel has 1 /s)
        c = st.order[: st.nc]
        F[:, c[0], c[0]] = -1.0
    batch = discretize_batch(F, Q, dt, st)
    for i in range(len(F)):
        tr = batch.transition(i)
        Phi, Qd = reference(st.permute(F[i]), st.permute(Q[i]), dt)
        assert np.abs(tr.phi() - Phi).max() <= tol * np.abs(Phi).max()
        assert np.abs(tr.qd() - Qd).max() <= tol * np.abs(Qd).max()
        # structural zeros come out exactly zero, as the reference masks them
        ref = discretize(F[i], Q[i], dt, st)
        assert np.array_equal(tr.phi() != 0, ref.phi() != 0)
        assert np.array_equal(tr.qd() != 0, ref.qd() != 0)


def test_per_step_lengths_and_reference_method(rng):
    st, F, Q = varying_stack(rng, K=3)
    h = np.array([0.5, 1.0, 3.0])
    fast = discretize_batch(F, Q, h, st)
    ref = discretize_batch(F, Q, h, st, method="expm")
    for name in ("phi_cc", "phi_cd", "lam", "qd_cc", "qd_cd", "qd_dd"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1e-300), name


def test_entries_to_blocks_and_structure_check(rng):
    st, F, Q = varying_stack(rng, K=2)
    e = MatrixEntries.from_dense(np.array([0.0, 1.0]), F, Q)
    F1, Q1 = e.dense(1, F.shape[1])
    assert np.array_equal(F1, F[1]) and np.array_equal(Q1, Q[1])
    A, B, l, Qcc, q = blocks_from_entries(e, st)
    Fi = st.permute(F[1])
    c = st.nc
    assert np.array_equal(A[1], Fi[:c, :c]) and np.array_equal(B[1], Fi[:c, c:])
    assert np.array_equal(l[1], np.diagonal(Fi[c:, c:]))
    bad = F.copy()
    d = st.order[c:]
    bad[1, d[0], d[1]] = 1.0  # a diagonal state gains a coupling
    with pytest.raises(ValueError, match="coupled_states"):
        blocks_from_entries(MatrixEntries.from_dense(np.array([0.0, 1.0]), bad, Q), st)


def test_planned_discretizer_serves_the_plan(rng):
    st, F, Q = varying_stack(rng, K=5)

    class Dyn:
        def matrices(self, t):
            return F[int(t)], Q[int(t)]

        def entries_at(self, times):
            return MatrixEntries.from_dense(times, [F[int(t)] for t in times], [Q[int(t)] for t in times])

    plan = [(float(k), 0.8) for k in range(5)]  # midpoints k + 0.4 -> model k
    pd = PlannedDiscretizer(Dyn(), st, Discretizer(st), plan, window=2)
    for k in [0, 1, 2, 4, 3]:
        tr = pd(float(k), 0.8)
        Phi, Qd = van_loan(st.permute(F[k]), st.permute(Q[k]), 0.8)
        assert np.abs(tr.phi() - Phi).max() <= 1e-12 * np.abs(Phi).max()
    # the window's process-noise square roots, stacked, equal one step's at a time
    for k in range(5):
        tr = pd(float(k), 0.8)
        L, S, rest, sd = tr.noise_sqrt()
        alone = Transition(tr.nc, tr.phi_cc, tr.phi_cd, tr.lam, tr.qd_cc, tr.qd_cd, tr.qd_dd)
        L2, S2, rest2, sd2 = alone.noise_sqrt()
        assert np.array_equal(S, S2) and np.array_equal(rest, rest2) and np.array_equal(sd, sd2)
        assert np.array_equal(L, L2)
    off = pd(0.1, 0.8)  # not in the plan: the step-by-step discretiser
    assert np.allclose(off.phi(), van_loan(st.permute(F[0]), st.permute(Q[0]), 0.8)[0], rtol=0, atol=1e-12)


@pytest.mark.skipif(not HAVE_NUMBA, reason="the series kernel is compiled")
def test_fighter_series_agrees_with_expm_reference():
    """ln93-fighter, alignment + 100 s of flight: every output to 1e-9 relative."""
    sc = navsofe.load_scenario("ln93-fighter")
    out = {}
    for method in ("series", "expm"):
        p = sc.problem()
        p.t_end = p.t0 + 580.0
        p.discretization = method
        out[method] = run_covariance(p)
    a, b = out["series"], out["expm"]

    def rel(x, y):
        return float(np.max(np.abs(x - y) / np.maximum(np.abs(y), 1e-300)))

    assert rel(a.sigma_filter, b.sigma_filter) < 1e-9
    for name in b.derived:
        assert rel(a.derived[name][1], b.derived[name][1]) < 1e-9, name
    assert rel(a.residual_sigma, b.residual_sigma) < 1e-9


def test_unknown_discretization_is_refused():
    p = navsofe.load_scenario("demo").problem()
    p.discretization = "euler"
    with pytest.raises(ValueError, match="discretization"):
        run_covariance(p)
