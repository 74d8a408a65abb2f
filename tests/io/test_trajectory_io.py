"""Trajectory netCDF and CSV round trips (navsofe.io.trajectory)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from navsofe.errors import DataFormatError
from navsofe.io.trajectory import (
    imu_csv_path,
    read_trajectory,
    read_trajectory_csv,
    write_trajectory,
    write_trajectory_csv,
)
from navsofe.trajectory.generator import generate_plan
from navsofe.trajectory.profile import plan_profile


@pytest.fixture(scope="module")
def short_traj():
    spec = {"initial": {"lat": 45.0, "lon": 1.0, "alt": 500.0, "speed": 150.0, "heading": 10.0,
                        "wander_angle": 5.0},
            "segment": [{"type": "turn", "bank": 45.0, "heading_change": 120.0},
                        {"type": "roll"}, {"type": "climb", "to_alt": 800.0, "angle": 5.0}]}
    return generate_plan(plan_profile(spec, "short"), rate=10.0, imu_rate=50.0)


def _same(a: xr.Dataset, b: xr.Dataset, exact: bool) -> None:
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        assert a[name].dims == b[name].dims, name
        assert a[name].attrs["units"] == b[name].attrs["units"], name
        assert a[name].attrs["long_name"] == b[name].attrs["long_name"], name
        if exact:
            np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
        else:
            np.testing.assert_allclose(a[name].values, b[name].values, rtol=0, atol=0,
                                       err_msg=name)
    for c in ("time", "time_imu"):
        np.testing.assert_array_equal(a[c].values, b[c].values)
    assert list(b["axis"].values) == ["x", "y", "z"]


def test_netcdf_round_trip(tmp_path, short_traj):
    path = write_trajectory(short_traj, tmp_path / "sub" / "t.nc")
    back = read_trajectory(path)
    _same(short_traj, back, exact=True)
    assert back.attrs["profile"] == "short"
    assert back.attrs["imu_rate_hz"] == 50.0


def test_csv_round_trip(tmp_path, short_traj):
    files = write_trajectory_csv(short_traj, tmp_path / "t.csv")
    assert files == [tmp_path / "t.csv", imu_csv_path(tmp_path / "t.csv")]
    header = (tmp_path / "t.csv").read_text().splitlines()[3]
    assert header.startswith("time[s],lat[rad],lon[rad],alt[m]")
    assert "f_b_x[m/s^2]" in header
    back = read_trajectory_csv(tmp_path / "t.csv")
    _same(short_traj, back, exact=False)  # %.17g: exact binary round trip
    assert back.attrs["segments"] == short_traj.attrs["segments"]


def test_csv_without_imu_file(tmp_path, short_traj):
    write_trajectory_csv(short_traj.drop_vars(["dtheta", "dv", "time_imu"]), tmp_path / "a.csv")
    assert not imu_csv_path(tmp_path / "a.csv").exists()
    back = read_trajectory_csv(tmp_path / "a.csv")
    assert "dtheta" not in back and "time_imu" not in back.dims


def test_bad_files(tmp_path):
    with pytest.raises(DataFormatError, match="no such file"):
        read_trajectory(tmp_path / "none.nc")
    (tmp_path / "junk.nc").write_text("not netcdf")
    with pytest.raises(DataFormatError, match="cannot read"):
        read_trajectory(tmp_path / "junk.nc")
    xr.Dataset({"x": ("time", np.zeros(3))}).to_netcdf(tmp_path / "other.nc", engine="h5netcdf")
    with pytest.raises(DataFormatError, match="missing lat"):
        read_trajectory(tmp_path / "other.nc")
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    with pytest.raises(DataFormatError, match="not a navsofe trajectory CSV"):
        read_trajectory_csv(tmp_path / "x.csv")
