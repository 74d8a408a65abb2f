"""Lever arms, sensor-to-body rotation and the measurement Jacobians (LC, NHC, TC) against
finite differences of the measurement functions."""

import numpy as np
import pytest
from ins_helpers import nav_from_truth

from navsofe import earth, frames
from navsofe.analysis.evaluation import solution_point
from navsofe.earth import enu_offset as pos_residual_enu
from navsofe.frames import dcm_euler321 as rot_rpy
from navsofe.ins.aiding import GnssFixes, Nhc
from navsofe.ins.errorstate import StateLayout
from navsofe.ins.navstate import (
    NavState,
    antenna_position,
    antenna_velocity,
    apply_correction,
    sensor_to_body,
)
from navsofe.trajectory.generator import level_turn_trajectory


class _Eng:
    """The part of IntegrationEngine the aiding sources use: records H, y, R."""

    def __init__(self, nav, layout, omega_b):
        self.nav, self.layout, self.omega_b = nav, layout, omega_b
        self.calls = []

    def update(self, kind, comps, H, y, R, gate=None):
        self.calls.append((kind, np.atleast_2d(H), np.asarray(y), R))


def _nav():
    return NavState.from_euler(0.0, 0.7, -1.8, 1600.0, np.array([3.0, 4.0, 0.2]), 0.1, -0.05, 1.2,
                               bg=np.array([1e-3, 0, 0]), ba=np.zeros(3))


def test_sensor_to_body_rotations():
    c = sensor_to_body([[180, 0, 180]])
    assert np.allclose(c, np.diag([-1.0, 1.0, -1.0]))
    # pitch misalignment of the sensor: a level-vehicle specific force seen pitched back
    c2 = sensor_to_body([[0, 10, 0]])
    f_s = rot_rpy(0, np.deg2rad(10), 0) @ np.array([0, 0, -9.8])
    assert np.allclose(c2 @ f_s, [0, 0, -9.8])
    assert np.allclose(sensor_to_body(None), np.eye(3))


def test_antenna_position_and_velocity_in_a_turn():
    nav = _nav()
    lever = np.array([1.0, -0.5, -1.5])
    la, lo, al = antenna_position(nav, lever)
    d = pos_residual_enu(la, lo, al, nav.lat, nav.lon, nav.alt)
    assert np.allclose(d, nav.c_bn @ lever, atol=1e-6)
    w = np.array([0.0, 0.0, 0.5])  # yaw rate
    va = antenna_velocity(nav, lever, w + nav.c_bn.T @ (earth.earth_rate_nav(nav.lat)
                                                        + earth.transport_rate_nav(nav.lat, nav.alt, nav.vel_n)))
    assert np.allclose(va, nav.vel_n + nav.c_bn @ np.cross(w, lever), atol=1e-9)


def _numeric_jacobian(f, nav, lay, eps):
    y0 = f(nav)
    J = np.zeros((len(y0), lay.n))
    for i in range(lay.n):
        dx = np.zeros(lay.n)
        dx[i] = eps[i]
        # computed = true + dx  <=>  nominal corrected by -dx
        J[:, i] = (f(apply_correction(nav, -dx, lay)) - y0) / eps[i]
    return y0, J


EPS = np.array([1e-3] * 3 + [1e-4] * 3 + [1e-6] * 3 + [1e-7] * 3 + [1e-5] * 3)


