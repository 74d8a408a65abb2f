"""Strapdown mechanisation: closure on the fighter flight, error injection, LN-93 baro loop."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from navsofe import earth
from navsofe.trajectory.generator import static_trajectory, straight_trajectory
from navsofe.trajectory.strapdown import (
    ImuErrors,
    _prefix,
    corrupt_increments,
    dcm_from_quat,
    ln93_delta0,
    ln93_gains,
    mechanize_trajectory,
    qmul,
    quat_from_dcm,
    quat_from_rotvec,
)

ARCSEC = np.pi / 180 / 3600


def _horizontal_error(res, ds):
    lat = ds["lat"].values
    dn = (res.lat - lat) * (earth.meridian_radius(lat) + ds["alt"].values)
    de = (res.lon - ds["lon"].values) * (earth.transverse_radius(lat) + ds["alt"].values) * np.cos(lat)
    return np.hypot(dn, de)


def _angle_err(a, b):
    return np.abs(np.angle(np.exp(1j * (a - b))))


def test_closure_on_the_two_hour_fighter_flight(fighter100):
    """Ideal dtheta/dv through the mechanisation (altitude aided by truth) reproduce the flight:
    horizontal error < 0.25 m (0.17 m) and attitude error < 1 arcsec after 2 h (issues 4, 12)."""
    ds = fighter100
    res = mechanize_trajectory(ds, vertical="reference")
    np.testing.assert_allclose(res.time, ds["time"].values, atol=1e-9)
    herr = _horizontal_error(res, ds)
    assert herr[-1] < 0.25 and herr.max() < 0.25
    roll, pitch, yaw = res.euler()
    for est, name in ((roll, "roll"), (pitch, "pitch"), (yaw, "yaw")):
        err = _angle_err(est, ds[name].values)
        assert err.max() < 1.0 * ARCSEC, name
    assert np.max(np.abs(res.vel_t - ds["vel_t"].values)) < 0.01
    assert np.max(np.abs(res.wander_angle - ds["wander_angle"].values)) * earth.A < 1.0


def test_closure_with_free_vertical_channel_short(fighter100):
    """Unaided vertical channel over the first 10 minutes (take-off and climb)."""
    ds = fighter100.isel(time=slice(0, 60001), time_imu=slice(0, 60000))
    res = mechanize_trajectory(ds, vertical="free")
    assert np.max(np.abs(res.alt - ds["alt"].values)) < 0.05
    assert _horizontal_error(res, ds).max() < 0.05


@pytest.mark.parametrize("vertical", ["free", "reference"])
def test_sequential_and_waveform_solutions_agree(fighter100, vertical, monkeypatch):
    """The compiled step-by-step solution of the implicit scheme and the NumPy waveform
    iteration over windows (used without numba) converge to the same solution: 5 minutes of
    the climb and turns, with sensor errors."""
    from navsofe.trajectory import strapdown as sd

    ds = fighter100.isel(time=slice(0, 30001), time_imu=slice(0, 30000))
    err = ImuErrors(gyro_bias=[1e-5, -2e-5, 3e-5], accel_bias=[1e-3, 2e-3, -1e-3])
    a = mechanize_trajectory(ds, vertical=vertical, errors=err)
    monkeypatch.setattr(sd, "_compiled", lambda: False)
    b = mechanize_trajectory(ds, vertical=vertical, errors=err)
    assert np.max(np.abs(a.lat - b.lat)) * earth.A < 1e-6 and np.max(np.abs(a.lon - b.lon)) * earth.A < 1e-6
    assert np.max(np.abs(a.alt - b.alt)) < 1e-6
    assert np.max(np.abs(a.vel_t - b.vel_t)) < 1e-8
    assert np.max(np.abs(a.quat - b.quat)) < 1e-11
    assert np.max(np.abs(a.wander_angle - b.wander_angle)) * earth.A < 1e-6


def test_closure_at_trajectory_rate_below_imu_rate():
    """A 1 Hz trajectory: the reference altitude is Hermite-interpolated to the IMU times."""
    from navsofe.trajectory.generator import generate_plan
    from navsofe.trajectory.profile import plan_profile

    spec = {"initial": {"lat": 45.0, "lon": 0.0, "alt": 1000.0, "speed": 200.0, "heading": 45.0},
            "segment": [{"type": "climb", "to_alt": 3000.0, "angle": 10.0},
                        {"type": "turn", "bank": 60.0, "heading_change": 270.0},
                        {"type": "roll", "angle": 720.0},
                        {"type": "pull-up", "angle": 30.0, "hold": 5.0},
                        {"type": "straight", "duration": 60.0}]}
    ds = generate_plan(plan_profile(spec), rate=1.0, imu_rate=100.0)
    res = mechanize_trajectory(ds, vertical="reference")
    sub = slice(None, None, 100)
    assert _horizontal_error(
        type(res)(res.time[sub], res.lat[sub], res.lon[sub], res.alt[sub],
                  res.wander_angle[sub], res.vel_t[sub], res.quat[sub]), ds).max() < 0.05
    roll, pitch, yaw = res.euler()
    assert _angle_err(yaw[sub], ds["yaw"].values).max() < 0.1 * ARCSEC


# -- error injection: closed-form Schuler results --------------------------------------------
# Titterton & Weston, Strapdown Inertial Navigation Technology, 2nd ed., §12.3-12.4;
# Groves, Principles of GNSS, Inertial and Multisensor Integrated Navigation, 2nd ed., §14.2;
# ../shared/data/REFERENCE_NUMBERS.md §1-2.


@pytest.fixture(scope="module")
def static_equator():
    return static_trajectory(0.0, 0.0, 0.0, 2 * 3600.0, rate=10.0, imu_rate=10.0)


def test_accelerometer_bias_gives_schuler_oscillation(static_equator):
    """delta x = (b / omega_s^2)(1 - cos omega_s t), omega_s^2 = g / R (REFERENCE §2 [D]).

    At the equator the Earth rate is horizontal, so the north channel is decoupled and the
    single-channel formula is exact to first order."""
    ds = static_equator
    b = 1e-3  # m/s^2 (about 100 micro-g) on body x = north (heading 0)
    res = mechanize_trajectory(ds, vertical="reference", errors=ImuErrors(accel_bias=[b, 0, 0]))
    rm = earth.meridian_radius(0.0)
    ws = np.sqrt(earth.normal_gravity(0.0, 0.0) / rm)
    dn = res.lat * rm
    expected = b / ws**2 * (1 - np.cos(ws * res.time))
    assert np.max(np.abs(expected)) > 1200.0  # peak 2 b / omega_s^2 (REFERENCE: 1274 m at 100 ug)
    assert np.max(np.abs(dn - expected)) < 1e-3 * np.max(expected)
    assert np.max(np.abs(res.lon)) * earth.A < 1.0  # no east error


def _psi_model(lat, g, rm, rt, eps_n, acc_n, t):
    """Psi-angle error model of a stationary INS (Benson 1975; T&W §12.3.3), vertical removed.

    x = [dr_E, dr_N, dv_E, dv_N, psi_E, psi_N, psi_U]; psi' = -Omega x psi - eps^n,
    dv' = -psi x f^n - 2 Omega x dv - (g/R) dr + nabla^n, dr' = dv, f^n = (0, 0, g)."""
    om = earth.OMEGA * np.array([0.0, np.cos(lat), np.sin(lat)])
    F = np.zeros((7 + 6, 7 + 6))
    F[0, 2] = F[1, 3] = 1.0
    F[2, 0] = -g / rt
    F[3, 1] = -g / rm
    # -psi x f with f = (0,0,g): (-g psi_N, g psi_E, 0)
    F[2, 5] = -g
    F[3, 4] = g
    # -2 Omega x dv (horizontal rows, dv_U = 0)
    W = np.array([[0, -om[2], om[1]], [om[2], 0, -om[0]], [-om[1], om[0], 0]])
    F[2:4, 2:4] = -2 * W[:2, :2]
    F[4:7, 4:7] = -W
    F[4:7, 7:10] = -np.eye(3)  # gyro bias (nav axes)
    F[2:4, 10:12] = np.eye(2)  # accel bias (nav axes, horizontal)
    x0 = np.concatenate([np.zeros(7), eps_n, acc_n[:2], [0.0]])
    F[12, 12] = 0.0
    return np.array([expm(F * tk) @ x0 for tk in t])


def test_gyro_bias_against_closed_form_and_psi_model(static_equator):
    """East gyro bias eps: delta x_N = -R eps (t - sin(omega_s t)/omega_s) (REFERENCE §2 [D]),
    plus the Earth-rate coupling the single-channel form ignores (psi-angle model)."""
    ds = static_equator
    eps = np.radians(0.01) / 3600.0  # 0.01 deg/h
    res = mechanize_trajectory(ds, vertical="reference", errors=ImuErrors(gyro_bias=[0, eps, 0]))
    rm = earth.meridian_radius(0.0)
    rt = earth.transverse_radius(0.0)
    g = earth.normal_gravity(0.0, 0.0)
    ws = np.sqrt(g / rm)
    dn = res.lat * rm
    de = res.lon * rt
    t = res.time
    closed = -rm * eps * (t - np.sin(ws * t) / ws)
    i1h = 36000
    # single channel at 1 h (Earth-rate coupling ~ (Omega t)^2 / 6 ~ 1 %)
    assert dn[i1h] == pytest.approx(closed[i1h], rel=0.02)
    # REFERENCE §2: 1353 m at 1 h for 0.01 deg/h (R = 6371 km, g = 9.80665)
    assert abs(dn[i1h]) == pytest.approx(1353.0, rel=0.02)
    # the full linear model, every 10 min over 2 h: body (x N, y E, z D) -> ENU
    idx = np.arange(0, len(t), 6000)
    x = _psi_model(0.0, g, rm, rt, np.array([eps, 0.0, 0.0]), np.zeros(3), t[idx])
    scale = np.max(np.abs(x[:, 1]))
    assert np.max(np.abs(dn[idx] - x[:, 1])) < 2e-3 * scale
    assert np.max(np.abs(de[idx] - x[:, 0])) < 2e-3 * scale


def test_scale_factor_injection_matches_equivalent_bias(static_equator):
    """At rest the gyros sense only Earth rate, so a scale factor s acts as a bias s * omega."""
    ds = static_equator.isel(time=slice(0, 3601), time_imu=slice(0, 3600))
    s = np.array([2e-4, -1e-4, 3e-4])
    w = ds["omega_ib_b"].values[0]
    r1 = mechanize_trajectory(ds, errors=ImuErrors(gyro_scale=s))
    r2 = mechanize_trajectory(ds, errors=ImuErrors(gyro_bias=s * w))
    np.testing.assert_allclose(r1.lat, r2.lat, rtol=0, atol=1e-15)
    np.testing.assert_allclose(r1.quat, r2.quat, rtol=0, atol=1e-13)
    dth, dv = corrupt_increments(np.ones((2, 3)), np.ones((2, 3)), 0.1,
                                 accel_scale=np.diag([1.0, 2.0, 3.0]), accel_bias=[1.0, 0, 0])
    np.testing.assert_allclose(dv, [[2.1, 3.0, 4.0]] * 2)
    np.testing.assert_allclose(dth, np.ones((2, 3)))


def test_pyins_eastward_flight_gyro_drift():
    """pyins examples/error_dynamics.ipynb (REFERENCE §1 [P]): level flight east at 90 m/s,
    30 N 30 E, 48 h. A north gyro bias of 1e-7 rad/s gives an east error growing at
    A eps cos^2(phi) = 1.722 km/h (82.5 km at 48 h); a down gyro bias 0.994 km/h (47.5 km,
    'slightly lower because of sinusoidal modulations')."""
    lat = np.radians(30.0)
    ds = straight_trajectory(lat, np.radians(30.0), 0.0, np.radians(90.0), 90.0, 48 * 3600.0,
                             rate=1.0, imu_rate=1.0)
    rt = earth.transverse_radius(lat)
    t_h = ds["time"].values / 3600.0
    # heading east: body x = east, y = south, z = down
    north = mechanize_trajectory(ds, errors=ImuErrors(gyro_bias=[0.0, -1e-7, 0.0]))
    de = (north.lon - ds["lon"].values) * rt * np.cos(lat)
    slope = np.polyfit(t_h, de, 1)[0] / 1e3
    assert slope == pytest.approx(1.722, rel=0.01)
    assert de[-1] / 1e3 == pytest.approx(82.5, rel=0.03)
    down = mechanize_trajectory(ds, errors=ImuErrors(gyro_bias=[0.0, 0.0, 1e-7]))
    de = (down.lon - ds["lon"].values) * rt * np.cos(lat)
    assert abs(np.polyfit(t_h, de, 1)[0] / 1e3) == pytest.approx(0.994, rel=0.01)
    assert 45.0 < abs(de[-1]) / 1e3 < 47.5


# -- LN-93 baro-damped vertical channel (seed §3.1.2) ----------------------------------------


def test_ln93_gains_and_delta0_logic():
    k1, k2, k3, k4 = ln93_gains(np.array([0.0]), np.array([30.0]))
    assert k1[0] == pytest.approx(0.03) and k3[0] == pytest.approx(2e-6) and k4[0] == 0.0
    assert k2[0] == pytest.approx(2 * 32.08744 * 0.3048 / earth.A + 4e-4)
    # |V_z| = 30 ft/s with Delta_0 = 30: lambda_1 = 200 s, k4 = 1/2 (eqs 3.15, 3.19)
    k1, _, _, k4 = ln93_gains(np.array([30 * 0.3048]), np.array([30.0]))
    assert k1[0] == pytest.approx(3 / 200) and k4[0] == pytest.approx(0.5)
    # eq 3.14: +8 while Delta_0 <= Delta, -8 while above and > 38, else back to 30
    t = np.arange(8.0)
    vz = np.array([50, 50, 50, 0, 0, 0, 0, 0]) * 0.3048
    d0, last, t_next = ln93_delta0(t, vz, 30.0, 0.0)
    np.testing.assert_allclose(d0, [38, 46, 54, 46, 38, 30, 30, 30])
    assert last == 30.0 and t_next == 8.0


def _ln93_linear(dh0, t, k1, k2, k3, k4, g0_over_a):
    """Rows 9-13 of the LN-93 error model (seed Table C.1, errata App. F), delta h_c = 0.

    x = [dVz, dh, dh_L, dS3, dS4]."""
    F = np.zeros((5, 5))
    F[0, 1] = 2 * g0_over_a
    F[0, 2] = -k2
    F[0, 3] = -1.0
    F[0, 4] = k2
    F[1, 0] = 1.0
    F[1, 2] = -k1
    F[1, 4] = k1 - 1.0
    F[2, 1] = 1.0
    F[2, 2] = -1.0
    F[3, 2] = k3
    F[3, 4] = -k3
    F[4, 1] = k4
    F[4, 2] = -k4
    F[4, 4] = k4 - 1.0
    x0 = np.array([0.0, dh0, dh0, 0.0, 0.0])  # the lagged altitude starts at the altitude
    return np.array([expm(F * tk) @ x0 for tk in t])


def test_baro_loop_linearises_to_the_ln93_error_model():
    """An initial altitude error on a static trajectory decays as rows 9-13 of F predict."""
    ds = static_trajectory(np.radians(45.0), 0.0, 0.0, 1200.0, rate=10.0, imu_rate=10.0)
    dh0 = 10.0
    d0 = ds.isel(time=0)
    from navsofe.trajectory.strapdown import strapdown

    res = strapdown(ds["dtheta"].values, ds["dv"].values, 0.1, float(d0["lat"]), 0.0, dh0, 0.0,
                    d0["vel_t"].values, 0.0, 0.0, 0.0, vertical="baro",
                    alt_ref=np.zeros(len(ds["time"])), baro_lag=1.0)
    k1, k2, k3, k4 = ln93_gains(np.array([0.0]), np.array([30.0]))
    g = earth.normal_gravity(np.radians(45.0), 0.0)
    idx = np.arange(0, len(res.time), 300)
    x = _ln93_linear(dh0, res.time[idx], k1[0], k2[0], k3[0], k4[0], g / earth.A)
    # the mechanisation uses the normal-gravity free-air gradient; the model 2 g0 / a
    assert np.max(np.abs(res.alt[idx] - x[:, 1])) < 0.002 * dh0
    assert np.max(np.abs(res.vel_t[idx, 2] - x[:, 0])) < 0.01 * np.max(np.abs(x[:, 0]))
    assert abs(res.alt[-1]) < 0.5 * dh0  # damped (lambda_1 = 100 s)


def test_baro_loop_bounds_an_accelerometer_bias(fighter100):
    """Free, the vertical channel diverges; the LN-93 loop holds a 50 ug z bias to metres."""
    ds = fighter100.isel(time=slice(0, 180001), time_imu=slice(0, 180000))  # 30 min
    err = ImuErrors(accel_bias=[0.0, 0.0, 50e-6 * 9.80665])
    free = mechanize_trajectory(ds, vertical="free", errors=err)
    baro = mechanize_trajectory(ds, vertical="baro", errors=err)
    ideal = mechanize_trajectory(ds, vertical="baro")
    h = ds["alt"].values
    assert np.max(np.abs(free.alt - h)) > 100.0
    assert np.max(np.abs(baro.alt - h)) < 5.0
    assert np.max(np.abs(ideal.alt - h)) < 0.05
    assert _horizontal_error(ideal, ds).max() < 0.1


# -- quaternion utilities --------------------------------------------------------------------


def test_quaternion_helpers():
    rng = np.random.default_rng(1)
    phi = rng.normal(size=(50, 3)) * 0.3
    q = quat_from_rotvec(phi)
    seq = [q[0]]
    for k in range(1, 50):
        seq.append(qmul(seq[-1], q[k]))
    np.testing.assert_allclose(_prefix(q, qmul), np.array(seq), atol=1e-14)
    c = dcm_from_quat(seq[-1])
    np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-13)
    q2 = quat_from_dcm(c)
    np.testing.assert_allclose(np.abs(q2 @ seq[-1]), 1.0, atol=1e-13)
    # small-angle series branch agrees with the closed form
    tiny = np.array([[1e-4, -2e-4, 3e-4]])
    a = np.linalg.norm(tiny)
    exact = np.concatenate([[np.cos(a / 2)], np.sin(a / 2) * tiny[0] / a])
    np.testing.assert_allclose(quat_from_rotvec(tiny)[0], exact, atol=1e-17)
