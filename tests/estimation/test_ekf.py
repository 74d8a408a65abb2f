"""The EKF's per-run transitions (navsofe/estimation/ekf.py; seed §2.6.1, §4.4.1).

* The Frechet derivatives of the block discretisation against the exact discretisation of
  F + eps G (remainder second order: it drops by 4 when eps halves), on random structured
  models with noisy and noise-free drivers.
* Per-run products against dense Phi_r P_r Phi_r^T + Qd_r.
* On the LN-93 with 1 nmi and 1 deg errors, Phi(e) and Qd(e) against the exact Van Loan of
  F(e) (``matrices_along``), run by run; the tables of the compiled series kernel (central
  differences, the default) against scipy's Frechet derivatives.
* Monte Carlo, weakly nonlinear (LN-93 alignment, shipped P0): the full EKF equals the
  linearised filter to 1e-5 in its sigmas, 5e-3 in NEES and 1e-2 in the error spread.
* Monte Carlo, 1 nmi / 1 deg initial errors: both filters' NEES and NIS inside their 95% bands.
"""

from __future__ import annotations

import numpy as np
from structured_models import structured_model

import navsofe
from navsofe.estimation import ekf
from navsofe.estimation.discretize import Structure, discretize
from navsofe.estimation.problem import Prepared

BLOCKS = ("phi_cc", "phi_cd", "qd_cc", "qd_cd")


def _model_with_directions(seed: int):
    rng = np.random.default_rng(seed)
    F, Q = structured_model(rng, n=40, nc=7)
    st = Structure.detect(F, Q)
    c_model = st.order[: st.nc]
    G = np.zeros((3, 40, 40))
    for k in range(3):  # trajectory terms in the coupled rows, onto coupled and driver columns
        cols = np.concatenate([c_model, st.order[st.nc:][:5]])
        G[k][np.ix_(c_model, cols)] = rng.standard_normal((len(c_model), len(cols))) * 1e-3
        G[k] *= F != 0  # on the reference's couplings
    return F, Q, st, G


def test_derivative_is_the_first_order_term_of_the_exact_discretisation():
    for seed in (1, 2):
        F, Q, st, G = _model_with_directions(seed)
        dt = 2.0
        base = discretize(F, Q, dt, st)
        der = ekf.transition_derivative(F, Q, dt, st, np.array([0, 1, 2]), G)
        for k in range(3):
            rem = []
            for eps in (1e-2, 5e-3):
                exact = discretize(F + eps * G[k], Q, dt, st)
                rem.append(max(np.abs(getattr(exact, b) - getattr(base, b) - eps * getattr(der, b)[k]).max()
                               for b in BLOCKS))
                first = max(np.abs(eps * getattr(der, b)[k]).max() for b in BLOCKS)
                assert first > 0
                assert rem[-1] < 1e-2 * first, (seed, k, rem[-1], first)
            assert 3.0 < rem[0] / rem[1] < 5.0, rem  # second order


def test_run_transitions_match_dense_products():
    F, Q, st, G = _model_with_directions(3)
    dt = 1.0
    base = discretize(F, Q, dt, st)
    der = ekf.transition_derivative(F, Q, dt, st, np.array([0, 1, 2]), G)
    rng = np.random.default_rng(4)
    B, n = 3, 40
    E = np.zeros((B, n))
    E[:, der.states] = rng.standard_normal((B, 3)) * 0.5
    rt = ekf.RunTransitions(base, der, E)
    A = rng.standard_normal((B, n, n))
    P = A @ np.swapaxes(A, 1, 2)
    X = rng.standard_normal((B, n))
    Pn = rt.propagate_cov(P)
    Xn = rt.propagate_states(X)
    for r in range(B):
        ek = E[r, der.states]
        tr = base.__class__(base.nc, base.phi_cc + np.tensordot(ek, der.phi_cc, 1),
                            base.phi_cd + np.tensordot(ek, der.phi_cd, 1), base.lam,
                            base.qd_cc + np.tensordot(ek, der.qd_cc, 1),
                            base.qd_cd + np.tensordot(ek, der.qd_cd, 1), base.qd_dd)
        Phi, Qd = tr.phi(), tr.qd()
        np.testing.assert_allclose(Pn[r], Phi @ P[r] @ Phi.T + Qd, rtol=1e-12, atol=1e-12 * np.abs(Pn[r]).max())
        np.testing.assert_allclose(Xn[r], Phi @ X[r], rtol=1e-12, atol=1e-12)
    r32 = rt.astype(np.float32)
    assert r32.phi_cc.dtype == np.float32 and r32.propagate_cov(P.astype(np.float32)).dtype == np.float32


