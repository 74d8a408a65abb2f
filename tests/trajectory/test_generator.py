"""Self-consistency of generated trajectories (issue 4, "How it must be shown").

The checks recompute each relation independently of the generator's own formulas: position by
Simpson quadrature of the output velocity, velocity derivatives by finite differences, Earth
and transport rates from navsofe.earth, DCMs from navsofe.frames.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson

from navsofe import earth, frames
from navsofe.trajectory import generator
from navsofe.trajectory.generator import (
    VARIABLES,
    level_turn_trajectory,
    static_trajectory,
    straight_trajectory,
)


def test_fighter_profile_shape(fighter100):
    ds = fighter100
    assert ds.attrs["duration_s"] == pytest.approx(7200.0, abs=0.2)
    segs = json.loads(ds.attrs["segments"])
    kinds = [s["type"] for s in segs]
    assert kinds[0] == "hold" and kinds[1] == "takeoff" and "land" in kinds
    assert {"turn", "roll", "pull-up", "climb", "descend", "accelerate"} <= set(kinds)
    # starts at 45 N at rest, lands near the take-off point (seed §3.2.3)
    assert np.degrees(ds["lat"][0]) == pytest.approx(45.0)
    assert float(ds["speed"][0]) == 0.0 and float(ds["speed"][-1]) == pytest.approx(0.0, abs=1e-9)
    r0 = earth.geodetic_to_ecef(ds["lat"][0].item(), ds["lon"][0].item(), ds["alt"][0].item())
    r1 = earth.geodetic_to_ecef(ds["lat"][-1].item(), ds["lon"][-1].item(), ds["alt"][-1].item())
    assert np.linalg.norm(r1 - r0) < 2000.0
    assert float(ds["alt"].max()) > 8000.0
    assert float(ds["speed"].max()) > 290.0
    # 4-g turns: peak load factor |f_b,z| / g
    n = -ds["f_b"].sel(axis="z") / ds["gravity"]
    assert 3.9 < float(n.max()) < 6.0


def test_every_variable_has_units_and_long_name(fighter100):
    for name in list(fighter100.data_vars) + ["time", "time_imu"]:
        attrs = fighter100[name].attrs
        assert "units" in attrs and "long_name" in attrs, name
    assert set(VARIABLES) <= set(fighter100.data_vars)
    assert list(fighter100["axis"].values) == ["x", "y", "z"]
    assert fighter100["dtheta"].dims == ("time_imu", "axis")
    np.testing.assert_allclose(np.diff(fighter100["time_imu"].values), 0.01, atol=1e-9)


def test_velocity_integrates_to_position(fighter100):
    """Simpson quadrature of the output velocity reproduces lat/lon/alt/alpha to < 0.01 m."""
    ds = fighter100
    t = ds["time"].values
    lat, alt = ds["lat"].values, ds["alt"].values
    ve, vn, vu = ds["vel_east"].values, ds["vel_north"].values, ds["vel_up"].values
    rm = earth.meridian_radius(lat) + alt
    rt = earth.transverse_radius(lat) + alt
    lat_i = lat[0] + cumulative_simpson(vn / rm, x=t, initial=0.0)
    lon_dot = ve / (rt * np.cos(lat))
    lon_i = ds["lon"].values[0] + cumulative_simpson(lon_dot, x=t, initial=0.0)
    alt_i = alt[0] + cumulative_simpson(vu, x=t, initial=0.0)
    # wander angle: the true frame has no vertical transport rate (seed eq 3.4)
    al_i = ds["wander_angle"].values[0] + cumulative_simpson(-lon_dot * np.sin(lat), x=t,
                                                             initial=0.0)
    assert np.max(np.abs(lat_i - lat) * rm) < 0.01
    assert np.max(np.abs(lon_i - ds["lon"].values) * rt * np.cos(lat)) < 0.01
    assert np.max(np.abs(alt_i - alt)) < 0.01
    assert np.max(np.abs(al_i - ds["wander_angle"].values) * earth.A) < 0.01


def _fd_velocity_derivative(plan, t, delta=1e-3):
    """Fourth-order central difference of the profile velocity v^n(t)."""
    v = {k: generator.kinematics(plan, t + k * delta)["v_n"] for k in (-2, -1, 1, 2)}
    return (-v[2] + 8 * v[1] - 8 * v[-1] + v[-2]) / (12 * delta)


def test_specific_force_is_velocity_derivative_plus_coriolis_minus_gravity(fighter_plan, fighter100):
    """f^n = dv^n/dt + (2 omega_ie^n + omega_en^n) x v^n - g^n (Groves eq 5.54)."""
    ds = fighter100
    t = ds["time"].values[:-1]
    sub = ds.isel(time=slice(0, -1))
    lat, alt = sub["lat"].values, sub["alt"].values
    v_n = np.stack([sub["vel_east"].values, sub["vel_north"].values, sub["vel_up"].values], -1)
    a_n = _fd_velocity_derivative(fighter_plan, t)
    w_ie = earth.earth_rate_nav(lat)
    w_en = earth.transport_rate_nav(lat, alt, v_n)
    g_n = np.zeros_like(v_n)
    g_n[:, 2] = -earth.normal_gravity(lat, alt)
    f_expected = a_n + np.cross(2 * w_ie + w_en, v_n) - g_n
    heading = sub["yaw"].values - sub["wander_angle"].values
    c_nb = frames.dcm_body_from_nav(sub["roll"].values, sub["pitch"].values, heading)
    f_n = np.einsum("nji,nj->ni", c_nb, sub["f_b"].values)  # C_b^n f^b
    assert np.max(np.abs(f_n - f_expected)) < 2e-7
    # true frame: f^t = C_n^t f^n
    c_tn = frames.dcm_nav_from_true(sub["wander_angle"].values)
    f_t = np.einsum("nji,nj->ni", c_tn, f_n)
    assert np.max(np.abs(f_t - sub["f_t"].values)) < 1e-9
    np.testing.assert_allclose(sub["gravity"].values, earth.normal_gravity(lat, alt))


def test_attitude_rates_integrate_to_attitudes(fighter100):
    ds = fighter100
    t = ds["time"].values
    for angle, rate in (("roll", "roll_rate"), ("pitch", "pitch_rate"), ("yaw", "yaw_rate")):
        a = np.unwrap(ds[angle].values)
        err = np.max(np.abs(a[0] + cumulative_simpson(ds[rate].values, x=t, initial=0.0) - a))
        assert err < 1e-6, angle  # 0.2 arcsec over 2 h, 100 Hz Simpson
        # the residual is quadrature error: it shrinks (about h^3-h^4) when the step halves
        a2 = a[::2]
        err2 = np.max(np.abs(a2[0] + cumulative_simpson(ds[rate].values[::2], x=t[::2],
                                                        initial=0.0) - a2))
        assert err < err2 / 6 or err < 1e-10, (angle, err, err2)
    # heading = yaw - wander angle
    h = np.mod(ds["yaw"].values - ds["wander_angle"].values, 2 * np.pi)
    d = np.angle(np.exp(1j * (h - ds["heading"].values)))
    assert np.max(np.abs(d)) < 1e-12


def test_body_rate_matches_attitude_derivative(fighter_plan, fighter100):
    """omega_ib^b - C_t^b omega_it^t equals the body rate of C_t^b from finite differences."""
    ds = fighter100.isel(time=slice(10000, 600000, 997))
    lat, alt, al = ds["lat"].values, ds["alt"].values, ds["wander_angle"].values
    v_n = np.stack([ds["vel_east"].values, ds["vel_north"].values, ds["vel_up"].values], -1)
    # omega_it^t = C_n^t (omega_ie^n + omega_en^n + (0, 0, alpha'))
    rt = earth.transverse_radius(lat) + alt
    w_in = earth.earth_rate_nav(lat) + earth.transport_rate_nav(lat, alt, v_n)
    w_in[:, 2] += -v_n[:, 0] * np.tan(lat) / rt
    c_tn = frames.dcm_nav_from_true(al)
    w_it = np.einsum("nji,nj->ni", c_tn, w_in)
    assert np.max(np.abs(w_it[:, 2] - earth.OMEGA * np.sin(lat))) < 1e-15
    c_tb = frames.dcm_body_from_true(ds["roll"].values, ds["pitch"].values, ds["yaw"].values)
    w_tb_b = ds["omega_ib_b"].values - np.einsum("nij,nj->ni", c_tb, w_it)
    # finite-difference Euler rates -> body rates (independent of the generator's formula)
    dlt = 1e-4
    kp = generator.kinematics(fighter_plan, ds["time"].values + dlt)
    km = generator.kinematics(fighter_plan, ds["time"].values - dlt)
    alpha_dot = -v_n[:, 0] * np.tan(lat) / rt
    cp = frames.dcm_body_from_true(kp["roll"], kp["pitch"], kp["heading"] + al + alpha_dot * dlt)
    cm = frames.dcm_body_from_true(km["roll"], km["pitch"], km["heading"] + al - alpha_dot * dlt)
    # dC_t^b/dt = -[w_tb^b x] C_t^b
    dc = (cp - cm) / (2 * dlt)
    skew = -dc @ np.swapaxes(c_tb, 1, 2)
    w_fd = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], -1)
    assert np.max(np.abs(w_fd - w_tb_b)) < 1e-7


def test_imu_increments_integrate_body_rate_and_specific_force(fighter100):
    ds = fighter100
    # cumulative increments vs Simpson quadrature of the 100 Hz body rate and specific force
    t = ds["time"].values
    for inc, y in (("dtheta", "omega_ib_b"), ("dv", "f_b")):
        cum = cumulative_simpson(ds[y].values, x=t, axis=0, initial=0.0)[2::2]
        inc_cum = np.cumsum(ds[inc].values, 0)[1::2]
        assert np.max(np.abs(inc_cum - cum)) < 1e-5, inc


def test_static_trajectory_senses_gravity_and_earth_rate():
    lat = np.radians(45.0)
    ds = static_trajectory(lat, 0.1, 120.0, duration=60.0, rate=1.0, heading=0.0, imu_rate=100.0)
    g = earth.normal_gravity(lat, 120.0)
    np.testing.assert_allclose(ds["f_b"].values, np.tile([0, 0, -g], (61, 1)), atol=1e-12)
    w = [earth.OMEGA * np.cos(lat), 0.0, -earth.OMEGA * np.sin(lat)]  # x north, z down
    np.testing.assert_allclose(ds["omega_ib_b"].values, np.tile(w, (61, 1)), atol=1e-18)
    np.testing.assert_allclose(ds["dtheta"].values, np.tile(np.array(w) * 0.01, (6000, 1)),
                               atol=1e-18)
    assert np.all(ds["lat"].values == lat) and np.all(ds["alt"].values == 120.0)


def test_straight_flight_at_45n_keeps_latitude():
    lat = np.radians(45.0)
    ds = straight_trajectory(lat, 0.0, 3000.0, np.radians(90.0), 200.0, duration=600.0)
    assert np.max(np.abs(ds["lat"].values - lat)) < 1e-14
    rt = earth.transverse_radius(lat) + 3000.0
    np.testing.assert_allclose(ds["lon"].values, 200.0 * ds["time"].values / (rt * np.cos(lat)),
                               rtol=1e-10)  # cumulative-sum rounding over 60 000 steps
    # wander angle rate -lambda' sin L
    np.testing.assert_allclose(ds["wander_angle"].values, -ds["lon"].values * np.sin(lat),
                               rtol=1e-10)
    assert np.max(np.abs(ds["roll"].values)) < 1e-12


def test_four_g_level_turn():
    lat = np.radians(45.0)
    ds = level_turn_trajectory(lat, 0.0, 5000.0, 250.0, duration=120.0, load_factor=4.0)
    np.testing.assert_allclose(ds["roll"].values, np.arccos(0.25), atol=1e-12)
    g = earth.normal_gravity(lat, 0.0)
    r = g * np.tan(np.arccos(0.25)) / 250.0  # coordinated turn rate g tan(phi) / V
    np.testing.assert_allclose(np.unwrap(ds["heading"].values), r * ds["time"].values,
                               rtol=1e-12, atol=1e-12)
    fmag = np.linalg.norm(ds["f_b"].values, axis=1)
    # 4 g_ref up to the small difference between normal gravity at 5 km and g_ref
    assert np.all(np.abs(fmag / g - 4.0) < 0.01)
    assert np.max(np.abs(ds["alt"].values - 5000.0)) < 1e-9
