"""The EKF's covariance transition is the Jacobian of its estimate step (navsofe/estimation/ekf.py).

The filter's trajectory is indicated - x_hat, so its estimate step x_hat+ = Phi(e + s x_hat) x_hat
(e = x - x_hat at a fixed truth x; s = 0, or 1/2 under the nonlinear truth's midpoint rule)
depends on x_hat through the trajectory too; its Jacobian is Phi(e + s x_hat) - (1 - s) J(x_hat),
J's column k being dPhi_k x_hat.

* Against a brute-force central difference of that step, on a random structured model.
* ln93-fighter (4 runs, the alignment and the first 100 s of flight), linear and nonlinear
  truth: the EKF's NEES stays in its 95% band when the flight opens the wander-angle error's
  row; with Phi(e) alone it reached 9e6 at 560 s (linear truth).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2
from structured_models import structured_model

import navsofe
from navsofe.estimation import ekf
from navsofe.estimation.discretize import Structure, discretize


def _model(seed: int):
    rng = np.random.default_rng(seed)
    F, Q = structured_model(rng, n=30, nc=6)
    st = Structure.detect(F, Q)
    c_model = st.order[: st.nc]
    G = np.zeros((3, 30, 30))
    cols = np.concatenate([c_model, st.order[st.nc:][:4]])
    for k in range(3):
        G[k][np.ix_(c_model, cols)] = rng.standard_normal((len(c_model), len(cols))) * 1e-2
        G[k] *= F != 0
    return F, Q, st, G, rng


def test_covariance_transition_is_the_estimate_steps_jacobian():
    F, Q, st, G, rng = _model(11)
    base = discretize(F, Q, 1.0, st)
    der = ekf.transition_derivative(F, Q, 1.0, st, np.array([0, 1, 2]), G)
    assert np.any(der.states >= st.nc) and np.any(der.states < st.nc)  # columns in Phi_cc and Phi_cd
    B, n = 2, 30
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


@pytest.mark.parametrize("truth", ["linear", "nonlinear"])
def test_fighter_ekf_nees_inside_band_when_the_flight_starts(truth):
    """ln93-fighter, seed 45, 4 runs, the alignment and the first 100 s of flight, where the
    transport rate opens the wander-angle error's row (93 live states from 580 s). Measured:
    NEES 92-102 with the linear truth, 92-106 with the nonlinear one (attitude terms on),
    against a band of [80.2, 107.0]. Before: with the covariance propagated by Phi(e) alone
    9.0e6 (linear truth) at 560 s; the nonlinear truth, whose per-run noise root leaked
    round-off into the wander-angle error, 5e10 (docs/engine.md "The extended Kalman filter's
    dynamics"). Over 2400 s (a benchmark, not here): at most 104 and 106."""
    sc = navsofe.load_scenario("ln93-fighter")
    sc.t_end = 580.0
    sc.filter.linearization = "estimate"
    if truth == "nonlinear":
        sc.truth_dynamics = "nonlinear"
        sc.truth.dynamics.attitude_terms = True
    runs = 4
    mc = navsofe.run(sc, mode="montecarlo", runs=runs, seed=45, batch=runs, workers=1, progress=False)
    dof = (mc["sigma_filter"].values > 0).sum(axis=1)
    nees = mc["nees_mean"].values
    lo, hi = chi2.ppf(0.025, dof * runs) / runs, chi2.ppf(0.975, dof * runs) / runs
    t = mc["time"].values
    flight = t > 540.0
    assert dof[-1] == 93 and np.all(nees[flight] < hi[flight]), (nees[flight], hi[flight])
    assert np.mean((nees > lo) & (nees < hi)) >= 0.9
