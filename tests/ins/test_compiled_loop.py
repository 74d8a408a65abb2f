"""The compiled forward loop (navsofe.ins.compiled_loop) against the Python loop of
IntegrationEngine.run: the same solution, innovations and smoother on a synthetic ground run
with GNSS fixes (lever arm, velocity latency, outages), ZUPT/ZARU at the stops and NHC."""

import numpy as np
import pytest
from synthetic_runs import ground_run, settings

from navsofe.ins import compiled_loop
from navsofe.ins.pipeline import process
from navsofe.ins.settings import ConstraintSettings, GnssSettings, OutageSettings

SEGMENTS = [{"type": "hold", "duration": 15.0}, {"type": "accelerate", "to_speed": 8.0, "rate": 1.0},
            {"type": "straight", "duration": 10.0},
            {"type": "decelerate", "to_speed": 0.0, "rate": 2.0}, {"type": "hold", "duration": 6.0},
            {"type": "accelerate", "to_speed": 5.0, "rate": 1.0}, {"type": "straight", "duration": 8.0}]


@pytest.fixture(scope="module")
def runs():
    _, data = ground_run(SEGMENTS, gnss_rate=5.0)
    s = settings(constraints=ConstraintSettings(nhc=True, zupt=True, zaru_sigma=np.deg2rad(0.05), zupt_gate=4.0),
                 gnss=GnssSettings(lever_arm=(0.3, -0.2, -1.0), vel_latency=0.05, gate=4.0),
                 outages=OutageSettings(enabled=True, start=25.0, duration=4.0, period=12.0, stop_before_end=5.0))
    compiled = process(data, s)
    mp = pytest.MonkeyPatch()
    mp.setattr(compiled_loop, "source_codes", lambda aiding: None)
    try:
        python = process(data, s)
    finally:
        mp.undo()
    return compiled, python


def test_the_compiled_loop_runs_and_uses_every_source(runs):
    compiled, _ = runs
    kinds = set(compiled.solution["innov_kind"].values)
    assert kinds == {"gnss_pos", "gnss_vel", "zupt", "zaru", "nhc"}


def test_compiled_and_python_loops_agree(runs):
    a, b = (r.solution for r in runs)
    assert list(a.data_vars) == list(b.data_vars)
    for v in ("lat", "lon", "lat_smoothed", "lon_smoothed"):
        assert np.max(np.abs(a[v].values - b[v].values)) * 6.4e6 < 1e-6, v
    for v in ("alt", "alt_smoothed", "vel_east", "vel_north", "vel_up_smoothed"):
        np.testing.assert_allclose(a[v].values, b[v].values, rtol=0, atol=1e-6, err_msg=v)
    for v in ("roll", "pitch", "heading", "heading_smoothed", "gyro_bias", "accel_bias_smoothed", "sigma_pos",
              "sigma_pos_smoothed", "sigma_heading"):
        np.testing.assert_allclose(a[v].values, b[v].values, rtol=1e-7, atol=1e-10, err_msg=v)
    for v in ("innov_kind", "innov_component", "innov_accepted", "aided", "in_outage"):
        assert np.array_equal(a[v].values, b[v].values), v
    np.testing.assert_allclose(a["innov_value"].values, b["innov_value"].values, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(a["innov_sigma"].values, b["innov_sigma"].values, rtol=1e-8)
    np.testing.assert_allclose(a["innov_t"].values, b["innov_t"].values, atol=1e-9)