def test_loosely_coupled_jacobians_with_lever_arm():
    lay = StateLayout()
    nav = _nav()
    lever = np.array([0.8, -0.3, -1.2])
    w = np.array([0.05, -0.02, 0.4])
    z = antenna_position(nav, lever)
    zv = antenna_velocity(nav, lever, w) + 0.1
    fx = GnssFixes(np.array([0.0]), np.array([z[0] + 1e-7]), np.array([z[1]]), np.array([z[2] + 0.3]), zv[None],
                   np.eye(3)[None] * 1e-4, np.eye(3)[None] * 1e-2, lever, gate=None)
    eng = _Eng(nav, lay, w)
    fx.apply(eng, 0.0)
    (_, Hp, yp, _), (_, Hv, yv, _) = eng.calls

    def res_pos(n):
        a = antenna_position(n, lever)
        return pos_residual_enu(fx.lat[0], fx.lon[0], fx.alt[0], *a)

    def res_vel(n):
        # the compensated rate changes with the gyro-bias error: omega_c = omega_true + x_bg
        return zv - antenna_velocity(n, lever, w - (n.bg - nav.bg))

    y0, J = _numeric_jacobian(res_pos, nav, lay, EPS)
    assert np.allclose(y0, yp, atol=1e-9)
    assert np.allclose(Hp, J, atol=2e-3)
    y0v, Jv = _numeric_jacobian(res_vel, nav, lay, EPS)
    assert np.allclose(y0v, yv, atol=1e-9)
    assert np.allclose(Hv, Jv, atol=2e-3)


def test_nhc_jacobian():
    lay = StateLayout()
    nav = _nav()
    eng = _Eng(nav, lay, np.zeros(3))
    Nhc((0.1, 0.1), 0.0, 0.5).apply(eng, 0.0)
    _, H, y, _ = eng.calls[0]

    def res(n):
        return -(n.c_bn.T @ n.vel_n)[1:3]

    y0, J = _numeric_jacobian(res, nav, lay, EPS)
    assert np.allclose(y, y0)
    assert np.allclose(H, J, atol=2e-3)


def test_evaluation_applies_the_lever_arm():
    import xarray as xr

    nav = _nav()
    r, p, h = nav.euler()
    lever = np.array([0.0, -0.05, -0.65])
    ds = xr.Dataset({k: ("time", np.array([v, v])) for k, v in
                     dict(lat=nav.lat, lon=nav.lon, alt=nav.alt, roll=r, pitch=p, heading=h).items()})
    ds["t"] = ("time", np.array([0.0, 1.0]))
    la, lo, al, ok = solution_point(ds, np.array([0.5]), lever)
    z = antenna_position(nav, lever)
    assert ok[0] and np.allclose([la[0], lo[0], al[0]], z, atol=1e-10)


@pytest.fixture(scope="module")
def turn():
    return level_turn_trajectory(0.7, -1.8, 1600.0, 10.0, 5.0, load_factor=1.05, rate=4.0, imu_rate=100.0)


def test_tightly_coupled_jacobians(turn):
    from navsofe.ins.tight import RawAiding, RawEpoch, TightInput

    lay = StateLayout(clock=True)
    nav = nav_from_truth(turn, 2)
    nav.clk = np.array([1000.0, -5.0])
    lever = np.array([0.3, 0.1, -1.0])
    la, lo, al = antenna_position(nav, lever)
    r = earth.geodetic_to_ecef(la, lo, al)
    c_ne = frames.dcm_gps_from_nav(la, lo)
    # four satellites 20 000 km away in various directions (ENU), with velocities
    dirs = np.array([[0.3, 0.4, 0.87], [-0.6, 0.2, 0.77], [0.1, -0.8, 0.59], [0.7, -0.1, 0.71]])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    ps = r + (dirs @ c_ne.T) * 2.0e7
    vs = np.cross(np.array([0, 0, 1.0]), ps) * 1e-4
    ep = RawEpoch(turn["time"].values[2], np.array(["G01", "G02", "G03", "G04"]), np.linalg.norm(ps - r, axis=1) + 5.0,
                  np.full(4, 1.0), ps, vs, np.zeros(4), np.zeros(4))
    inp = TightInput(np.array([ep.t]), [ep], None, (0.5, 0.5), 0.1, 0.0, (0.0, 0.0), "L1", use=np.array([True]))
    w = np.array([0.01, 0.02, 0.3])
    ra = RawAiding(inp, lever, 0.0)
    eng = _Eng(nav, lay, w)
    ra.apply(eng, ep.t)
    (_, Hp, yp, _), (_, Hd, yd, _) = eng.calls

    def run(n):
        e = _Eng(n, lay, w - (n.bg - nav.bg))
        ra.apply(e, ep.t)
        return np.concatenate([e.calls[0][2], e.calls[1][2]])

    eps = np.concatenate([[1e-2] * 3, [1e-3] * 3, [1e-4] * 3, [1e-5] * 3, [1e-4] * 3, [1e-2, 1e-3]])  # y ~ 2e7 m
    y0, J = _numeric_jacobian(run, nav, lay, eps)
    assert np.allclose(y0, np.concatenate([yp, yd]))
    H = np.vstack([Hp, Hd])
    assert np.allclose(H, J, atol=5e-3), np.array2string(np.abs(H - J).max(axis=0), precision=2)


