"""GPS/INS measurements: analytic H against finite differences of h; geometry checks.

Independent references: central finite differences of each measurement's own h(x, t)
(several geometries: at rest at 45N, straight and level at 250 m/s, a 4-g level turn; several
linearisation points up to km-level INS errors), the first-order position/velocity error
relations (seed eq 4.25 and C_t^g (δV + δθ × V)) built from ``navsofe.frames`` directly, and
finite differences of the true ranges in time for the range rate.
"""

from __future__ import annotations

import numpy as np
import pytest

from navsofe import earth, frames
from navsofe.estimation.system import Schedule
from navsofe.gnss.almanac import Constellation
from navsofe.io.almanac import read_default_almanac
from navsofe.models.base import CompositeDynamics
from navsofe.models.gps import (
    GPSErrorDynamics,
    build_baro,
    build_delta_range,
    build_pseudorange,
    ins_indicated,
)
from navsofe.models.gps.geometry import NominalTrajectory, dcm_gps_from_true
from navsofe.models.ln93 import LN93Dynamics
from navsofe.trajectory.generator import (
    level_turn_trajectory,
    static_trajectory,
    straight_trajectory,
)

LAT = np.radians(45.0)
CONSTELLATION = Constellation(read_default_almanac())


def _trajectories():
    return {
        "static": static_trajectory(LAT, 0.0, 300.0, 900.0, rate=1.0),
        "straight": straight_trajectory(LAT, np.radians(10.0), 7000.0, np.radians(40.0), 250.0, 900.0),
        "turn": level_turn_trajectory(LAT, 0.0, 7000.0, 250.0, 900.0, 4.0),
    }


TRAJ = _trajectories()


def _system(traj, **kw):
    gps = GPSErrorDynamics(traj, None, constellation=CONSTELLATION, **kw)
    ins = LN93Dynamics(traj, p0="fighter")
    return CompositeDynamics([ins, gps]), gps


SYSTEMS = {name: _system(tr) for name, tr in TRAJ.items()}


def _scales(states):
    """Finite-difference steps: large enough that the change of h stands well above its
    rounding floor (a few ulp of the ~4 km/s satellite velocity terms, ~5e-12 m), small
    enough that the truncation error is negligible (the curvature of h is ~1/range)."""
    return np.array([{"rad": 1e-7, "m": 1.0, "m/s": 1e-3}.get(u, 1e-6) for u in states.units])


def _points(dyn, rng, k=3):
    """Linearisation points: nominal (zero) and random errors with km-level INS position errors."""
    n = len(dyn.states)
    pts = [np.zeros(n)]
    names = dyn.states.names
    for _ in range(k):
        x = rng.standard_normal(n) * np.sqrt(np.diag(dyn.initial_covariance()))
        x[names.index("ins.dtheta_x")] = rng.normal(0, 2e-4)  # ~1.3 km
        x[names.index("ins.dtheta_y")] = rng.normal(0, 2e-4)
        x[names.index("ins.dtheta_z")] = rng.normal(0, 1e-3)
        for a in "xyz":
            x[names.index(f"ins.dV_{a}")] = rng.normal(0, 3.0)
        x[names.index("ins.dh")] = rng.normal(0, 100.0)
        pts.append(x)
    return pts


