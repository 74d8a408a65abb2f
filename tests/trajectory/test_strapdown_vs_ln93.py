"""Error injection: sensor biases through the strapdown mechanisation vs the LN-93 linear model.

The independent check that issues 3 and 4 share. A known gyro bias and accelerometer bias are
put into the ideal increments of a generated trajectory; the strapdown (vertical channel aided
by the true altitude) turns them into navigation errors; the LN-93 model, linearised about the
same trajectory, predicts those errors as x(t) = Phi(t, 0) x0 with x0 holding only the two bias
states. Both are compared in the seed's navigation-frame outputs (eqs 3.26-3.38: latitude and
longitude errors in ft, velocity errors in ft/s, tilts and azimuth error in arcsec).

Sign conventions: LN-93 error states are "computed minus true"; so are the strapdown's. The
LN-93 gyro drift states follow Litton's platform-drift convention: the computed (platform)
frame drifts at +b, so a gyro whose output exceeds the true rate by eps is the state b = -eps
(the accelerometer bias states have the instrument sign: they match with +b). This test is what
established it (docs/ln93-model.md, "Sign of the gyro error states").
"""

import numpy as np
import pytest

from navsofe import frames
from navsofe.estimation.discretize import Discretizer, Structure
from navsofe.models.ln93 import LN93Dynamics
from navsofe.trajectory.generator import static_trajectory, straight_trajectory
from navsofe.trajectory.strapdown import ImuErrors, mechanize_trajectory

FT = 0.3048
ARCSEC = np.pi / 180 / 3600
EPS = np.radians(0.01) / 3600  # 0.01 deg/h gyro bias
BA = 50e-6 * 9.80665  # 50 ug accelerometer bias


def strapdown_errors(ds, res, times):
    """Navigation-frame errors of the strapdown solution at ``times`` (seed units)."""
    t_nav = res.time
    k = np.searchsorted(t_nav, times - 1e-9)
    kt = np.searchsorted(ds["time"].values, times - 1e-9)
    lat_t = ds["lat"].values[kt]
    lon_t = ds["lon"].values[kt]
    r_e = 6378137.0 * (1 - (1 / 298.257223563) * np.sin(lat_t) ** 2) / FT
    out = {
        "lat_error": (res.lat[k] - lat_t) * r_e,
        "lon_error": (res.lon[k] - lon_t) * np.cos(lat_t) * r_e,
    }
    # velocities: true-frame components to east/north with each solution's own wander angle
    v_nav = np.einsum("kij,kj->ki", frames.dcm_nav_from_true(res.wander_angle[k]), res.vel_t[k])
    v_true = np.stack([ds["vel_east"].values[kt], ds["vel_north"].values[kt], ds["vel_up"].values[kt]], -1)
    dv = (v_nav - v_true) / FT
    out["vel_east_error"], out["vel_north_error"] = dv[:, 0], dv[:, 1]
    # attitude: C_t^p = C_b^p (C_b^t)^T = I - [phi x]  (seed eq 2.1-2.2 as resolved in frames.py)
    c_bt_true = np.swapaxes(frames.dcm_body_from_true(ds["roll"].values[kt], ds["pitch"].values[kt],
                                                      ds["yaw"].values[kt]), -1, -2)
    E = res.dcm_body_to_true[k] @ np.swapaxes(c_bt_true, -1, -2)
    phi = np.stack([-E[:, 2, 1] + E[:, 1, 2], -E[:, 0, 2] + E[:, 2, 0], -E[:, 1, 0] + E[:, 0, 1]], -1) / 2
    phi_n = np.einsum("kij,kj->ki", frames.dcm_nav_from_true(ds["wander_angle"].values[kt]), phi)
    out["tilt_east"], out["tilt_north"] = phi_n[:, 0] / ARCSEC, phi_n[:, 1] / ARCSEC
    out["azimuth_error"] = phi_n[:, 2] / ARCSEC
    return out


def ln93_prediction(ds, times, x0):
    dyn = LN93Dynamics(ds, p0="static")
    F, Qc = dyn.matrices(0.0)
    st = Structure.detect(F, np.zeros_like(Qc), np.isin(np.arange(93), dyn.coupled_states()))
    disc = Discretizer(st, False)
    x = x0[st.order].copy()
    t = 0.0
    out = {name: [] for name, _u, _r in dyn.derived_outputs(0.0)}
    for tt in times:
        while t < tt - 1e-9:
            h = min(1.0, tt - t)
            F, _ = dyn.matrices(t + 0.5 * h)
            tr = disc(F, np.zeros_like(F), h)
            x = tr.propagate_states(x[None, :])[0]
            t += h
        xm = x[st.inverse]
        for name, _u, row in dyn.derived_outputs(tt):
            out[name].append(float(row @ xm))
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("kind", ["static", "straight"])
def test_biases_through_strapdown_match_ln93(kind):
    lat = np.radians(45.0)
    T = 1800.0
    if kind == "static":
        ds = static_trajectory(lat, 0.0, 0.0, T, rate=1.0, imu_rate=10.0)
    else:
        ds = straight_trajectory(lat, 0.0, 3000.0, np.radians(60.0), 200.0, T, rate=1.0, imu_rate=10.0)
    errs = ImuErrors(gyro_bias=[EPS, 0.0, 0.0], accel_bias=[0.0, BA, 0.0])
    res = mechanize_trajectory(ds, vertical="reference", errors=errs)
    times = np.array([300.0, 900.0, 1800.0])
    got = strapdown_errors(ds, res, times)
    names = [s for s in LN93Dynamics(ds.isel(time=[0]), p0="static").states.names]
    x0 = np.zeros(93)
    x0[names.index("ins.b_x")] = -EPS  # platform-drift sign (module docstring)
    x0[names.index("ins.nabla_by")] = BA
    pred = ln93_prediction(ds, times, x0)
    floors = {"lat_error": 2.0, "lon_error": 2.0, "vel_east_error": 0.01, "vel_north_error": 0.01,
              "tilt_east": 0.2, "tilt_north": 0.2, "azimuth_error": 1.0}
    for name, floor in floors.items():
        a, b = got[name], pred[name]
        scale = max(np.abs(b).max(), floor)
        assert np.all(np.abs(a - b) <= 0.02 * scale + 0.5 * floor), (name, a, b)
    # the biases really produced errors well above the floors
    assert np.abs(pred["lat_error"]).max() > 50 * floors["lat_error"] or np.abs(pred["lon_error"]).max() > 50
