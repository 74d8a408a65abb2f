"""Block discretisation against the dense Van Loan reference (scipy.linalg.expm)."""

import numpy as np
import pytest
from scipy.linalg import expm
from structured_models import structured_model

from navsofe.estimation.discretize import Discretizer, Structure, discretize, van_loan


def dense_reference(F, Q, dt):
    n = F.shape[0]
    M = np.block([[-F, Q], [np.zeros((n, n)), F.T]]) * dt
    E = expm(M)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


@pytest.mark.parametrize("dt", [0.01, 0.5, 1.0, 2.0, 10.0])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_block_discretisation_matches_dense_van_loan(dt, seed):
    rng = np.random.default_rng(seed)
    F, Q = structured_model(rng, n=80, nc=11)
    st = Structure.detect(F, Q)
    assert 0 < st.nc < 80
    tr = discretize(F, Q, dt, st)
    Phi, Qd = dense_reference(st.permute(F), st.permute(Q), dt)
    assert np.abs(tr.phi() - Phi).max() <= 1e-9 * np.abs(Phi).max()
    assert np.abs(tr.qd() - Qd).max() <= 1e-9 * np.abs(Qd).max()
    # Van Loan helper equals the reference too
    P2, Q2 = van_loan(st.permute(F), st.permute(Q), dt)
    assert np.abs(P2 - Phi).max() <= 1e-12 * np.abs(Phi).max()


def test_closed_forms_of_scalar_states():
    """A Markov state: Phi = exp(-dt/tau), Qd = sigma^2 (1 - exp(-2 dt/tau)); random walk: q dt."""
    tau, sigma, q, dt = 300.0, 2.0, 0.3, 7.0
    F = np.diag([-1.0 / tau, 0.0])
    Q = np.diag([2 * sigma**2 / tau, q])
    tr = discretize(F, Q, dt, Structure.detect(F, Q))
    assert tr.nc == 0
    assert np.isclose(tr.lam[0], np.exp(-dt / tau), rtol=1e-15)
    assert np.isclose(tr.qd_dd[0], sigma**2 * (1 - np.exp(-2 * dt / tau)), rtol=1e-13)
    assert np.isclose(tr.qd_dd[1], q * dt, rtol=1e-15)


def test_fast_propagation_equals_dense(rng):
    F, Q = structured_model(rng, n=115, nc=13)
    st = Structure.detect(F, Q)
    tr = discretize(F, Q, 1.0, st)
    A = rng.standard_normal((115, 115))
    P = A @ A.T
    Phi, Qd = tr.phi(), tr.qd()
    ref = Phi @ P @ Phi.T + Qd
    assert np.abs(tr.propagate_cov(P) - ref).max() <= 1e-12 * np.abs(ref).max()
    X = rng.standard_normal((7, 115))
    assert np.allclose(tr.propagate_states(X), X @ Phi.T, rtol=0, atol=1e-12 * np.abs(X).max())
    Pb = np.stack([P, 2 * P])
    out = tr.propagate_cov(Pb)
    assert np.allclose(out[1], 2 * Phi @ P @ Phi.T + Qd, rtol=1e-12, atol=1e-9)


def test_process_noise_square_root_reproduces_qd(rng):
    F, Q = structured_model(rng, n=50, nc=7)
    st = Structure.detect(F, Q)
    tr = discretize(F, Q, 2.0, st)
    L, S, rest, sd = tr.noise_sqrt()
    # assemble the implied covariance of draw_noise
    n = tr.n
    cov = np.zeros((n, n))
    cov[np.ix_(S, S)] = L @ L.T
    cov[rest, rest] = sd**2
    assert np.abs(cov - tr.qd()).max() <= 1e-12 * np.abs(tr.qd()).max()


def test_discretizer_caches_time_invariant_and_detects_new_couplings(rng):
    F, Q = structured_model(rng, n=30, nc=5)
    st = Structure.detect(F, Q)
    d = Discretizer(st, time_invariant=True)
    assert d(F, Q, 1.0) is d(F, Q, 1.0)
    dv = Discretizer(st, time_invariant=False)
    F2 = F.copy()
    i_d = st.order[-1]
    F2[i_d, st.order[0]] = 1.0  # a diagonal state suddenly driven by a coupled one
    with pytest.raises(RuntimeError, match="coupled_states"):
        dv(F2, Q, 1.0)


def test_driver_column_fast_path_equals_full_discretisation(rng):
    """F changing only where noise-free biases drive the core (trend terms C t): the fast
    path reuses Psi and must equal a fresh discretisation."""
    F, Q = structured_model(rng, n=60, nc=8)
    st = Structure.detect(F, Q)
    c = st.nc
    quiet = [j for j in st.order[c:] if Q[j, j] == 0 and F[j, j] == 0]
    assert len(quiet) >= 4
    rows = st.order[:c]
    disc = Discretizer(st, time_invariant=False)
    disc(F, Q, 1.0)
    for k in range(3):
        F2 = F.copy()
        F2[np.ix_(rows, quiet[:4])] += (k + 1) * 0.3
        fast = disc(F2, Q, 1.0)
        ref = discretize(F2, Q, 1.0, st)
        assert np.allclose(fast.phi(), ref.phi(), rtol=0, atol=1e-13 * np.abs(ref.phi()).max())
        assert np.array_equal(fast.qd(), ref.qd())
    # a change anywhere else takes the full path (and still equals the reference)
    F3 = F.copy()
    F3[rows[0], rows[1]] += 1e-3
    assert np.allclose(disc(F3, Q, 1.0).phi(), discretize(F3, Q, 1.0, st).phi(), atol=1e-13)


def test_driver_column_fast_path_after_a_step_length_change(rng):
    """The fast path's cached Psi(lambda) belong to one step length and F_cc: after a full
    discretisation with another dt (stage boundaries, uneven substeps) they must not be reused."""
    F, Q = structured_model(rng, n=60, nc=8)
    st = Structure.detect(F, Q)
    c = st.nc
    quiet = [j for j in st.order[c:] if Q[j, j] == 0 and F[j, j] == 0]
    rows = st.order[:c]
    disc = Discretizer(st, time_invariant=False)
    for k, dt in enumerate([1.0, 1.0, 20.0, 20.0, 7.5, 7.5, 1.0, 1.0]):
        F2 = F.copy()
        F2[np.ix_(rows, quiet[:4])] += (k + 1) * 0.3
        got = disc(F2, Q, dt)
        ref = discretize(F2, Q, dt, st)
        assert np.allclose(got.phi(), ref.phi(), rtol=0, atol=1e-12 * np.abs(ref.phi()).max()), dt