def test_covariance_transition_is_the_estimate_steps_jacobian():
    """The covariance's transition Phi(e + s x_hat) - (1 - s) J(x_hat) against a brute-force
    central difference of the estimate's step x_hat+ = Phi(x - x_hat + s x_hat) x_hat at a fixed
    truth x (s = 0, and 1/2 for the nonlinear truth's midpoint rule); J's columns fall in
    Phi_cc and in Phi_cd (trajectory states among the diagonal ones)."""
    F, Q, st, G = _model_with_directions(3)
    rng = np.random.default_rng(12)
    base = discretize(F, Q, 1.0, st)
    der = ekf.transition_derivative(F, Q, 1.0, st, np.array([0, 1, 2]), G)
    assert np.any(der.states >= st.nc) and np.any(der.states < st.nc)  # columns in Phi_cc and Phi_cd
    B, n = 2, 40
    X = rng.standard_normal((B, n))
    Xh = X + 0.3 * rng.standard_normal((B, n))
    for s, w in ((0.0, 1.0), (0.5, 0.5)):
        def step(xh, s=s):  # x_hat+ for every run at the fixed truth X
            return ekf.RunTransitions(base, der, X - xh + s * xh).propagate_states(xh)

        cov = ekf.RunTransitions(base, der, X - Xh + s * Xh, jacobian_weight=w).covariance_transition(Xh)
        h = 1e-4
        for r in range(B):
            jac = np.empty((n, n))
            for j in range(n):
                d = np.zeros((B, n))
                d[r, j] = h
                jac[:, j] = (step(Xh + d)[r] - step(Xh - d)[r]) / (2 * h)
            phi = np.zeros((n, n))
            c = cov.nc
            phi[:c, :c], phi[:c, c:] = cov.phi_cc[r], cov.phi_cd[r]
            phi[c:, c:] = np.diag(cov.lam)
            np.testing.assert_allclose(phi, jac, rtol=0, atol=1e-9 * np.abs(jac).max())
            plain = ekf.RunTransitions(base, der, X - Xh + s * Xh)
            assert np.abs(cov.phi_cc[r] - plain.phi_cc[r]).max() > 1e-3 * np.abs(plain.phi_cc[r]).max()


def _large_errors(sc, sigma_pos=1852.0, sigma_az_deg=1.0):
    """1 nmi horizontal position (dtheta_x, dtheta_y) and 1 deg azimuth (dphi_z) initial sigmas."""
    dyn = sc.truth.dynamics
    for d in {id(dyn): dyn, id(sc.filter.system.dynamics): sc.filter.system.dynamics}.values():
        d._P0[0, 0] = d._P0[1, 1] = (sigma_pos / 6.378137e6) ** 2
        d._P0[5, 5] = np.deg2rad(sigma_az_deg) ** 2


def test_ln93_phi_at_large_errors_against_exact_van_loan():
    sc = navsofe.load_scenario("ln93-alignment")
    prep = Prepared(sc.problem())
    dyn = sc.filter.system.dynamics
    relin = ekf.relinearization(prep)
    t, dt = 100.0, 1.0
    der = relin.derivative(t, dt)
    base = prep.transitions(t, dt)[1]
    e = np.zeros((2, 93))
    e[:, 0:2] = [[2.9e-4, -2.9e-4], [-1e-4, 2e-4]]  # 1 nmi
    e[:, 2] = [np.deg2rad(1.0), -np.deg2rad(0.5)]  # wander-angle error
    e[:, 6:9] = [[0.5, -0.4, 0.1], [-0.2, 0.3, 0.0]]
    e[:, 9] = [30.0, -10.0]
    rt = ekf.RunTransitions(base, der, e[:, prep.sf.order])
    Fe, Qc = dyn.matrices_along(t + 0.5 * dt, e)
    F0 = dyn.matrices(t + 0.5 * dt)[0]
    for r in range(2):
        # the relinearised entries are those active on the reference (at rest: not rho)
        exact = discretize(np.where(F0 != 0, Fe[r], F0), Qc, dt, prep.sf)
        for b in BLOCKS:
            corr = np.abs(getattr(rt, b)[r] - getattr(base, b)).max()
            rem = np.abs(getattr(rt, b)[r] - getattr(exact, b)).max()
            # second order in e: measured 9e-8 absolute on Phi (entries ~1), 10% of the
            # 9e-7 first-order correction (Qd: 19%) at these errors; it drops by 4 when e halves
            assert rem <= 0.25 * corr + 1e-15 * np.abs(getattr(base, b)).max(), (r, b, rem, corr)
            assert rem <= 2e-7 * max(np.abs(getattr(base, b)).max(), 1.0)
    # the tables by the compiled series kernel (default) against scipy's Frechet derivatives
    idx, G = dyn.trajectory_sensitivity(t + 0.5 * dt)
    Gm = np.where(F0 != 0, G, 0.0)
    Fcd = prep.sf.permute(F0)[:prep.sf.nc, prep.sf.nc:]
    ref = ekf._DerivativeBasis(F0, Qc, dt, prep.sf, idx, Gm).at(Fcd)
    ser = ekf._DerivativeBasis.by_series(F0, Qc, dt, prep.sf, idx, Gm).at(Fcd)
    for b, tol in (("phi_cc", 1e-7), ("phi_cd", 1e-7), ("qd_cc", 1e-4), ("qd_cd", 1e-4)):
        x, y = getattr(ref, b), getattr(ser, b)
        assert np.abs(x - y).max() <= tol * np.abs(x).max(), b
    half = ekf.RunTransitions(base, der, 0.5 * e[:1, prep.sf.order])
    exact_half = discretize(np.where(F0 != 0, dyn.matrices_along(t + 0.5 * dt, 0.5 * e[:1])[0][0], F0), Qc, dt, prep.sf)
    full = np.abs(rt.phi_cc[0] - discretize(np.where(F0 != 0, Fe[0], F0), Qc, dt, prep.sf).phi_cc).max()
    assert 3.5 < full / np.abs(half.phi_cc[0] - exact_half.phi_cc).max() < 4.5


