"""The car run (../shared/data; skipped if absent) cut to start while driving: the in-motion
alignment takes over by itself and the filter follows the RTK fixes (docs/real-data.md)."""

from dataclasses import replace

import numpy as np

from navsofe.analysis.evaluation import evaluate
from navsofe.gpstime import datetime64_to_gps_seconds
from navsofe.ins.pipeline import ProcessInput, process
from navsofe.scenarios.processing import load_config, process_settings, read_inputs


def test_car_cut_to_start_moving_is_aligned_in_motion(rtk_data):
    cfg = load_config("drive_0708-lc")
    s = process_settings(cfg)
    data = read_inputs(cfg, s)
    tf = datetime64_to_gps_seconds(data.fixes["time"].values)
    t0 = tf[0] + 60.0  # 26 s after the car drove off, at 8 m/s
    imu = data.imu.isel({data.imu["t_gps"].dims[0]: np.flatnonzero(data.imu["t_gps"].values >= t0 - 0.5)})
    cut = ProcessInput(imu, data.fixes.isel(time=np.flatnonzero(tf >= t0)))
    res = process(cut, replace(s, duration=100.0))
    sol = res.solution
    assert sol.attrs["alignment_method"] == "motion" and sol.attrs["align_time_s"] < 1.0
    r = res.reference
    lever = np.asarray(sol.attrs["lever_arm_b"], dtype=float)
    assert res.outages == [(40.0, 55.0)]  # the configuration's schedule, from the cut's first epoch
    ev = evaluate(sol, r["t"], r["lat"], r["lon"], r["alt"], lever, res.outages, "", r["q"] == 1).summary
    # measured: 0.003 m at the GNSS epochs, 1.12 m at the end of the 15-s outage (the static-start
    # reduced run's bound is 4.1 m, tests/ins/test_real_data.py)
    assert ev["gnss_epochs_horizontal_rms_m"] < 0.05 and ev["outage_end_horizontal_max_m"] < 4.1, ev
    for kind in ("gnss_pos", "gnss_vel"):
        m = sol["innov_kind"].values == kind
        z = sol["innov_value"].values[m] / sol["innov_sigma"].values[m]
        assert 0.5 < np.sqrt(np.mean(z**2)) < 1.5, kind
