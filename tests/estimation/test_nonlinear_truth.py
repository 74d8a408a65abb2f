"""The nonlinear Monte Carlo truth (navsofe/estimation/nonlinear_truth.py; seed §2.6, §4.4).

* Against the independent nonlinear navigator: tests/models/test_ln93_attitude_terms.py.
* The per-run pieces: the midpoint state transition and the per-run noise against dense
  products, and the EKF's midpoint estimate propagation.
* The issue's case: 1 nmi position and 1 deg azimuth initial errors (shipped 0.5 deg tilts),
  8-minute alignment: against the nonlinear truth the linearised filter's NEES leaves the
  95% band for good; the EKF with its second-order terms stays inside throughout, the
  first-order EKF after the first minute.
* Scenario key ``[truth] dynamics``: default linear (unchanged), bad values and covariance
  mode are one-line errors.
"""

from __future__ import annotations

import numpy as np
import pytest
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


def _alignment(nonlinear: bool, attitude_terms: bool = True):
    sc = navsofe.load_scenario("ln93-alignment")
    if nonlinear:
        sc.truth_dynamics = "nonlinear"
    sc.truth.dynamics.attitude_terms = attitude_terms  # the matched filter shares the model
    return sc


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
    mid = ekf.RunTransitions(tr, der, E + 0.5 * Xh).propagate_states(Xh)  # the Monte Carlo's form
    for r in range(3):
        np.testing.assert_allclose(got[r], dense(E[r] + 0.5 * Xh[r]).phi() @ Xh[r], rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(mid[r], got[r], rtol=1e-12, atol=1e-18)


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
            float(nees[-1]), float(hi[-1]), float(nees[live].max()))


def test_large_initial_errors_ekf_consistent_where_linearised_filter_is_not():
    """1 nmi horizontal position and 1 deg azimuth initial errors (the shipped 0.5 deg tilts),
    the 8-minute LN-93 alignment, 16 runs (seed 3), against the nonlinear truth (second-order
    attitude terms on). The EKF with its second-order terms (``second_order = "auto"``: the
    Gaussian second-order filter's bias and covariance, navsofe/estimation/second_order.py):
    NEES inside its 95 % band at 100 % of the output times (max 48.9, band [43.3, 52.9]),
    NIS at 96 %. The first-order EKF (``"off"``): inside at 87 %, outside for the first minute
    (max 421 after the first update; the remainder -B(e, e)/2 of the 0.5 deg tilts times the 1 deg
    heading through the specific force, in the vertical velocity and tilts, is not in its
    covariance; docs/engine.md "The EKF's second-order terms"), inside after 240 s. The
    linearised filter: outside from the first update on (its tilt estimates miss the heading
    error's rotation of the specific force; 407 at the end, max 6754; NIS 96 %). Other seeds, 16 runs, EKF
    with the second-order terms: 1.00 (seeds 4 and 9), 0.94 (2), 0.93 (5), 0.73 (1, whose draw
    starts at the band's upper edge, 42.1 against 42.4 at t = 0, and stays there through the
    random constants: its first-order EKF 0.69, 0.84 after 240 s); 100 runs: 1.00 (seeds 1
    and 9; benchmarks/nonlinear_truth.py, docs/benchmarks.md)."""
    res = {}
    for lin, so in (("estimate", "auto"), ("estimate", "off"), ("nominal", "auto")):
        sc = _alignment(True)
        dyn = sc.truth.dynamics
        dyn._P0[0, 0] = dyn._P0[1, 1] = (1852.0 / 6.378137e6) ** 2
        dyn._P0[5, 5] = np.deg2rad(1.0) ** 2
        sc.filter.linearization = lin
        sc.filter.second_order = so
        res[lin, so] = _consistency(sc, runs=16, seed=3)
    f_all, f_late, f_nis, end, hi, top = res["estimate", "auto"]
    assert f_all >= 0.95 and f_nis >= 0.95 and top < hi, res["estimate", "auto"]
    f_all, f_late, f_nis, end, hi, top = res["estimate", "off"]
    assert f_all <= 0.9 and f_late >= 0.95 and top > 3.0 * hi, res["estimate", "off"]
    f_all, f_late, f_nis, end, hi, top = res["nominal", "auto"]
    assert f_all <= 0.05 and f_late == 0.0 and end > 5.0 * hi, res["nominal", "auto"]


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


def test_noise_root_keeps_each_state_on_its_own_scale():
    """The per-run noise root is formed on the reference Qd's scale: a definite run keeps
    L L^T = Qd to rounding; a run whose first-order Qd(x) lost definiteness in a state with a
    reference variance of 1e-36 beside 1e0 (the wander-angle error at take-off) gets that
    state's noise of its own order. In ln93-fighter at 540 s the unscaled eigenvalue root
    (eigenvalues 3.1 down to round-off, 1e-15) drew up to 4.5e23 times a state's reference
    variance; this root 481 times at that first step of flight, where Qd(x) itself spans
    -2670 to 457 times it, and 1.5 times 20 s later (the fighter NEES test covers the run)."""
    from navsofe.estimation.nonlinear_truth import _scaled_root

    q0 = np.array([1.0, 1e-6, 1e-36])
    good = np.diag(q0) + 0.3 * np.sqrt(np.outer(q0, q0)) * (1 - np.eye(3))
    bad = good.copy()
    bad[2, 2] = -0.5e-36  # the first-order expansion changed the sign of the smallest variance
    L = _scaled_root(np.stack([good, bad]), q0)
    np.testing.assert_allclose(L[0] @ L[0].T, good, rtol=1e-12, atol=0.0)
    var = np.diagonal(L[1] @ L[1].T)
    assert 0.0 <= var[2] < 2.0 * q0[2] and var[0] == pytest.approx(1.0, rel=0.2), var
