"""Generic tables (navsofe.io.tables, navsofe.io.schemas): each schema round-tripped through CSV,
Parquet, a DataFrame and a Dataset (the same numbers from each), the declared time scales (GPS,
UTC with leap seconds, a boot clock with an offset), units and axes, and the one-line errors
naming the file and the column."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from navsofe import earth
from navsofe.errors import DataFormatError, UserError
from navsofe.gpstime import GPS_EPOCH, gps_minus_utc
from navsofe.io.schemas import (
    FixTableSpec,
    ImuTableSpec,
    read_fixes_table,
    read_imu_table,
    read_reference_table,
)
from navsofe.io.tables import TimeSpec, axes_matrix, read_table

T0 = 1_300_000_000.0  # GPS seconds (2021-03-18)


def _imu_truth(n: int = 50, rate: float = 100.0, seed: int = 1):
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n) / rate
    gyro = rng.normal(size=(n, 3)) * 0.1  # rad/s, FRD
    accel = rng.normal(size=(n, 3)) + [0.0, 0.0, -9.8]
    return t, gyro, accel


def _write(df: pd.DataFrame, path, kind: str):
    if kind == "csv":
        df.to_csv(path, index=False, float_format="%.17g")
    else:
        df.to_parquet(path, index=False)
    return path


def test_gps_minus_utc_follows_the_leap_second_table():
    t = np.array(["1980-01-06T00:00:00", "1981-06-30T23:59:59", "1981-07-01T00:00:00", "2016-12-31T23:59:59",
                  "2017-01-01T00:00:00", "2025-06-01T00:00:00"], dtype="datetime64[ns]")
    assert gps_minus_utc(t).tolist() == [0, 0, 1, 17, 18, 18]
    with pytest.raises(ValueError, match="leap-second table"):
        gps_minus_utc(np.array(["2030-01-01"], dtype="datetime64[ns]"))


def test_time_scales_gps_utc_and_boot_clock_agree_on_one_instant():
    gps_ns = int(T0 * 1e9)
    utc = GPS_EPOCH + np.timedelta64(gps_ns - 18_000_000_000, "ns")  # 2021: GPS - UTC = 18 s
    posix = (utc - np.datetime64("1970-01-01", "ns")).astype(np.int64) * 1e-9
    where = "t.csv: column 'time'"
    assert TimeSpec("gps").to_gps_ns([T0], where)[0] == gps_ns
    assert TimeSpec("gps").to_gps_ns([str(GPS_EPOCH + np.timedelta64(gps_ns, "ns"))], where)[0] == gps_ns
    assert TimeSpec("utc").to_gps_ns([posix], where)[0] == gps_ns
    assert TimeSpec("utc").to_gps_ns(np.array([utc]), where)[0] == gps_ns
    assert TimeSpec("utc").to_gps_ns([str(utc) + "Z"], where)[0] == gps_ns
    assert TimeSpec("utc", leap_seconds=17).to_gps_ns([posix], where)[0] == gps_ns - 1_000_000_000
    aware = pd.DataFrame({"time": pd.DatetimeIndex([utc, utc + np.timedelta64(1, "s")]).tz_localize("UTC")
                          .tz_convert("Asia/Tokyo")})
    assert read_table(aware, "GNSS").gps_ns(TimeSpec("utc"))[0] == gps_ns  # a tz-aware column is UTC
    with pytest.raises(DataFormatError, match="column 'time': time-zone-aware date-times are UTC"):
        read_table(aware, "GNSS").gps_ns(TimeSpec("gps"))
    boot = TimeSpec("boot", units="ms", boot_offset=T0 - 12.5)
    assert boot.to_gps_ns([12_500], where)[0] == gps_ns
    assert TimeSpec("gps", offset=-0.125).to_gps_ns([T0], where)[0] == gps_ns - 125_000_000
    with pytest.raises(DataFormatError, match="t.csv: column 'time'.*boot"):
        boot.to_gps_ns(["2021-03-18T00:00:00"], where)
    with pytest.raises(DataFormatError, match="leap_seconds"):
        TimeSpec("utc").to_gps_ns(["2031-01-01T00:00:00"], where)


def test_axes_letters_give_the_signed_permutation_to_frd():
    assert np.array_equal(axes_matrix("FRD", ""), np.eye(3))
    assert np.array_equal(axes_matrix("FLU", "") @ [1.0, 2.0, 3.0], [1.0, -2.0, -3.0])
    assert np.array_equal(axes_matrix("RFU", "") @ [1.0, 2.0, 3.0], [2.0, 1.0, -3.0])
    with pytest.raises(DataFormatError, match="imu.csv: axes"):
        axes_matrix("FRF", "imu.csv: axes")


def test_imu_schema_round_trips_through_csv_parquet_dataframe_and_dataset(tmp_path):
    t, gyro, accel = _imu_truth()
    # the table as a user's logger might write it: UTC POSIX ms, deg/s, g, FLU axes
    flu = np.diag([1.0, -1.0, -1.0])
    posix_ms = np.round((t - 18.0 + 315964800.0) * 1e3).astype(np.int64)
    df = pd.DataFrame({"stamp": posix_ms, **{f"gyro_{c}": np.rad2deg(gyro @ flu)[:, j] for j, c in enumerate("xyz")},
                       **{f"accel_{c}": (accel @ flu)[:, j] / 9.80665 for j, c in enumerate("xyz")}})
    spec = ImuTableSpec(TimeSpec("utc", units="ms"), gyro_units="deg/s", accel_units="g", axes="FLU",
                        rename={"time": "stamp"})
    ds_csv = read_imu_table(_write(df, tmp_path / "imu.csv", "csv"), spec)
    ds_pq = read_imu_table(_write(df, tmp_path / "imu.parquet", "parquet"), spec)
    ds_df = read_imu_table(df, spec)
    ds_xr = read_imu_table(xr.Dataset.from_dataframe(df), spec)
    np.testing.assert_allclose(ds_df["gyro"].values, gyro, rtol=0, atol=1e-14)
    np.testing.assert_allclose(ds_df["accel"].values, accel, rtol=0, atol=1e-13)
    np.testing.assert_allclose(ds_df["t_gps"].values, t, rtol=0, atol=1e-6)
    for other in (ds_csv, ds_pq, ds_xr):
        for k in ("gyro", "accel", "t_gps", "time"):
            assert np.array_equal(other[k].values, ds_df[k].values), k


def test_imu_increments_become_rates_at_the_interval_middle():
    t, gyro, accel = _imu_truth(n=20)
    dt = 0.01
    ms = np.round(t * 1e3).astype(np.int64)  # exact times: GPS ms
    df = pd.DataFrame({"time": ms, **{f"gyro_{c}": gyro[:, j] * dt for j, c in enumerate("xyz")},
                       **{f"accel_{c}": accel[:, j] * dt for j, c in enumerate("xyz")}})
    ds = read_imu_table(df, ImuTableSpec(TimeSpec(units="ms"), samples="increments"))
    assert ds.sizes["time"] == 19
    np.testing.assert_allclose(ds["t_gps"].values, t[1:] - dt / 2, atol=1e-6)
    np.testing.assert_allclose(ds["gyro"].values, gyro[1:], rtol=1e-12)


def _fix_frame(n: int = 8, ecef: bool = False) -> tuple[pd.DataFrame, np.ndarray]:
    lat = np.deg2rad(45.0 + 1e-5 * np.arange(n))
    lon = np.deg2rad(2.0 + 2e-5 * np.arange(n))
    h = 100.0 + 0.1 * np.arange(n)
    cols = {"time": T0 + np.arange(n)}
    if ecef:
        r = earth.geodetic_to_ecef(lat, lon, h)
        cols.update(ecef_x=r[:, 0], ecef_y=r[:, 1], ecef_z=r[:, 2])
    else:
        cols.update(lat=np.rad2deg(lat), lon=np.rad2deg(lon), height=h)
    cols.update(ve=np.full(n, 1.5), vn=np.full(n, 1.1), vu=np.zeros(n), q=np.ones(n, dtype=int))
    return pd.DataFrame(cols), np.stack([lat, lon, h], axis=1)


def test_fixes_schema_round_trips_and_ecef_equals_llh(tmp_path):
    df, llh = _fix_frame()
    spec = FixTableSpec(position_sigma=[0.02, 0.02, 0.05], velocity_sigma=0.05)
    a = read_fixes_table(_write(df, tmp_path / "fix.csv", "csv"), spec)
    b = read_fixes_table(_write(df, tmp_path / "fix.pq", "parquet"), spec)
    c = read_fixes_table(df, spec)
    for k in ("lat", "lon", "height", "ve", "vn", "vu", "sde", "sdu", "sdvn", "q", "time"):
        assert np.array_equal(a[k].values, c[k].values) and np.array_equal(b[k].values, c[k].values), k
    np.testing.assert_allclose(c["lat"].values, llh[:, 0], rtol=0, atol=1e-15)
    assert c["sdu"].values[0] == 0.05 and c["sdvn"].values[0] == 0.05
    de, _ = _fix_frame(ecef=True)
    r = read_fixes_table(de, FixTableSpec(position="ecef", position_sigma=1.0, velocity_sigma=0.1))
    np.testing.assert_allclose(r["lat"].values, llh[:, 0], rtol=0, atol=1e-13)
    np.testing.assert_allclose(r["height"].values, llh[:, 2], rtol=0, atol=1e-6)
    rdf = df.drop(columns=["ve", "vn", "vu"]).assign(heading=30.0)
    ref = read_reference_table(rdf)
    np.testing.assert_allclose(ref["heading"].values, np.deg2rad(30.0))
    assert "sde" not in ref
    for kind in ("csv", "parquet"):
        other = read_reference_table(_write(rdf, tmp_path / f"ref.{kind}", kind))
        assert all(np.array_equal(other[k].values, ref[k].values) for k in ("lat", "lon", "height", "heading", "time"))


@pytest.mark.parametrize(("change", "message"), [
    (lambda df: df.drop(columns=["gyro_y"]), "imu.csv: no column 'gyro_y'"),
    (lambda df: df.assign(accel_z=["x"] * len(df)), "imu.csv: column 'accel_z': row 1: 'x' is not a number"),
    (lambda df: df.assign(time=df["time"][::-1].values), "imu.csv: column 'time': row 2: time does not increase"),
    (lambda df: df.assign(gyro_x=np.where(np.arange(len(df)) == 3, np.nan, df["gyro_x"])),
     "imu.csv: column 'gyro_x': row 4: nan is not a finite number"),
])
def test_a_bad_imu_table_is_one_line_naming_the_file_and_column(tmp_path, change, message):
    t, gyro, accel = _imu_truth(n=10)
    df = pd.DataFrame({"time": t, **{f"gyro_{c}": gyro[:, j] for j, c in enumerate("xyz")},
                       **{f"accel_{c}": accel[:, j] for j, c in enumerate("xyz")}})
    path = _write(change(df), tmp_path / "imu.csv", "csv")
    with pytest.raises(DataFormatError) as e:
        read_imu_table(path)
    assert str(e.value).startswith(message) and "\n" not in str(e.value)


def test_a_unit_of_the_wrong_dimension_and_an_unknown_suffix_are_user_errors(tmp_path):
    t, gyro, accel = _imu_truth(n=10)
    df = pd.DataFrame({"time": t, **{f"gyro_{c}": gyro[:, j] for j, c in enumerate("xyz")},
                       **{f"accel_{c}": accel[:, j] for j, c in enumerate("xyz")}})
    with pytest.raises(UserError, match="gyro_units.*wrong unit"):
        read_imu_table(df, ImuTableSpec(gyro_units="m/s"))
    (tmp_path / "imu.xlsx").write_text("x")
    with pytest.raises(DataFormatError, match="imu.xlsx: unknown table suffix"):
        read_table(tmp_path / "imu.xlsx", "IMU")
