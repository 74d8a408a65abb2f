"""The LN-93 F on the filter's own trajectory (seed §4.4.1, eqs 4.7-4.18; models/ln93/linearize.py).

* e = 0 gives the reference F bit for bit; the navigation block recomputed from (Phi, alpha,
  h, V) equals the model's own Table C.1 block.
* Independent: F on a trajectory offset by the errors equals the F of a model built on the
  offset trajectory (its own term pipeline: frames, radii, Omega^t), entry by entry of the
  navigation block (the specific-force entries, which the EKF takes from the true trajectory,
  left out).
* Finite differences: dF/de_k of ``trajectory_sensitivity`` (complex step) against central
  differences of ``matrices_along``, on a moving, wander-azimuth trajectory.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from navsofe.estimation.system import State, StateSpace
from navsofe.models.base import CompositeDynamics, LinearTimeInvariant
from navsofe.models.ln93 import LN93Dynamics, static_trajectory
from navsofe.models.ln93 import linearize as lz

LAT, ALT, ALPHA = 0.6, 3000.0, 0.4
V = np.array([120.0, -80.0, 6.0])  # true-frame velocity [m/s]
# the navigation-block entries that hold the true specific force A^t
_SPECIFIC_FORCE = [(6, 4), (6, 5), (7, 3), (7, 5), (8, 3), (8, 4)]


def _moving(lat=LAT, alt=ALT, alpha=ALPHA, v=V) -> LN93Dynamics:
    ds = static_trajectory(lat, 0.3, alt, yaw=0.2, wander_angle=alpha)
    ds["vel_t"] = xr.DataArray(np.asarray(v, float)[None, :], dims=("time", "axis"))
    return LN93Dynamics(ds)


def test_zero_error_is_the_reference():
    d = _moving()
    F0, Qc = d.matrices(10.0)
    F, Q2 = d.matrices_along(10.0, np.zeros((2, 93)))
    assert Q2 is Qc
    assert np.array_equal(F[0], F0) and np.array_equal(F[1], F0)
    v = d.terms_at(10.0)
    z = np.zeros(1)
    nav = lz.nav_block(v, z, z, z, np.zeros((1, 3)))[0]
    np.testing.assert_allclose(nav, F0[:9, :9], rtol=0, atol=1e-12 * np.abs(F0[:9, :9]).max())


def test_offset_trajectory_matches_a_model_built_there():
    """e = (dtheta, dV, dh) moves the trajectory to (Phi + dPhi, alpha + dalpha, h + dh, V + dV)
    with (dPhi, dlambda, dalpha) = A(Phi, alpha) dtheta (eqs 4.8, 4.12, 4.14)."""
    d = _moving()
    e = np.zeros(93)
    e[0:3] = [2e-4, -3e-4, 1e-4]  # dtheta [rad] ~ 1 nmi
    e[6:9] = [0.5, -0.3, 0.2]
    e[9] = 40.0
    v = d.terms_at(0.0)
    dlat, dalpha, dh, dV = lz.trajectory_offsets(v, e)
    moved = _moving(LAT + dlat, ALT + dh, ALPHA + dalpha, V + dV)
    F_e = d.matrices_along(0.0, e[None, :])[0][0]
    F_m = moved.matrices(0.0)[0]
    diff = np.abs(F_e[:9, :9] - F_m[:9, :9])
    for i, j in _SPECIFIC_FORCE:
        diff[i, j] = 0.0
    change = np.abs(F_e[:9, :9] - d.matrices(0.0)[0][:9, :9]).max()
    assert change > 1e-7  # the offsets do move F
    assert diff.max() <= 1e-12 * np.abs(F_m[:9, :9]).max(), diff.max()
    # outside the navigation block F stays the reference's
    F0 = d.matrices(0.0)[0]
    outside = np.ones((93, 93), dtype=bool)
    outside[:9, :9] = False
    assert np.array_equal(F_e[outside], F0[outside])


def test_sensitivity_against_central_differences():
    d = _moving()
    t = 5.0
    idx, G = d.trajectory_sensitivity(t)
    assert list(idx) == [0, 1, 2, 6, 7, 8, 9]
    steps = {0: 1e-6, 1: 1e-6, 2: 1e-6, 6: 1e-3, 7: 1e-3, 8: 1e-3, 9: 1.0}
    for k, j in enumerate(idx):
        h = steps[int(j)]
        e = np.zeros((2, 93))
        e[0, j], e[1, j] = h, -h
        F = d.matrices_along(t, e)[0]
        fd = (F[0] - F[1]) / (2 * h)
        assert np.abs(G[k]).max() > 0
        np.testing.assert_allclose(fd, G[k], rtol=0, atol=1e-7 * np.abs(G[k]).max(), err_msg=str(j))


def test_composite_places_the_part_sensitivity():
    d = _moving()
    clock = LinearTimeInvariant(StateSpace([State("b", "m"), State("c", "m/s")], "clk"),
                                np.array([[0.0, 1.0], [0.0, 0.0]]), np.zeros((2, 2)), np.eye(2))
    comp = CompositeDynamics([clock, d])
    idx, G = comp.trajectory_sensitivity(0.0)
    idx0, G0 = d.trajectory_sensitivity(0.0)
    assert list(idx) == list(idx0 + 2)
    assert np.array_equal(G[:, 2:, 2:], G0) and not np.any(G[:, :2, :]) and not np.any(G[:, :, :2])
    assert comp.trajectory_sensitivity(0.0)[1] is G  # cached while the parts' G are the same
    e = np.zeros((1, 95))
    e[0, 3] = 1e-4
    F = comp.matrices_along(0.0, e)[0][0]
    np.testing.assert_array_equal(F[2:, 2:], d.matrices_along(0.0, e[:, 2:])[0][0])
    assert clock.trajectory_sensitivity(0.0) is None