def test_tightly_coupled_inter_system_bias_jacobian(turn):
    """Multi-GNSS: a Galileo and a BeiDou code carry their system's inter-system bias state;
    H against finite differences of the measurement over every state, ISBs included."""
    from navsofe.ins.tight import RawAiding, RawEpoch, TightInput

    lay = StateLayout(clock=True, isb_systems="EC")
    assert lay.n == 19 and lay.names[-2:] == ["isb_E", "isb_C"] and lay.clk == slice(15, 19)
    nav = nav_from_truth(turn, 2)
    nav.clk = np.array([1000.0, -5.0, 12.0, -30.0])
    la, lo, al = antenna_position(nav, np.zeros(3))
    r = earth.geodetic_to_ecef(la, lo, al)
    c_ne = frames.dcm_gps_from_nav(la, lo)
    dirs = np.array([[0.3, 0.4, 0.87], [-0.6, 0.2, 0.77], [0.1, -0.8, 0.59], [0.7, -0.1, 0.71], [0.0, 0.6, 0.8]])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    ps = r + (dirs @ c_ne.T) * 2.0e7
    vs = np.cross(np.array([0, 0, 1.0]), ps) * 1e-4
    svs = np.array(["G01", "G02", "E11", "C21", "C22"])
    isb = np.array([-1, -1, 0, 1, 1])
    lam = np.array([0.19, 0.19, 0.19, 0.192, 0.192])
    pr = np.linalg.norm(ps - r, axis=1) + 5.0 + np.where(isb >= 0, nav.clk[2:][np.maximum(isb, 0)], 0.0)
    ep = RawEpoch(turn["time"].values[2], svs, pr, np.full(5, 1.0), ps, vs, np.zeros(5), np.zeros(5),
                  np.full(5, 2.5), isb, lam)
    inp = TightInput(np.array([ep.t]), [ep], None, (0.5, 0.5), 0.1, 0.0, (0.0, 0.0), "iono-free",
                     use=np.array([True]), isb_systems="EC")
    assert inp.clock_sigmas == (30.0, 3.0, 10.0, 10.0)
    w = np.array([0.01, 0.02, 0.3])
    ra = RawAiding(inp, np.zeros(3), 0.0)
    eng = _Eng(nav, lay, w)
    ra.apply(eng, ep.t)
    (_, Hp, yp, Rp), (_, Hd, yd, _) = eng.calls
    # the sigma of each code carries its ionosphere-free factor
    assert np.all(np.diag(Rp) > 2.5**2 * 0.5)
    assert np.array_equal(Hp[:, 17:19], -np.array([[0, 0], [0, 0], [1, 0], [0, 1], [0, 1]]))

    def run(n):
        e = _Eng(n, lay, w - (n.bg - nav.bg))
        ra.apply(e, ep.t)
        return np.concatenate([e.calls[0][2], e.calls[1][2]])

    eps = np.concatenate([[1e-2] * 3, [1e-3] * 3, [1e-4] * 3, [1e-5] * 3, [1e-4] * 3, [1e-2, 1e-3, 1e-2, 1e-2]])
    y0, J = _numeric_jacobian(run, nav, lay, eps)
    assert np.allclose(y0, np.concatenate([yp, yd]))
    assert np.allclose(np.vstack([Hp, Hd]), J, atol=5e-3)