def _fd_jacobian(meas, x, t, step):
    n = len(x)
    m = len(meas.components(t))
    H = np.zeros((m, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = step[j]
        H[:, j] = (meas.h(x + e, t) - meas.h(x - e, t)) / (2 * step[j])
    return H


def _check_fd(meas, dyn, t, rng):
    step = _scales(dyn.states)
    for x in _points(dyn, rng):
        H = meas.jacobian(x, t)
        Hfd = _fd_jacobian(meas, x, t, step)
        # compare the effect of one step of each state, relative to the row's largest effect
        eff, eff_fd = H * step, Hfd * step
        tol = 1e-6 * np.abs(eff).max(axis=1, keepdims=True) + 1e-5 * np.abs(eff) + 1e-12
        assert np.all(np.abs(eff - eff_fd) <= tol), np.abs(eff - eff_fd).max()
        assert np.count_nonzero(H) > 0


@pytest.mark.parametrize("geometry", ["static", "straight", "turn"])
@pytest.mark.parametrize("t", [120.0, 600.0])
def test_pseudorange_jacobian_matches_finite_differences(geometry, t):
    dyn, _ = SYSTEMS[geometry]
    meas = build_pseudorange(dyn, TRAJ[geometry], {}, Schedule(period=10.0), "pr")
    _check_fd(meas, dyn, t, np.random.default_rng(1))


@pytest.mark.parametrize("geometry", ["static", "straight", "turn"])
@pytest.mark.parametrize("model", ["rate", "difference"])
def test_delta_range_jacobian_matches_finite_differences(geometry, model):
    dyn, _ = SYSTEMS[geometry]
    meas = build_delta_range(dyn, TRAJ[geometry], {"model": model}, Schedule(period=10.0), "dr")
    for t in (120.0, 601.0):
        _check_fd(meas, dyn, t, np.random.default_rng(2))


def test_jacobian_with_bias_drift_and_five_channels():
    traj = TRAJ["turn"]
    dyn, gps = _system(traj, channels=5, bias_drift=True)
    assert len(gps.states) == 2 + 5 * 7
    for build in (build_pseudorange, build_delta_range):
        meas = build(dyn, traj, {}, Schedule(period=10.0), "m")
        assert meas.components(300.0) == [f"ch{k}" for k in range(1, 6)]
        _check_fd(meas, dyn, 300.0, np.random.default_rng(3))


def test_batched_h_and_jacobian_equal_single_evaluations():
    dyn, _ = SYSTEMS["turn"]
    rng = np.random.default_rng(4)
    X = np.stack(_points(dyn, rng, 4))
    for build in (build_pseudorange, build_delta_range):
        meas = build(dyn, TRAJ["turn"], {"model": "difference"} if build is build_delta_range else {},
                     Schedule(period=10.0), "m")
        t = 300.0
        Hb, zb = meas.jacobian(X, t), meas.h(X, t)
        assert Hb.shape == (len(X), 4, len(dyn.states))
        for b in range(len(X)):
            np.testing.assert_allclose(Hb[b], meas.jacobian(X[b], t), rtol=0, atol=1e-12)
            np.testing.assert_allclose(zb[b], meas.h(X[b], t), rtol=0, atol=1e-9)
        np.testing.assert_array_equal(meas.jacobian(None, t), meas.jacobian(np.zeros(len(dyn.states)), t))
        np.testing.assert_allclose(meas.h(np.zeros(len(dyn.states)), t), 0.0, atol=1e-8)


def test_nominal_h_structure_clock_and_channel_terms():
    """At x = 0: +1 on clock bias, the channel's atmosphere and code loop (eq 4.26), T on drift."""
    dyn, gps = SYSTEMS["static"]
    names = dyn.states.names
    pr = build_pseudorange(dyn, TRAJ["static"], {}, Schedule(period=10.0), "pr")
    dr = build_delta_range(dyn, TRAJ["static"], {"interval": "0.5 s"}, Schedule(period=10.0), "dr")
    H = pr.jacobian(None, 100.0)
    for k in range(4):
        assert H[k, names.index("gps.clock_bias")] == 1.0
        assert H[k, names.index(f"gps.ch{k + 1}.atm")] == 1.0
        assert H[k, names.index(f"gps.ch{k + 1}.code")] == 1.0
        other = [names.index(f"gps.ch{j + 1}.atm") for j in range(4) if j != k]
        assert np.all(H[k, other] == 0.0)
        # position part equals -(satellite part) mapped through eq 4.25 (unit LOS, |u| = 1)
        u_l = -H[k, [names.index(f"gps.ch{k + 1}.sat_{a}") for a in "xyz"]]
        assert abs(np.linalg.norm(u_l) - 1.0) < 1e-12
    Hd = dr.jacobian(None, 100.0)
    assert np.all(Hd[:, names.index("gps.clock_drift")] == 0.5)
    assert np.all(Hd[:, names.index("gps.clock_bias")] == 0.0)
    assert np.all(Hd[:, [names.index(f"gps.ch{k}.code") for k in range(1, 5)]] == 0.0)


@pytest.mark.parametrize("geometry", ["static", "straight", "turn"])
def test_ins_position_velocity_first_order_relations(geometry):
    """r_ins − r ≈ C_t^g [(R+h) δθ_y, −(R+h) δθ_x, δh] (seed eq 4.25) and
    v_ins − v ≈ C_t^g (δV + δθ × V): checks the signs of eqs 4.8, 4.12, 4.14 under the
    computed-minus-true convention, from ``navsofe.frames`` directly."""
    nom = NominalTrajectory(TRAJ[geometry])
    row = nom.at(450.0)
    lat, lon, alt, alpha = row[:4]
    vel = row[4:7]
    c_tg = frames.DCM_GPS_FROM_LITTON @ frames.dcm_litton_from_true(lat, lon, alpha)
    r0, v0 = ins_indicated(row, None)
    np.testing.assert_allclose(r0, earth.geodetic_to_ecef(lat, lon, alt), atol=1e-9)
    np.testing.assert_allclose(v0, c_tg @ vel, atol=1e-12)
    rng = np.random.default_rng(5)
    for _ in range(5):
        xi = np.concatenate([rng.normal(0, 1e-6, 3), rng.normal(0, 0.1, 3), rng.normal(0, 1.0, 1)])
        r1, v1 = ins_indicated(row, xi)
        dth = xi[:3]
        # radius to the centre along the normal: the meridian/transverse radii (first order)
        rm, rn = earth.meridian_radius(lat) + alt, earth.transverse_radius(lat) + alt
        # eq 4.25 with the local radii: north displacement (M+h) δΦ, east (N+h) cosΦ δλ
        c_tn = frames.dcm_nav_from_true(alpha)
        d_enu = c_tn @ np.array([dth[1], -dth[0], 0.0])  # (R+h)-free direction of eq 4.25
        expect = c_tg @ (c_tn.T @ np.array([rn * d_enu[0], rm * d_enu[1], xi[6]]))
        np.testing.assert_allclose(r1 - r0, expect, rtol=0, atol=1e-6 * np.linalg.norm(expect) + 2e-4)
        expect_v = c_tg @ (xi[3:6] + np.cross(dth, vel))
        np.testing.assert_allclose(v1 - v0, expect_v, rtol=0, atol=1e-4 * np.linalg.norm(expect_v) + 1e-9)


def test_ins_indicated_jacobians_match_finite_differences():
    nom = NominalTrajectory(TRAJ["turn"])
    row = nom.at(333.0)
    rng = np.random.default_rng(6)
    step = np.array([1e-7] * 3 + [1e-3] * 3 + [1.0])
    for xi in (np.zeros(7), np.concatenate([rng.normal(0, 3e-4, 3), rng.normal(0, 5, 3), [200.0]])):
        _, _, J_r, J_v = ins_indicated(row, xi, jacobian=True)
        for j in range(7):
            e = np.zeros(7)
            e[j] = step[j]
            rp, vp = ins_indicated(row, xi + e)
            rm_, vm = ins_indicated(row, xi - e)
            np.testing.assert_allclose((rp - rm_) / (2 * step[j]), J_r[:, j], rtol=0,
                                       atol=1e-7 * np.linalg.norm(J_r[:, j]) + 1e-9)
            np.testing.assert_allclose((vp - vm) / (2 * step[j]), J_v[:, j], rtol=0,
                                       atol=1e-7 * np.linalg.norm(J_v[:, j]) + 1e-9)


def test_range_rate_matches_time_differences_of_true_ranges():
    """The satellites' velocities and the trajectory's velocity agree with the ranges' time
    derivative (central difference over ±1 s on the trajectory's own samples): the nominal of
    the rate model is consistent."""
    dyn, gps = SYSTEMS["straight"]
    nom = gps.nominal
    t = 400.0
    sats = gps.channel_satellites(t)

    def ranges(tt):
        r, _ = nom.ecef(tt)
        s, _ = gps.satellites(tt, sats, r)
        return np.linalg.norm(s - r, axis=-1)

    r, v = nom.ecef(t)
    s, sd = gps.satellites(t, sats, r)
    u = (s - r) / np.linalg.norm(s - r, axis=-1, keepdims=True)
    rate = np.sum(u * (sd - v), axis=-1)
    fd = (ranges(t + 1.0) - ranges(t - 1.0)) / 2.0
    # the time derivative of the Sagnac term (~ω_e |r||ṡ|/c ~ 5e-3 m/s) is left out of the rate
    np.testing.assert_allclose(rate, fd, atol=0.01)
    assert np.abs(rate).max() > 50.0  # a moving geometry


def test_rate_and_difference_models_agree_for_a_short_interval():
    dyn, _ = SYSTEMS["straight"]
    rng = np.random.default_rng(7)
    x = _points(dyn, rng, 1)[1]
    a = build_delta_range(dyn, TRAJ["straight"], {"interval": "0.1 s"}, Schedule(period=10.0), "a")
    b = build_delta_range(dyn, TRAJ["straight"], {"interval": "0.1 s", "model": "difference"},
                          Schedule(period=10.0), "b")
    t = 500.0
    np.testing.assert_allclose(a.h(x, t), b.h(x, t), rtol=2e-2, atol=1e-6)
    np.testing.assert_allclose(a.jacobian(None, t), b.jacobian(None, t), rtol=0, atol=2e-2 * np.abs(a.jacobian(None, t)).max())


def test_baro_is_delta_h():
    dyn, _ = SYSTEMS["static"]
    m = build_baro(dyn, TRAJ["static"], {}, Schedule(period=2.0), "baro")
    H = m.jacobian(None, 10.0)
    assert H.shape == (1, len(dyn.states))
    assert H[0, dyn.states.index("ins.dh")] == 1.0 and np.count_nonzero(H) == 1
    np.testing.assert_allclose(m.noise(10.0), [[1e-4 * 0.3048**2]])


def test_c_tg_columns_are_the_true_axes():
    row = NominalTrajectory(TRAJ["turn"]).at(200.0)
    c = dcm_gps_from_true(row[0], row[1], row[3])
    np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-14)
    up = earth.geodetic_to_ecef(row[0], row[1], 1.0) - earth.geodetic_to_ecef(row[0], row[1], 0.0)
    np.testing.assert_allclose(c[:, 2], up, atol=1e-9)


def test_jacobian_with_the_receiver_error_models():
    """Clock with flicker states, separate ionosphere/troposphere, multipath and SA (docs/gps-ins.md
    §10-§13): H against finite differences of h; the mapped states' columns are g(E) of the
    channel's elevation, SA enters the pseudorange with 1 and the delta-range with T on its rate,
    the flicker states the delta-range with T."""
    from navsofe.gnss.geometry import elevation_azimuth
    from navsofe.models.gps import delays
    from navsofe.models.gps.clock import AllanClock

    traj = TRAJ["straight"]
    dyn, gps = _system(traj, clock=AllanClock.preset("ocxo"), atmosphere="iono-tropo", multipath=True,
                       selective_availability=True)
    assert len(gps.states) == 2 + 6 + 4 * 9
    names = dyn.states.names
    pr = build_pseudorange(dyn, traj, {}, Schedule(period=10.0), "pr")
    for model in ("rate", "difference"):
        dr = build_delta_range(dyn, traj, {"model": model, "interval": "0.5 s"}, Schedule(period=10.0), "dr")
        _check_fd(dr, dyn, 300.0, np.random.default_rng(5))
    _check_fd(pr, dyn, 300.0, np.random.default_rng(6))
    t = 300.0
    ch, _row, r, _v, s, _sd = pr.geometry(t)
    el, _ = elevation_azimuth(r, s)
    H = pr.jacobian(None, t)
    Hd = dr.jacobian(None, t)
    for j, c in enumerate(ch):
        k = c + 1
        assert np.isclose(H[j, names.index(f"gps.ch{k}.iono")], delays.iono_obliquity(el[j]))
        assert np.isclose(H[j, names.index(f"gps.ch{k}.tropo")], delays.black_eisner(el[j]))
        assert np.isclose(H[j, names.index(f"gps.ch{k}.mp")], delays.multipath_sigma(el[j]) / delays.multipath_sigma(np.pi / 2))
        assert H[j, names.index(f"gps.ch{k}.sa")] == 1.0 and H[j, names.index(f"gps.ch{k}.sa_rate")] == 0.0
        assert Hd[j, names.index(f"gps.ch{k}.sa_rate")] == 0.5 and Hd[j, names.index(f"gps.ch{k}.iono")] == 0.0
    assert np.all(Hd[:, [names.index(f"gps.clock_flicker{i}") for i in range(1, 7)]] == 0.5)
    assert np.all(H[:, [names.index(f"gps.clock_flicker{i}") for i in range(1, 7)]] == 0.0)
    # the white-FM phase noise over the count is in the delta-range's R
    assert np.isclose(dr.noise(t)[0, 0] - dr._R, 299792458.0**2 * 8e-20 / 2 * 0.5)