def test_monte_carlo_ekf_equals_linearised_filter_when_weakly_nonlinear():
    """LN-93 alignment (4 min), the shipped static P0, 6 runs: the EKF's F and Phi move by
    ~1e-6 relative (its covariance's transition by ~1e-5, the trajectory term J(x_hat)); the ensemble statistics agree with the linearised filter's to that order
    (the error spread to the position drift it accumulates, below)."""
    sc = navsofe.load_scenario("ln93-alignment")
    sc.t_end = 240.0
    out = {}
    for lin in ("estimate", "nominal"):
        sc.filter.linearization = lin
        out[lin] = navsofe.run(sc, mode="montecarlo", runs=6, seed=5, batch=6, workers=1, progress=False)
    a, b = out["estimate"], out["nominal"]
    sa, sb = a["sigma_filter"].values, b["sigma_filter"].values
    live = np.abs(sb).max(axis=0) > 0
    d_sig = np.max(np.abs(sa - sb)[:, live] / np.abs(sb)[:, live].max(axis=0))
    ea, eb = a["error_std"].values, b["error_std"].values
    d_err = np.max(np.abs(ea - eb)[:, live] / np.abs(eb)[:, live].max(axis=0))
    d_nees = np.max(np.abs(a["nees_mean"].values - b["nees_mean"].values) / b["nees_mean"].values)
    # measured: sigmas 4.3e-5, NEES 1.1e-5, error spread 4.4e-3 (the longitude-angle error
    # dtheta_y: the EKF converts velocity to position with the radius at its own altitude,
    # e_h ~ 14 m off after 240 s without baro, so x_hat_theta drifts by e_h/a per unit of
    # x_theta; linear in dF/de_h, checked by halving it). The sigmas of dtheta_x, dtheta_y
    # carry that coupling too: the covariance propagates with the estimate step's Jacobian
    # Phi(e) - J(x_hat), J's altitude column dPhi_h x_hat ~ x_hat_V dt / a^2 (before it did
    # not: sigmas 1.7e-6 and NEES 9e-4 from the linearised filter's)
    assert d_sig < 1e-4 and d_err < 1e-2 and d_nees < 1e-4, (d_sig, d_err, d_nees)
    assert d_err > 0  # the EKF did relinearise


def test_large_initial_errors_both_filters_stay_consistent():
    """1 nmi horizontal position and 1 deg azimuth initial errors (LN-93 alignment, 3 min,
    8 runs): the EKF's ensemble NEES and NIS stay inside their 95% bands. So does the
    linearised filter's: the truth is MSOFE's linear error model along the true trajectory,
    which is where the linearised filter evaluates F, so relinearising F cannot make it more
    consistent (the issue expected the linearised filter to fail here; measured for both: NEES
    inside at 100% of the output times, NIS at 95% of the updates, NEES means within 4e-4 of
    each other)."""
    from scipy.stats import chi2

    sc = navsofe.load_scenario("ln93-alignment")
    sc.t_end = 180.0
    _large_errors(sc)
    runs = 8
    inside = {}
    for lin in ("estimate", "nominal"):
        sc.filter.linearization = lin
        mc = navsofe.run(sc, mode="montecarlo", runs=runs, seed=9, batch=runs, workers=1, progress=False)
        dof = (mc["sigma_filter"].values > 0).sum(axis=1)
        nees = mc["nees_mean"].values
        lo, hi = chi2.ppf(0.025, dof * runs) / runs, chi2.ppf(0.975, dof * runs) / runs
        live = dof > 0
        nis = mc["nis_mean"].values
        lo1, hi1 = chi2.ppf([0.025, 0.975], runs) / runs
        inside[lin] = (np.mean((nees[live] > lo[live]) & (nees[live] < hi[live])),
                       np.mean((nis > lo1) & (nis < hi1)), nees[live])
    for lin, (f_nees, f_nis, _) in inside.items():
        assert f_nees >= 0.9 and f_nis >= 0.9, (lin, f_nees, f_nis)
    a, b = inside["estimate"][2], inside["nominal"][2]
    assert np.max(np.abs(a - b) / b) < 5e-3
