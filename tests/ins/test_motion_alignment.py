"""In-motion alignment (navsofe.ins.motion_alignment) on a synthetic ground run that never stops.

The PROFGEN run starts at 10 m/s, turns, accelerates and turns again (no rest anywhere): the
pipeline must choose the in-motion alignment by itself ([alignment] method = "auto"), recover
the known attitude at the start (velocity matching; the turn makes the matched heading
observable) and follow the truth; asking for the static alignment on it is a one-line error.
"""

import numpy as np
import pytest
from synthetic_runs import T0, ground_run, horizontal_error, settings

from navsofe.errors import UserError
from navsofe.ins.imu_data import ImuData
from navsofe.ins.motion_alignment import velocity_matching, wahba
from navsofe.ins.pipeline import process, static_allan

SEGMENTS = [{"type": "straight", "duration": 3.0}, {"type": "turn", "rate": 10.0, "heading_change": 60.0},
            {"type": "accelerate", "to_speed": 15.0, "rate": 1.0}, {"type": "straight", "duration": 5.0},
            {"type": "turn", "rate": 10.0, "heading_change": -90.0}, {"type": "straight", "duration": 5.0}]


@pytest.fixture(scope="module")
def moving_run():
    return ground_run(SEGMENTS, speed0=10.0)


def _wrap_deg(a):
    return np.rad2deg(np.angle(np.exp(1j * np.asarray(a))))


def test_wahba_recovers_a_known_rotation():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(6, 3))
    from navsofe.frames import dcm_from_rotation_vector

    C = dcm_from_rotation_vector(np.array([0.3, -1.1, 2.0]))
    C_hat, s = wahba(a, a @ C.T)
    assert np.allclose(C_hat, C, atol=1e-12) and s[0] >= s[1] >= s[2] > 0


def test_velocity_matching_recovers_the_attitude(moving_run):
    truth, data = moving_run
    imu = ImuData.from_dataset(data.imu, np.eye(3), T0)
    t = truth["time"].values
    vel = np.stack([truth[k].values for k in ("vel_east", "vel_north", "vel_up")], axis=1)
    w = (t >= 1.0) & (t <= 8.0)  # includes the first turn
    for heading in ("track", "matching"):
        ma = velocity_matching(imu, t[w], vel[w], np.full(w.sum(), 0.02), np.deg2rad(45.0), 100.0, np.zeros(3),
                               heading=heading)
        i = np.flatnonzero(w)[0]
        err = _wrap_deg([ma.roll - truth["roll"].values[i], ma.pitch - truth["pitch"].values[i],
                         ma.heading - truth["yaw"].values[i]])
        # level: 0.03 deg measured (accelerometer white noise 2e-3 m/s^2/sqrt(Hz) over 7 s); heading:
        # the course exactly (no crab), matched 0.17 deg measured
        assert np.all(np.abs(err[:2]) < 0.1), err
        assert abs(err[2]) < 0.5 and abs(err[2]) < 3 * np.rad2deg(ma.sigma_heading) + 0.05, (heading, err)


def test_a_run_that_never_stops_is_aligned_in_motion(moving_run):
    truth, data = moving_run
    res = process(data, settings())
    sol = res.solution
    assert sol.attrs["alignment_method"] == "motion" and sol.attrs["static_duration_s"] == 0.0
    assert sol.attrs["align_time_s"] <= 1.0 + 1e-9  # starts at the first GNSS epoch inside the IMU span
    i = np.searchsorted(truth["time"].values, sol["t"].values - 1e-6)
    # navigation error bounded over the whole run (measured: 6 mm forward, 7 mm smoothed)
    assert horizontal_error(truth, sol, "").max() < 0.05 and horizontal_error(truth, sol).max() < 0.05
    for suf in ("", "_smoothed"):
        dh = _wrap_deg(sol["heading" + suf].values - truth["yaw"].values[i])
        dr = _wrap_deg(sol["roll" + suf].values - truth["roll"].values[i])
        dp = _wrap_deg(sol["pitch" + suf].values - truth["pitch"].values[i])
        assert np.abs(dh).max() < 0.5 and np.abs(dr).max() < 0.2 and np.abs(dp).max() < 0.2, suf
    z = sol["innov_value"].values / sol["innov_sigma"].values
    assert np.sqrt(np.mean(z**2)) < 1.5  # perfect fixes with sigma 0.02: consistent or conservative


def test_static_alignment_asked_for_on_a_moving_record_is_a_user_error(moving_run):
    _, data = moving_run
    s = settings()
    s.alignment.method = "static"
    with pytest.raises(UserError, match="fewer than 50 static IMU samples.*method = 'motion'"):
        process(data, s)
    with pytest.raises(UserError, match="does not start static"):
        static_allan(data, settings())
    with pytest.raises(UserError, match="need a static segment"):
        process(data, settings(noise_from_allan=True))


def test_motion_alignment_on_a_record_that_starts_static():
    truth, data = ground_run([{"type": "hold", "duration": 5.0}, {"type": "accelerate", "to_speed": 8.0, "rate": 1.0},
                              {"type": "straight", "duration": 8.0}])
    s = settings()
    s.alignment.method = "motion"
    sol = process(data, s).solution
    assert sol.attrs["alignment_method"] == "motion" and sol.attrs["align_time_s"] > 5.0
    assert horizontal_error(truth, sol).max() < 0.05
    assert process(data, settings()).solution.attrs["alignment_method"] == "static"  # auto


def test_velocity_matching_while_accelerating_straight():
    """Constant specific force: the matched pairs are all parallel (heading and tilt about that
    direction unobservable); the GNSS-track pairs fix it, and "matching" falls back to them."""
    truth, data = ground_run([{"type": "accelerate", "to_speed": 12.0, "rate": 1.0},
                              {"type": "straight", "duration": 2.0}], speed0=6.0)
    imu = ImuData.from_dataset(data.imu, np.eye(3), T0)
    t = truth["time"].values
    vel = np.stack([truth[k].values for k in ("vel_east", "vel_north", "vel_up")], axis=1)
    w = (t >= 1.0) & (t <= 6.0)
    for heading in ("track", "matching"):
        ma = velocity_matching(imu, t[w], vel[w], np.full(w.sum(), 0.02), np.deg2rad(45.0), 100.0, np.zeros(3),
                               heading=heading)
        i = np.flatnonzero(w)[0]
        err = _wrap_deg([ma.roll - truth["roll"].values[i], ma.pitch - truth["pitch"].values[i],
                         ma.heading - truth["yaw"].values[i]])
        assert ma.heading_source == "track" and np.all(np.abs(err) < [0.1, 0.1, 0.5]), (heading, err)
