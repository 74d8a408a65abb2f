"""2000-run Monte Carlo of the LN-93 gyrocompass alignment against covariance analysis.

The alignment model is linear (F does not depend on the state, H selects dV_x, dV_y), so the
linearised ("nominal") filter is the extended Kalman filter exactly; the test uses it because it
shares one covariance between runs (the per-run EKF gives the same numbers, 25x slower).
Ensemble variance about the known zero mean ~ sigma_true^2 chi2(n)/n: inside the 99 % interval
at >= 95 % of the (time, state) points (the engine issue's criterion).
"""

import numpy as np
from scipy import stats

import navsofe


def test_alignment_monte_carlo_matches_covariance():
    sc = navsofe.load_scenario("ln93-alignment")
    sc.filter.linearization = "nominal"
    cov = navsofe.run(sc, mode="covariance", progress=False)
    n = 2000
    mc = navsofe.run(sc, mode="montecarlo", runs=n, batch=250, seed=7, progress=False)
    var = (mc["error_std"].values ** 2 * (n - 1) + mc["error_mean"].values ** 2 * n) / n
    s2 = cov["sigma_true"].values ** 2
    lo = stats.chi2.ppf(0.005, n) / n * s2
    hi = stats.chi2.ppf(0.995, n) / n * s2
    inside = (var >= lo) & (var <= hi)
    assert inside.mean() >= 0.95, inside.mean()
    # the filter's own sigma equals the covariance analysis' (same gains)
    assert np.allclose(mc["sigma_filter"].values, cov["sigma_filter"].values, rtol=1e-9)
    # and the level tilts really were estimated: sigma fell by > 10x from P0
    i = [str(s) for s in cov["state"].values].index("ins.dphi_x")
    assert cov["sigma_true"].values[-1, i] < 0.1 * cov["sigma_true"].values[0, i]
