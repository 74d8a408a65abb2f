"""The odometry table schema (navsofe.io.odometry): units, yaw-rate sense, renamed columns and
time scales declared; round trip through CSV, Parquet and a DataFrame; one-line errors."""

import numpy as np
import pandas as pd
import pytest

from navsofe.errors import DataFormatError, UserError
from navsofe.io.odometry import OdometryTableSpec, read_odometry_table
from navsofe.io.tables import TimeSpec


def _frame(n: int = 20) -> tuple[pd.DataFrame, np.ndarray, np.ndarray, np.ndarray]:
    t = 1_300_000_000.0 + 0.1 * np.arange(n)
    v = np.linspace(0.0, 15.0, n)  # m/s
    w = np.deg2rad(np.linspace(-5.0, 5.0, n))  # rad/s, counter-clockwise positive
    return pd.DataFrame({"t_s": t, "v_kmh": v * 3.6, "wz_degs": np.rad2deg(w)}), t, v, w


def test_odometry_round_trips_with_declared_units_and_sense(tmp_path):
    df, t, v, w = _frame()
    spec = OdometryTableSpec(TimeSpec(), "km/h", "deg/s", "up", {"time": "t_s", "speed": "v_kmh", "yaw_rate": "wz_degs"})
    df.to_csv(tmp_path / "odo.csv", index=False)
    df.to_parquet(tmp_path / "odo.parquet")
    for src in (tmp_path / "odo.csv", tmp_path / "odo.parquet", df):
        ds = read_odometry_table(src, spec)
        assert np.allclose(ds["t_gps"].values, t, rtol=0, atol=1e-6)
        assert np.allclose(ds["speed"].values, v, atol=1e-12) and ds["speed"].attrs["units"] == "m/s"
        assert np.allclose(ds["yaw_rate"].values, -w, atol=1e-12)  # "up" -> body down: the sign flips
        assert ds.attrs["time_system"] == "GPS"


def test_odometry_without_yaw_rate_and_on_a_boot_clock():
    df, t, v, _ = _frame()
    d = pd.DataFrame({"time": t - t[0], "speed": v})
    ds = read_odometry_table(d, OdometryTableSpec(TimeSpec("boot", boot_offset=t[0])))
    assert np.allclose(ds["t_gps"].values, t, atol=1e-6) and np.all(np.isnan(ds["yaw_rate"].values))


def test_odometry_table_errors_are_one_line(tmp_path):
    df, t, v, _ = _frame()
    with pytest.raises(DataFormatError, match="speed"):
        read_odometry_table(pd.DataFrame({"time": t}))
    with pytest.raises(UserError, match="speed_units"):
        read_odometry_table(pd.DataFrame({"time": t, "speed": v}), OdometryTableSpec(speed_units="deg/s"))
    p = tmp_path / "back.csv"
    pd.DataFrame({"time": t[::-1], "speed": v}).to_csv(p, index=False)
    with pytest.raises(DataFormatError, match="back.csv") as e:
        read_odometry_table(p)
    assert "\n" not in str(e.value)
