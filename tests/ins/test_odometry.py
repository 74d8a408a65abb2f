"""Odometer aiding of the INS filter (navsofe.ins.odometry): the measurement's Jacobian against
finite differences of the feedback, a known scale factor recovered on a synthetic run, the
outage drift it removes, and the run that gets no odometer sample (item 7's rule)."""

import numpy as np
import pytest
import xarray as xr
from synthetic_runs import T0, ground_run, horizontal_error, settings

from navsofe.errors import UserError
from navsofe.ins.errorstate import StateLayout
from navsofe.ins.navstate import NavState, apply_correction
from navsofe.ins.odometry import Odometer
from navsofe.ins.pipeline import process
from navsofe.ins.settings import ConstraintSettings, OdometrySettings, OutageSettings

K_TRUE = 0.03  # the odometer reads 3 % high
SEGMENTS = [{"type": "accelerate", "to_speed": 12.0, "rate": 1.0}, {"type": "straight", "duration": 15.0},
            {"type": "turn", "rate": 5.0, "heading_change": 90.0}, {"type": "straight", "duration": 20.0}]


class _Eng:
    def __init__(self, nav, layout):
        self.nav, self.layout, self.omega_b, self.rec = nav, layout, np.array([0.01, -0.02, 0.1]), []

    def update(self, kind, comp, H, y, R, gate):
        self.rec.append((H[0].copy(), float(y[0])))


def test_odometer_jacobian_matches_finite_differences():
    lay = StateLayout(odometer=True)
    nav = NavState.from_euler(0.0, 0.8, 0.1, 100.0, np.array([7.0, 5.0, 0.3]), 0.05, -0.03, 0.9)
    eng = _Eng(nav, lay)
    odo = Odometer(np.array([-1.0, 1.0]), np.array([10.0, 10.0]), 0.1, np.array([0.5, 0.3, 0.4]), 0.02, max_gap=5.0)
    odo.apply(eng, 0.0)
    H, y0 = eng.rec[-1]
    num = np.zeros(lay.n)
    for i in range(lay.n):
        x = np.zeros(lay.n)
        x[i] = 1e-6
        eng.nav = apply_correction(nav, x, lay)  # the truth for an error x (computed minus true)
        Odometer(odo.t, odo.speed, 0.1, odo.lever, 0.02 + x[lay.odo], max_gap=5.0).apply(eng, 0.0)
        num[i] = (y0 - eng.rec[-1][1]) / 1e-6  # same z: H x = h(truth) - h(nominal)
    # the lever term's attitude Jacobian is neglected (module docstring): 0.1 rad/s x 0.5 m
    assert np.allclose(H, num, atol=0.06) and np.allclose(H[3:6], num[3:6], atol=1e-6)
    assert H[lay.odo] == pytest.approx(num[lay.odo], rel=1e-6)


@pytest.fixture(scope="module")
def odometer_run():
    truth, data = ground_run(SEGMENTS, gnss_rate=10.0, speed0=6.0)
    data.fixes = data.fixes.isel(time=slice(0, None, 10))  # GNSS at 1 Hz, odometer at 10 Hz
    t = truth["time"].values
    rng = np.random.default_rng(3)
    data.odometry = xr.Dataset({"t_gps": ("time", T0 + t),
                                "speed": ("time", (1 + K_TRUE) * truth["speed"].values + rng.normal(size=len(t)) * 0.02)})
    return truth, data


def test_a_known_odometer_scale_factor_is_recovered(odometer_run):
    truth, data = odometer_run
    sol = process(data, settings(odometry=OdometrySettings(enabled=True, sigma=0.02))).solution
    assert "odo_scale" in sol.attrs["state_names"]
    k, sk = sol["odometer_scale"].values[-1], sol["sigma_odometer_scale"].values[-1]
    # measured 0.0300 +- 0.0004 (3 % injected, speed noise 0.02 m/s)
    assert abs(k - K_TRUE) < 3 * sk + 1e-4 and sk < 0.002
    assert abs(sol["odometer_scale_smoothed"].values[0] - K_TRUE) < 3 * sol["sigma_odometer_scale_smoothed"].values[0]
    m = sol["innov_kind"].values == "odometer"
    z = sol["innov_value"].values[m] / sol["innov_sigma"].values[m]
    assert m.sum() > 40 and 0.6 < np.sqrt(np.mean(z**2)) < 1.4  # consistent innovations
    assert horizontal_error(truth, sol).max() < 0.05


def test_the_odometer_bounds_the_outage_drift(odometer_run):
    truth, data = odometer_run
    acc = data.imu["accel"].values.copy()
    acc[:, 0] += 0.05  # a forward accelerometer bias the 8 s before the outage cannot pin down
    biased = type(data)(data.imu.assign(accel=(data.imu["accel"].dims, acc)), data.fixes, odometry=data.odometry)
    out = OutageSettings(enabled=True, start=8.0, duration=20.0, period=100.0, stop_before_end=5.0)
    nhc = ConstraintSettings(nhc=True)
    ins = process(biased, settings(outages=out, constraints=nhc)).solution
    odo = process(biased, settings(outages=out, constraints=nhc, odometry=OdometrySettings(enabled=True, sigma=0.02)))
    e_ins, e_odo = horizontal_error(truth, ins, "").max(), horizontal_error(truth, odo.solution, "").max()
    assert e_odo < 0.3 * e_ins, (e_ins, e_odo)  # measured 1.08 m with NHC alone, 0.19 m with the odometer


def test_configured_odometry_without_a_sample_is_a_user_error(odometer_run):
    _, data = odometer_run
    far = data.odometry.assign(t_gps=data.odometry["t_gps"] + 1e4)
    bare = type(data)(data.imu, data.fixes, odometry=far)
    with pytest.raises(UserError, match="no odometer update was applied"):
        process(bare, settings(odometry=OdometrySettings(enabled=True)))
    sol = process(bare, settings(odometry=OdometrySettings(enabled=True, allow_missing=True))).solution
    assert not np.any(sol["innov_kind"].values == "odometer")
    with pytest.raises(UserError, match="no odometry data"):
        process(type(data)(data.imu, data.fixes), settings(odometry=OdometrySettings(enabled=True)))
