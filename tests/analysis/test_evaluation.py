"""Outage schedules and errors against a reference (interpolation, lever arm, summary numbers)."""

import numpy as np
import xarray as xr

from navsofe import earth
from navsofe.analysis.evaluation import evaluate, outage_mask, outage_schedule


def test_car_schedule_has_eleven_outages():
    # drive_0708: 2197 epochs at 4 Hz, first at 0 s
    outs = outage_schedule(0.0, 549.0, 40.0, 15.0, 45.0, 30.0)
    assert len(outs) == 11
    assert outs[0] == (40.0, 55.0) and outs[-1] == (490.0, 505.0)
    assert all(b - a == 15.0 for a, b in outs)
    t = np.arange(0, 549.25, 0.25)
    m = outage_mask(t, outs)
    assert m.sum() == 11 * 60  # (t_a, t_b] at 4 Hz
    assert not m[t == 40.0].any() and m[t == 55.0].all()


def _solution(t, lat, lon, alt, heading):
    z = np.zeros_like(t)
    return xr.Dataset({"t": ("time", t), "lat": ("time", lat), "lon": ("time", lon), "alt": ("time", alt),
                       "roll": ("time", z), "pitch": ("time", z), "heading": ("time", heading + z)})


def test_errors_interpolation_lever_arm_and_summary():
    lat0, lon0, h0 = 0.7, -1.8, 1600.0
    rm = earth.meridian_radius(lat0) + h0
    rt = earth.transverse_radius(lat0) + h0
    t_ref = np.arange(0.0, 100.0, 0.25)
    # reference moving north at 10 m/s; the solution is at 1 Hz, 0.3 m east and 0.2 m low
    ref_lat = lat0 + 10.0 * t_ref / rm
    ref_lon = np.full_like(t_ref, lon0)
    ref_alt = np.full_like(t_ref, h0)
    ts = np.arange(0.0, 101.0, 1.0)
    lever = np.array([1.0, 0.0, 0.0])  # 1 m forward; heading north: the antenna is 1 m north of the IMU
    sol = _solution(ts, lat0 + (10.0 * ts - 1.0) / rm, np.full_like(ts, lon0 + 0.3 / (rt * np.cos(lat0))),
                    np.full_like(ts, h0 - 0.2), 0.0)
    outs = [(20.0, 35.0), (65.0, 80.0)]
    ev = evaluate(sol, t_ref, ref_lat, ref_lon, ref_alt, lever, outs)
    assert np.allclose(ev.error_enu[:, 0], 0.3, atol=1e-4)  # cos L changes over the 1 km track
    assert np.allclose(ev.error_enu[:, 1], 0.0, atol=1e-5)
    assert np.allclose(ev.error_enu[:, 2], -0.2, atol=1e-9)
    s = ev.summary
    assert abs(s["horizontal_rms_m"] - 0.3) < 1e-4 and abs(s["vertical_rms_m"] - 0.2) < 1e-9
    assert len(s["outage_end_horizontal_m"]) == 2 and abs(s["outage_end_horizontal_rms_m"] - 0.3) < 1e-4
    assert s["outage_drift_horizontal_rms_m"] < 1e-4
    # without the lever arm the 1 m offset appears as a north error
    ev2 = evaluate(sol, t_ref, ref_lat, ref_lon, ref_alt, None, outs)
    assert np.allclose(ev2.error_enu[:, 1], -1.0, atol=1e-6)


def test_end_of_outage_error_and_drift():
    lat0, lon0, h0 = 0.7, -1.8, 10.0
    rt = earth.transverse_radius(lat0) + h0
    t = np.arange(0.0, 60.0, 0.25)
    outs = [(20.0, 35.0)]
    east = np.where(outage_mask(t, outs), 0.5 * (t - 20.0) ** 2 * 0.01, 0.0) + 0.05
    sol = _solution(t, np.full_like(t, lat0), lon0 + east / (rt * np.cos(lat0)), np.full_like(t, h0), 0.0)
    ev = evaluate(sol, t, np.full_like(t, lat0), np.full_like(t, lon0), np.full_like(t, h0), None, outs)
    want_end = 0.5 * 15**2 * 0.01 + 0.05
    assert abs(ev.summary["outage_end_horizontal_m"][0] - want_end) < 1e-6
    assert abs(ev.summary["outage_drift_horizontal_m"][0] - (want_end - 0.05)) < 1e-6
    assert ev.summary["gnss_epochs_horizontal_rms_m"] < 0.05 + 1e-6
    ds = ev.to_dataset()
    assert ds["error_horizontal"].attrs["units"] == "m"
