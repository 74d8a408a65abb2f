"""SP3 reader: units, cross-check with georinex.load_sp3, corrupted copies."""

from __future__ import annotations

import numpy as np
import pytest

from navsofe.errors import DataFormatError
from navsofe.io.sp3 import read_sp3

SP3 = "GPSTk-ARL1-rinex-2015/test_input_sp3_nav_2015_200.sp3"


def test_sp3_read_and_georinex_crosscheck(shared_data):
    import georinex

    ds = read_sp3(shared_data / SP3)
    assert ds.sizes == {"time": 288, "sv": 31, "axis": 3}
    assert ds.attrs["version"] == "a" and ds.attrs["time_system"] == "GPS" and ds.attrs["interval"] == 300.0
    assert ds["position"].attrs["units"] == "m" and ds["velocity"].attrs["units"] == "m/s"
    # first record "P  1  18829.174521  13507.523267 -13215.249720     -2.670218"
    np.testing.assert_allclose(ds["position"].sel(sv="G01").isel(time=0), [18829174.521, 13507523.267, -13215249.720])
    assert ds["clock"].sel(sv="G01").isel(time=0).item() == pytest.approx(-2.670218e-6)
    assert ds["velocity"].sel(sv="G01").isel(time=0, axis=0).item() == pytest.approx(-1665.8679468)
    g = georinex.load_sp3(shared_data / SP3, None)  # km, us, dm/s
    np.testing.assert_allclose(ds["position"].values, g["position"].values * 1e3, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ds["clock"].values, g["clock"].values * 1e-6, atol=1e-15)
    np.testing.assert_allclose(ds["velocity"].values, g["velocity"].values * 0.1, atol=1e-9)


def test_sp3_corrupted(shared_data, tmp_path):
    lines = (shared_data / SP3).read_text().splitlines(keepends=True)
    t = tmp_path / "trunc.sp3"
    t.write_text("".join(lines[:5000]))
    with pytest.raises(DataFormatError, match=r"trunc\.sp3: line 5000: .*truncated"):
        read_sp3(t)
    bad = list(lines)
    bad[30] = bad[30][:20] + "x" + bad[30][21:]
    b = tmp_path / "bad.sp3"
    b.write_text("".join(bad))
    with pytest.raises(DataFormatError, match=r"bad\.sp3: line 31: bad [PV] record"):
        read_sp3(b)
    n = tmp_path / "notsp3.sp3"
    n.write_text("hello\nworld\n")
    with pytest.raises(DataFormatError, match=r"notsp3\.sp3: line 1"):
        read_sp3(n)
