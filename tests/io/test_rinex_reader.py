"""RINEX observation / navigation readers on the shipped files and on corrupted copies."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

from navsofe.errors import DataFormatError
from navsofe.io.rinex import (
    NAV_FIELDS,
    _nav2_records,
    _parse_header,
    read_rinex_nav,
    read_rinex_obs,
)
from navsofe.io.text import read_lines

ARL = "GPSTk-ARL1-rinex-2015"
GEO = "RTKLIB-test-rinex-GEONET-2005"


def test_obs_arl(shared_data):
    ds = read_rinex_obs(shared_data / ARL / "arlm200b.15o")
    assert ds.sizes["time"] == 120
    assert {"C1", "P1", "P2", "L1", "D1", "S1"} <= set(ds.data_vars)
    assert ds["P1"].attrs["units"] == "m" and ds["L1"].attrs["units"] == "cycles"
    assert ds["D1"].attrs["units"] == "Hz" and ds["S1"].attrs["units"] == "dB-Hz"
    assert ds.attrs["time_system"] == "GPS"
    np.testing.assert_allclose(ds.attrs["position"], [-740289.9180, -5457071.7340, 3207245.5420])
    # first epoch, G02: P1 as printed in the file (22080729.472 m)
    assert ds["P1"].sel(sv="G02").isel(time=0).item() == pytest.approx(22080729.472, abs=1e-3)
    assert str(ds.time.values[0]) == "2015-07-19T01:00:00.000000000"


def test_obs_geonet_time_tags_keep_clock_offset(shared_data):
    ds = read_rinex_obs(shared_data / GEO / "07590920.05o")
    assert ds.sizes["time"] == 120
    # last epoch 00:59:30.005 per SOURCE.md: the ms receiver clock offset is in the tag
    assert str(ds.time.values[-1]).startswith("2005-04-02T00:59:30.005")


def test_nav_arl_matches_own_parser(shared_data):
    path = shared_data / ARL / "arlm2000.15n"
    ds = read_rinex_nav(path)
    assert ds.attrs["reader"].startswith("georinex")
    assert ds.sizes["record"] == 168
    assert ds["sqrtA"].attrs["units"] == "m^0.5"
    np.testing.assert_allclose(ds.attrs["ion_alpha"], [7.45058e-09, 7.11478e-09, -6.03921e-09, -3.84468e-09])
    # independent check of georinex's values: navsofe's own parser of the same file
    hdr = _parse_header(path, read_lines(path))
    svs, tocs, vals = _nav2_records(path, hdr)
    order = np.lexsort((np.array(tocs).astype("int64"), np.array(svs)))
    own = np.array(vals)[order]
    for j, f in enumerate(NAV_FIELDS):
        np.testing.assert_allclose(ds[f].values, own[:, j], rtol=1e-12, equal_nan=True, err_msg=f)


def test_nav_fallback_for_nonstandard_field_width(shared_data):
    path = shared_data / "MAAST-yuma-and-nav-2020-001" / "sugl0010.20n"
    with pytest.warns(UserWarning, match="georinex failed"):
        ds = read_rinex_nav(path)
    assert ds.attrs["reader"].startswith("navsofe fallback parser")
    assert ds.sizes["record"] == 418
    assert len(np.unique(ds["sv"].values)) == 32
    assert "ion_alpha" not in ds.attrs
    # first record of the file: PRN 1, toc 2020-01-01 00:00, af0 = -2.479013055563E-04, sqrtA 5153.638690948
    r = ds.isel(record=0)
    assert str(r["sv"].values) == "G01" and str(r["toc"].values).startswith("2020-01-01T00:00:00")
    assert r["SVclockBias"].item() == pytest.approx(-2.479013055563e-04, rel=1e-12)
    assert r["sqrtA"].item() == pytest.approx(5.153638690948e03, rel=1e-12)
    assert r["GPSWeek"].item() == 2086


# ------------------------------------------------------------------ corrupted copies


def _copy_lines(src, dst, edit):
    lines = src.read_text().splitlines(keepends=True)
    lines = edit(lines)
    dst.write_text("".join(lines))
    return dst


def _raises_at(path, reader, line=None):
    with pytest.raises(DataFormatError) as exc:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader(path)
    msg = str(exc.value)
    assert path.name in msg
    if line is not None:
        assert re.search(rf"line {line}\b", msg), msg
    return msg


def test_obs_truncated(shared_data, tmp_path):
    src = shared_data / ARL / "arlm200b.15o"
    n = len(src.read_text().splitlines())
    p = _copy_lines(src, tmp_path / "trunc.15o", lambda ls: ls[: n - 7])
    msg = _raises_at(p, read_rinex_obs, n - 7)
    assert "truncated" in msg


def test_obs_garbled_value(shared_data, tmp_path):
    src = shared_data / ARL / "arlm200b.15o"

    def edit(ls):
        ls[20] = ls[20][:5] + "12x4" + ls[20][9:]
        return ls

    msg = _raises_at(_copy_lines(src, tmp_path / "bad.15o", edit), read_rinex_obs, 21)
    assert "not a number" in msg


def test_obs_bad_epoch_and_header(shared_data, tmp_path):
    src = shared_data / ARL / "arlm200b.15o"

    def bad_epoch(ls):
        ls[15] = " 15  7 1x  1  0  0.0000000  0 11G 2G 5G 6G10G12G13G15G20G21G25G29\n"
        return ls

    _raises_at(_copy_lines(src, tmp_path / "epoch.15o", bad_epoch), read_rinex_obs, 16)
    no_end = _copy_lines(src, tmp_path / "noend.15o", lambda ls: [x for x in ls if "END OF HEADER" not in x])
    assert "END OF HEADER" in _raises_at(no_end, read_rinex_obs)
    (tmp_path / "empty.15o").write_text("")
    _raises_at(tmp_path / "empty.15o", read_rinex_obs)
    (tmp_path / "bin.15o").write_bytes(b"\x00\x01\x02" * 100)
    _raises_at(tmp_path / "bin.15o", read_rinex_obs)


def test_nav_truncated_and_garbled(shared_data, tmp_path):
    src = shared_data / ARL / "arlm2000.15n"
    n = len(src.read_text().splitlines())
    msg = _raises_at(_copy_lines(src, tmp_path / "t.15n", lambda ls: ls[: n - 3]), read_rinex_nav, n - 3)
    assert "truncated" in msg

    def garble(ls):
        ls[40] = ls[40][:10] + "abc" + ls[40][13:]
        return ls

    _raises_at(_copy_lines(src, tmp_path / "g.15n", garble), read_rinex_nav, 41)


def test_nav_wrong_type(shared_data):
    # an observation file given as navigation file
    with pytest.raises(DataFormatError, match="not a GPS navigation file"):
        read_rinex_nav(shared_data / ARL / "arlm200b.15o")
    with pytest.raises(DataFormatError, match="not an observation file"):
        read_rinex_obs(shared_data / ARL / "arlm2000.15n")
