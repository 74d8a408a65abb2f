"""The LN-93 second-order terms (trajectory dependence and option ``attitude_terms``,
navsofe/models/ln93/linearize.py) against the independent nonlinear navigator
(tests/models/ln93_nonlinear.py), through the nonlinear Monte Carlo truth
(navsofe/estimation/nonlinear_truth.py).

Large initial errors, no sensor errors, 300 s, noise-free: the errors of x+ = Phi(x/2) x
against the navigator's, and those of the linear truth x+ = Phi0 x (ERRORS: a coarse 20 deg
heading in 250 m/s straight flight at 45 N; 12.7 km and 10 m/s at rest). The
remainder of the second-order model is the third order of the attitude error (|dphi|^2 / 6,
about 2 % of the velocity error at 20 deg).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import ln93_nonlinear as nl  # noqa: E402

from navsofe.estimation.nonlinear_truth import NonlinearTruth  # noqa: E402
from navsofe.estimation.problem import FilterDesign, Prepared, Problem  # noqa: E402
from navsofe.estimation.system import System  # noqa: E402
from navsofe.models.ln93 import build  # noqa: E402

CASES = {  # name: (lat, true-frame velocity [m/s], yaw, RK4 step [s])
    "static": (math.radians(32 + 46.6 / 60), np.zeros(3), 0.3, 1.0),
    "straight_45N": (math.radians(45), 250.0 * np.array([math.sin(0.7), math.cos(0.7), 0.0]), 0.7, 1.0),
}


def _propagate(dyn, dx0, T, h):
    """Noise-free linear and nonlinear truths from dx0 through T in steps h (model order)."""
    system = System(dyn, [])
    prob = Problem(truth=system, filter=FilterDesign(system=system, mapping=np.eye(93), matched=True),
                   t0=0.0, t_end=T, dt=h, output_interval=T, truth_dynamics="nonlinear")
    prep = Prepared(prob)
    truth = NonlinearTruth(prep)
    X = np.broadcast_to(dx0[prep.st.order], (2, 93)).copy()
    XL = X.copy()
    for k in range(round(T / h)):
        tr = prep.transitions(k * h, h)[0]
        X = truth.step(k * h, h, tr, X, np.zeros_like(X))
        XL = tr.propagate_states(XL)
    return XL[0, prep.st.inverse], X[0, prep.st.inverse]


#: name: (case, position angles x and y [rad], horizontal velocity errors [m/s], tilts [rad],
#: heading error [deg], bound on the nonlinear truth's dV, dtheta, dphi_xy misfit as a fraction
#: of the linear truth's) -- measured ratios in the comments
ERRORS = {
    # a coarse heading (20 deg), 1 nmi, 1 m/s, 1 mrad, in flight: dV misfit 0.166 m/s against
    # 1.43 (of 9.3 m/s), dtheta 3.5e-6 against 3.0e-5 rad (at rest, measured, not run here:
    # 0.132 against 1.18 of 7.8 m/s, 1.7e-6 against 1.5e-5 rad)
    "flight-heading": ("straight_45N", 2.9e-4, 1.0, 1e-3, 20.0, (0.15, 0.15, None)),
    # large position and velocity errors (12.7 km, 10 m/s), 0.5 deg heading, 0.1 mrad tilts:
    # dV 1.8e-4 against 8.0e-4 m/s, dtheta 8.5e-10 against 9.2e-7 rad (the wander-angle error
    # dtheta_z of the transport rate rho(dV) acting on dtheta), dphi 1.1e-8 against 2.1e-6 rad
    "static-position": ("static", 2e-3, 10.0, 1e-4, 0.5, (0.3, 0.01, 0.02)),
}


@pytest.mark.parametrize("name", list(ERRORS))
def test_second_order_truth_follows_the_nonlinear_navigator(name):
    case, dth, dv, tilt, heading, bounds = ERRORS[name]
    lat, v, yaw, h = CASES[case]
    pair = nl.Pair(lat, 0.0, 0.0, 300.0, v, 0.0, 0.0, yaw, nl.Motion(0.0))
    dx0 = np.zeros(93)
    dx0[:3] = [dth, -dth, 0.0]
    dx0[3:6] = [tilt, -tilt, math.radians(heading)]
    dx0[6:8] = [dv, -dv]
    T = 300.0
    ts, truth, wb, fb, errs = nl.run(pair, dx0, np.zeros(93), T, h)
    dyn = build(nl.trajectory_dataset(ts, truth, wb, fb), {"p0": "fighter"})
    dyn.attitude_terms = True
    lin, non = _propagate(dyn, dx0, T, 2.0)  # 2 s steps (the navigator: RK4 at h)
    ref = errs[-1]
    # the navigator reads dphi as vee((C - C^T)/2), not the rotation vector: at 20 deg the
    # heading's definitions differ by 7e-3 rad, so the attitude is compared only at 0.5 deg
    for sl, bound in zip((slice(6, 8), slice(0, 3), slice(3, 5)), bounds, strict=True):
        if bound is None:
            continue
        e_nl, e_lin = np.abs(non[sl] - ref[sl]).max(), np.abs(lin[sl] - ref[sl]).max()
        assert e_nl < bound * e_lin, (name, sl, e_nl, e_lin)
    assert np.abs(non[6:8] - ref[6:8]).max() < 0.03 * np.abs(ref[6:8]).max()
