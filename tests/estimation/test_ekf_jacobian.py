"""The EKF's covariance transition is the Jacobian of its estimate step (navsofe/estimation/ekf.py).

The filter's trajectory is indicated - x_hat, so its estimate step x_hat+ = Phi(e + s x_hat) x_hat
(e = x - x_hat at a fixed truth x; s = 0, or 1/2 under the nonlinear truth's midpoint rule)
depends on x_hat through the trajectory too; its Jacobian is Phi(e + s x_hat) - (1 - s) J(x_hat),
J's column k being dPhi_k x_hat.

* Against a brute-force central difference of that step, on a random structured model:
  tests/estimation/test_ekf.py::test_covariance_transition_is_the_estimate_steps_jacobian.
* ln93-fighter (4 runs, the alignment and the first 100 s of flight), linear and nonlinear
  truth: the EKF's NEES stays in its 95% band when the flight opens the wander-angle error's
  row; with Phi(e) alone it reached 9e6 at 560 s (linear truth).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

import navsofe


@pytest.mark.parametrize("truth", ["linear", "nonlinear"])
def test_fighter_ekf_nees_inside_band_when_the_flight_starts(truth):
    """ln93-fighter, seed 45, 4 runs, the alignment and the first 100 s of flight, where the
    transport rate opens the wander-angle error's row (93 live states from 580 s). Measured:
    NEES 92-102 with the linear truth, 92-106 with the nonlinear one (attitude terms on),
    against a band of [80.2, 107.0]; with the EKF's second-order terms, the default against the
    nonlinear truth since p-ekf3, 87-104 over the whole 580 s (100.4-104.2 in flight, as
    without them; without them 118 at 20 s, in the alignment). Before: with the covariance propagated by Phi(e) alone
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
