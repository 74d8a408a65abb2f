"""The nonlinear Monte Carlo truth (navsofe/estimation/nonlinear_truth.py; seed §2.6, §4.4).

* Against an independent nonlinear INS integration (the navigation equations in a local-level
  frame on the rotating Earth, perfect sensors at rest, RK4; no use of the model's F): from a
  20 deg heading error and 1 mrad tilts, the velocity error after 300 s of the nonlinear truth
  (LN-93 with its second-order attitude terms) is 8x closer to it than the linear truth's.
* The per-run pieces: the midpoint state transition and the per-run noise against dense
  products, and the EKF's midpoint estimate propagation.
* The issue's case: 1 nmi position and 1 deg azimuth initial errors (shipped 0.5 deg tilts),
  8-minute alignment: against the nonlinear truth the linearised filter's NEES leaves the
  95% band for good, the EKF's stays inside after the first minute.
* Scenario key ``[truth] dynamics``: default linear (unchanged), bad values and covariance
  mode are one-line errors.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm, logm
from scipy.stats import chi2

import navsofe
from navsofe.errors import ScenarioError, UserError
from navsofe.estimation import ekf
from navsofe.estimation.nonlinear_truth import (
    NonlinearTruth,
    midpoint_estimates,
    nonlinear_truth,
    run_noise,
)
from navsofe.estimation.problem import Prepared
from navsofe.models.ln93 import parameters as par


def _skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _ins_at_rest(phi0, T, dt, v):
    """Computed-minus-true horizontal velocity [m/s] after T of a strapdown INS at rest with the
    initial attitude error C = exp(-[phi0 x]) (body = true ENU frame, perfect gyros and
    accelerometers measuring the LN-93 term row's specific force A and the Earth rate):
    dC/dt = C [w_ib x] - [w_in x] C, dv/dt = C f - (2 w_ie + w_en) x v + g, dL/dt = v_N / R_N,
    vertical channel held (baro); each of the two integrations (perturbed, true) by RK4."""
    lat0, A, crx, cry = v[34], np.array(v[16:19]), v[27], v[28]

    def w_ie(L):
        return par.OMEGA * np.array([0.0, np.cos(L), np.sin(L)])

    w_ib = w_ie(lat0)

    def rhs(s):
        C, vel, L = s[:9].reshape(3, 3), s[9:12], s[12]
        w_en = np.array([-vel[1] * cry, vel[0] * crx, vel[0] * crx * np.tan(L)])
        dC = C @ _skew(w_ib) - _skew(w_ie(L) + w_en) @ C
        dv = C @ A - np.cross(2.0 * w_ie(L) + w_en, vel) - A
        dv[2] = 0.0
        return np.concatenate([dC.ravel(), dv, [vel[1] * cry]])

    def run(C0):
        s = np.concatenate([C0.ravel(), np.zeros(3), [lat0]])
        for _ in range(round(T / dt)):
            k1 = rhs(s)
            k2 = rhs(s + 0.5 * dt * k1)
            k3 = rhs(s + 0.5 * dt * k2)
            k4 = rhs(s + dt * k3)
            s = s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return s

    a, b = run(expm(-_skew(phi0))), run(np.eye(3))
    W = np.real(logm(a[:9].reshape(3, 3) @ b[:9].reshape(3, 3).T))
    return a[9:11] - b[9:11], -np.array([W[2, 1], W[0, 2], W[1, 0]])


def _alignment(nonlinear: bool, attitude_terms: bool = True):
    sc = navsofe.load_scenario("ln93-alignment")
    if nonlinear:
        sc.truth_dynamics = "nonlinear"
    sc.truth.dynamics.attitude_terms = attitude_terms  # the matched filter shares the model
    return sc


def test_nonlinear_truth_matches_an_independent_ins_integration():
    """20 deg heading and 1 mrad tilts, 300 s at rest: the truth's velocity error against the
    integration's (6.9 m/s): nonlinear truth 0.136 m/s off (2 %: the third-order term of the
    attitude error, |phi|^2/6), linear truth 1.18 m/s (17 %: the heading error rotating the
    tilt-driven velocity error, (1/2) dphi_z dphi_x g in dV_x). The attitude itself is linear
    to second order (the error DCM is conjugated by the frame rotation): both truths agree with
    the integration's to 3.4e-5 rad (the position-angle part of the heading error, the same in
    both)."""
    sc = _alignment(True)
    prep = Prepared(sc.problem())
    nl = NonlinearTruth(prep)
    phi0 = np.array([1e-3, -1e-3, np.deg2rad(20.0)])
    T, h = 300.0, 2.0
    x = np.zeros((2, 93))
    x[:, 3:6] = phi0
    X = x[:, prep.st.order]
    XL = X.copy()
    for k in range(round(T / h)):
        tr = prep.transitions(k * h, h)[0]
        X = nl.step(k * h, h, tr, X, np.zeros_like(X))  # noise-free
        XL = tr.propagate_states(XL)
    xn, xl = X[0, prep.st.inverse], XL[0, prep.st.inverse]
    dv, phi = _ins_at_rest(phi0, T, 0.25, sc.truth.dynamics.terms_at(0.0))
    err_nl, err_lin = np.abs(xn[6:8] - dv).max(), np.abs(xl[6:8] - dv).max()
    scale = np.abs(dv).max()
    assert 5.0 < scale < 10.0
    assert err_nl < 0.03 * scale, (err_nl, scale)
    assert err_lin > 0.12 * scale and err_lin > 6.0 * err_nl, (err_lin, err_nl)
    assert np.abs(xn[3:6] - phi).max() < 1e-4 and np.abs(xl[3:6] - phi).max() < 1e-4


def test_per_run_pieces_match_dense_products():
    """Phi(x/2) x, the noise's covariance L_r L_r^T = Qd(x_r), and the EKF's midpoint estimate
    Phi(e) x_hat + (1/2) sum_k x_hat_k dPhi_k x_hat, run by run against dense matrices."""
    sc = _alignment(True)
    prep = Prepared(sc.problem())
    nl = NonlinearTruth(prep)
    t, h = 0.0, 2.0
    tr = prep.transitions(t, h)[0]
    der = nl.relin.derivative(t, h)
    rng = np.random.default_rng(3)
    P0 = sc.truth.dynamics.initial_covariance()
    x = rng.standard_normal((3, 93)) * np.sqrt(np.diag(P0))
    x[:, 6:10] = [2.0, -1.0, 0.1, 3.0]
    X = x[:, prep.st.order]

    def dense(y, blocks=("phi_cc", "phi_cd", "qd_cc", "qd_cd")):
        ek = y[der.states]
        kw = {b: getattr(tr, b) + np.tensordot(ek, getattr(der, b), 1) for b in blocks}
        return tr.__class__(tr.nc, kw["phi_cc"], kw["phi_cd"], tr.lam, kw["qd_cc"], kw["qd_cd"], tr.qd_dd)

    out = nl.step(t, h, tr, X, np.zeros_like(X))
    for r in range(3):
        np.testing.assert_allclose(out[r], dense(0.5 * X[r]).phi() @ X[r], rtol=1e-12, atol=1e-18)
    # noise: the sample covariance of many draws for one run against Qd(x_r)
    B = 4000
    Xr = np.broadcast_to(X[:1], (B, 93))
    w = run_noise(tr, der, Xr, rng.standard_normal((B, 93)))
    Qr = dense(X[0]).qd()
    live = np.diagonal(Qr) > 0
    S = np.cov(w[:, live].T)
    d = np.sqrt(np.diagonal(Qr)[live])
    assert np.abs(S / np.outer(d, d) - Qr[np.ix_(live, live)] / np.outer(d, d)).max() < 0.1
    assert np.all(w[:, ~live] == 0.0)
    # the EKF's estimates: Phi(e) x_hat from RunTransitions, then the midpoint correction
    Xh = 0.7 * X
    E = X - Xh
    rt = ekf.RunTransitions(tr, der, E)
    got = midpoint_estimates(rt, Xh, rt.propagate_states(Xh))
    for r in range(3):
        np.testing.assert_allclose(got[r], dense(E[r] + 0.5 * Xh[r]).phi() @ Xh[r], rtol=1e-12, atol=1e-18)


def _consistency(sc, runs=8, seed=9):
    mc = navsofe.run(sc, mode="montecarlo", runs=runs, seed=seed, batch=runs, workers=1, progress=False)
    dof = (mc["sigma_filter"].values > 0).sum(axis=1)
    nees, live = mc["nees_mean"].values, dof > 0
    lo, hi = chi2.ppf(0.025, dof * runs) / runs, chi2.ppf(0.975, dof * runs) / runs
    inside = (nees > lo) & (nees < hi)
    late = live & (mc["time"].values >= 240.0)
    nis = mc["nis_mean"].values
    lo1, hi1 = chi2.ppf([0.025, 0.975], runs) / runs
    return (np.mean(inside[live]), np.mean(inside[late]), np.mean((nis > lo1) & (nis < hi1)),
            float(nees[-1]), float(hi[-1]))


def test_large_initial_errors_ekf_consistent_where_linearised_filter_is_not():
    """1 nmi horizontal position and 1 deg azimuth initial errors (the shipped 0.5 deg tilts),
    the 8-minute LN-93 alignment, 8 runs, against the nonlinear truth (second-order attitude
    terms on). Measured (seed 9): linearised filter NEES inside its 95% band at 0% of the
    output times, 675 at the end against a band of [41.5, 55.0] (max 4891): its estimates of
    the tilts miss the heading error's rotation of the specific force and the transport rate
    of the INS's own velocity error, which grows to ~40 m/s in the open loop. EKF: inside at
    87% of the times and at 100% after 240 s (47.2 at the end); outside only in the first
    minute (max 429 after the first updates: its covariance is first order in the estimation
    error, and before the tilts converge the errors' own products, ~4e-5 rad, are not in it).
    NIS of both inside at 94% (the velocity residuals do not show it: the filters absorb the
    mismatch in the unobservable split of tilt and accelerometer bias)."""
    res = {}
    for lin in ("estimate", "nominal"):
        sc = _alignment(True)
        dyn = sc.truth.dynamics
        dyn._P0[0, 0] = dyn._P0[1, 1] = (1852.0 / 6.378137e6) ** 2
        dyn._P0[5, 5] = np.deg2rad(1.0) ** 2
        sc.filter.linearization = lin
        res[lin] = _consistency(sc)
    f_all, f_late, f_nis, end, hi = res["estimate"]
    assert f_all >= 0.8 and f_late >= 0.95 and f_nis >= 0.9 and end < hi, res["estimate"]
    f_all, f_late, f_nis, end, hi = res["nominal"]
    assert f_all <= 0.05 and f_late == 0.0 and end > 5.0 * hi, res["nominal"]


def test_default_truth_is_linear_and_scenario_key(tmp_path):
    sc = navsofe.load_scenario("ln93-alignment")
    assert sc.truth_dynamics == "linear" and sc.truth.dynamics.attitude_terms is False
    assert nonlinear_truth(Prepared(sc.problem())) is None
    src = (navsofe.scenarios.loader.resolve_scenario_path("ln93-alignment")).read_text()
    text = src.replace('model = "ln93"', 'model = "ln93"\ndynamics = "nonlinear"').replace(
        "altitude_m = 0.0", "altitude_m = 0.0\nattitude_terms = true").replace('duration = "480 s"', 'duration = "8 s"')
    p = tmp_path / "nl.toml"
    p.write_text(text)
    sc = navsofe.load_scenario(p)
    assert sc.truth_dynamics == "nonlinear" and sc.truth.dynamics.attitude_terms is True
    prep = Prepared(sc.problem())
    assert isinstance(nonlinear_truth(prep), NonlinearTruth)
    idx, _G = sc.truth.dynamics.trajectory_sensitivity(0.0)
    assert list(idx[-3:]) == [3, 4, 5] and sc.truth.dynamics.unmasked_sensitivity == (3, 4, 5)
    ds = navsofe.run(sc, mode="montecarlo", runs=2, seed=1, batch=2, workers=1, progress=False)
    assert ds.attrs["truth_dynamics"] == "nonlinear"
    with pytest.raises(UserError, match="Monte Carlo truth"):
        navsofe.run(sc, mode="covariance", progress=False)
    p.write_text(text.replace('dynamics = "nonlinear"', 'dynamics = "curvy"'))
    with pytest.raises(ScenarioError, match="expected 'linear' or 'nonlinear'"):
        navsofe.load_scenario(p)
