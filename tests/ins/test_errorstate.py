"""The error-state F against finite differences of the strapdown mechanisation.

A perturbed navigation state (error dx0, computed minus true) and the true one are both
mechanised with the same increments for T seconds; their difference, expressed in the error
coordinates, must equal Phi(T) dx0 where Phi is the product of discretize(F, 0, dt) along the
trajectory (to the second-order terms of the perturbation).
"""

import numpy as np
import pytest
from ins_helpers import nav_from_truth

from navsofe import earth
from navsofe.estimation.discretize import Structure, discretize
from navsofe.ins.errorstate import StateLayout, error_dynamics
from navsofe.ins.imu_model import ImuErrorModel, TriadModel
from navsofe.ins.navstate import apply_correction, propagate
from navsofe.trajectory.generator import level_turn_trajectory, straight_trajectory


def _error(comp, true):
    """Error coordinates of a computed state relative to the true one."""
    rm = earth.meridian_radius(true.lat) + true.alt
    rt = earth.transverse_radius(true.lat) + true.alt
    dr = np.array([(comp.lon - true.lon) * rt * np.cos(true.lat), (comp.lat - true.lat) * rm, comp.alt - true.alt])
    dv = comp.vel_n - true.vel_n
    E = comp.c_bn @ true.c_bn.T  # = exp([psi x])
    psi = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    return np.concatenate([dr, dv, psi, -(comp.bg - true.bg), -(comp.ba - true.ba)])


@pytest.mark.parametrize("kind", ["turn", "straight"])
def test_F_matches_finite_difference_of_strapdown(kind):
    if kind == "turn":
        ds = level_turn_trajectory(0.7, -1.8, 1600.0, 60.0, 20.0, load_factor=1.5, rate=100.0, imu_rate=100.0)
    else:
        ds = straight_trajectory(0.7, -1.8, 1600.0, 0.8, 200.0, 20.0, rate=100.0, imu_rate=100.0)
    lay = StateLayout()
    model = ImuErrorModel(TriadModel(0.0, 0.0), TriadModel(0.0, 0.0))
    dt = 0.01
    n_steps = 400  # 4 s
    dth = ds["dtheta"].values[:n_steps]
    dv = ds["dv"].values[:n_steps]
    true0 = nav_from_truth(ds, 0)
    true_end, res = propagate(true0, dth, dv, dt)
    # Phi along the true trajectory, F every 0.05 s from the mechanised states
    Phi = np.eye(lay.n)
    st = Structure.dense(lay.n)
    g = 5
    from navsofe import frames
    from navsofe.trajectory.strapdown import dcm_from_quat

    for j0 in range(0, n_steps, g):
        j = j0 + g // 2
        c_bn = frames.dcm_nav_from_true(res.wander_angle[j]) @ dcm_from_quat(res.quat[j])
        f_n = c_bn @ (dv[j0:j0 + g].sum(0) / (g * dt))
        v_n = frames.dcm_nav_from_true(res.wander_angle[j]) @ res.vel_t[j]
        F, Q = error_dynamics(lay, model, res.lat[j], res.alt[j], v_n, f_n, c_bn)
        Phi = discretize(F, Q, g * dt, st).phi() @ Phi
    scales = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1, 1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4, 1e-2, 1e-2, 1e-2]
    for i, s in enumerate(scales):
        dx0 = np.zeros(lay.n)
        dx0[i] = s
        comp0 = apply_correction(true0, -dx0, lay)  # computed = true + error
        comp_end, _ = propagate(comp0, dth, dv, dt)
        # the computed mechanisation compensates its (wrong) bias estimate: comp.bg = -dx0_bg
        got = _error(comp_end, true_end)
        want = Phi @ dx0
        tol = 0.02 * np.abs(want) + 2e-3 * np.max(np.abs(want)) + 1e-9
        assert np.all(np.abs(got - want) <= tol), (i, got, want)
