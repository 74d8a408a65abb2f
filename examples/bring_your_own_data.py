"""Bring your own data: a small synthetic record written in the generic table formats, processed
by ``navsofe process`` and by ``navsofe.process`` from DataFrames (docs/real-data.md, "Bring your
own data").

The record is a PROFGEN ground profile (15 s at rest, accelerate to 10 m/s, 30 s straight),
written as a user's loggers might have written it:

* ``imu.parquet``: a consumer IMU on its own boot clock (ms since power-up, the clock's zero at
  a known GPS time), rates in deg/s and g, axes forward-left-up, columns named ``t_ms``,
  ``wx`` ... ``az``; white noise added;
* ``gnss.csv``: receiver fixes on UTC (ISO 8601 date-times), latitude/longitude in degrees,
  ellipsoidal height, ENU velocity, and their sigmas (2 cm, 2 cm/s) with noise of those sigmas;
* ``reference.csv``: the true trajectory of a point 1.5 m ahead of and 0.3 m above the IMU,
  time-stamped in GPS seconds 0.2 s late.

``byod.toml`` declares all of that. The evaluation compares the solution with the reference
at its lever arm and time offset; the output says how many epochs were compared. Run:

    .venv/bin/python examples/bring_your_own_data.py [OUT_DIR]     (default out/byod)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

import navsofe
from navsofe.analysis.evaluation import solution_point
from navsofe.cli.main import main
from navsofe.gpstime import GPS_EPOCH, gps_minus_utc
from navsofe.trajectory.generator import generate_plan
from navsofe.trajectory.profile import plan_profile

T0 = 1_400_000_000.0  # GPS time of the profile's start [s] (2024-05-19)
BOOT = T0 - 3600.0  # GPS time of the IMU clock's zero: powered up an hour earlier
LEVER = np.array([1.5, 0.0, -0.3])  # IMU -> reference point, forward-right-down [m]
REF_LATE = 0.2  # the reference's time stamps are this late [s]

CONFIG = f"""\
[process]
name = "byod-example"

[imu]
table = "imu.parquet"
time_scale = "boot"
time_units = "ms"
boot_offset = {BOOT!r}
columns = {{time = "t_ms", gyro_x = "wx", gyro_y = "wy", gyro_z = "wz", accel_x = "ax", accel_y = "ay", accel_z = "az"}}
samples = "rates"
gyro_units = "deg/s"
accel_units = "g"
axes = "FLU"
gyro_noise = "0.0115 deg/s/sqrt(Hz)"
accel_noise = "0.002 m/s^2/sqrt(Hz)"
gyro_bias_sigma = "0.01 deg/s"
accel_bias_sigma = "0.02 m/s^2"
gyro_bias_rw = 1e-7
accel_bias_rw = 1e-6

[gnss]
table = "gnss.csv"
time_scale = "utc"
position = "llh"
angle_units = "deg"

[reference]
table = "reference.csv"
time_scale = "gps"
time_offset = "{-REF_LATE} s"
lever_arm = [{LEVER[0]}, {LEVER[1]}, {LEVER[2]}]
"""


def synthetic_record(seed: int = 3) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """(IMU, GNSS, reference) tables of the module docstring."""
    plan = plan_profile({"initial": {"lat": 45.0, "lon": 2.0, "alt": 100.0, "heading": 30.0},
                         "segment": [{"type": "hold", "duration": 15.0},
                                     {"type": "accelerate", "to_speed": 10.0, "rate": 1.0},
                                     {"type": "straight", "duration": 30.0}]})
    ds = generate_plan(plan, rate=1.0, imu_rate=100.0)
    rng = np.random.default_rng(seed)
    ti = ds["time_imu"].values
    dt = float(ti[1] - ti[0])
    gyro = ds["dtheta"].values / dt + rng.normal(size=ds["dtheta"].shape) * 2e-4 / np.sqrt(dt)
    accel = ds["dv"].values / dt + rng.normal(size=ds["dv"].shape) * 2e-3 / np.sqrt(dt)
    flu = np.diag([1.0, -1.0, -1.0])
    g, a = np.rad2deg(gyro @ flu), accel @ flu / 9.80665
    imu = pd.DataFrame({"t_ms": np.round((T0 + ti - dt / 2 - BOOT) * 1e3).astype(np.int64),
                        "wx": g[:, 0], "wy": g[:, 1], "wz": g[:, 2], "ax": a[:, 0], "ay": a[:, 1], "az": a[:, 2]})
    t = ds["time"].values
    n = len(t)
    gps = GPS_EPOCH + np.round((T0 + t) * 1e9).astype(np.int64).astype("timedelta64[ns]")
    utc = gps - (gps_minus_utc(gps) * 1_000_000_000).astype("timedelta64[ns]")  # 18 s in 2024
    e, nn, u = (rng.normal(size=n) * 0.02 for _ in range(3))
    lat = ds["lat"].values + nn / 6.37e6
    lon = ds["lon"].values + e / (6.37e6 * np.cos(ds["lat"].values))
    gnss = pd.DataFrame({"time": [str(x) for x in utc], "lat": np.rad2deg(lat), "lon": np.rad2deg(lon),
                         "height": ds["alt"].values + u,
                         "ve": ds["vel_east"].values + rng.normal(size=n) * 0.02,
                         "vn": ds["vel_north"].values + rng.normal(size=n) * 0.02,
                         "vu": ds["vel_up"].values + rng.normal(size=n) * 0.02,
                         **{k: np.full(n, 0.02) for k in ("sde", "sdn", "sdu", "sdve", "sdvn", "sdvu")}})
    truth = ds[["lat", "lon", "alt", "roll", "pitch", "heading"]].assign_coords(t=("time", t))
    rlat, rlon, ralt, _ = solution_point(truth, t, LEVER)
    ref = pd.DataFrame({"time": T0 + t + REF_LATE, "lat": np.rad2deg(rlat), "lon": np.rad2deg(rlon), "height": ralt})
    return imu, gnss, ref


def main_example(out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    imu, gnss, ref = synthetic_record()
    imu.to_parquet(out / "imu.parquet", index=False)
    gnss.to_csv(out / "gnss.csv", index=False, float_format="%.12f")
    ref.to_csv(out / "reference.csv", index=False, float_format="%.12f")
    (out / "byod.toml").write_text(CONFIG)
    print(f"wrote {out}/imu.parquet ({len(imu)} rows), gnss.csv ({len(gnss)}), reference.csv ({len(ref)}), byod.toml")
    print("--- navsofe process byod.toml (files)")
    rc = main(["process", str(out / "byod.toml"), "--out", str(out / "byod.nc")])
    if rc:
        return rc
    print("--- navsofe.process(config, imu=DataFrame, gnss=DataFrame, reference=DataFrame)")
    run = navsofe.process(str(out / "byod.toml"), imu=imu, gnss=pd.read_csv(out / "gnss.csv"),
                          reference=pd.read_csv(out / "reference.csv"))
    for name, s in run.summary.items():
        print(f"{name:9s}: horizontal RMS {s['horizontal_rms_m']:.3f} m over {s['n_epochs']} of "
              f"{s['n_reference']} reference epochs")
    import xarray as xr

    with xr.open_dataset(out / "byod.nc", engine="h5netcdf") as f:
        same = all(np.array_equal(f[k].values, run.solution[k].values) for k in ("lat_smoothed", "lon_smoothed",
                                                                                   "alt_smoothed", "heading_smoothed"))
    print(f"file-based and DataFrame runs identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main_example(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/byod")))
