"""UBX reader: RAWX/NAV-PVT/SFRBX on the walk log, LNAV decoding checked by parity and by positioning."""

from __future__ import annotations

import numpy as np
import pytest

from navsofe.errors import DataFormatError
from navsofe.io.ubx import decode_lnav_subframe, read_ubx

UBX = "rtklibexplorer-GNSS_IMU/walk_0827/gnss_1730.ubx"


@pytest.fixture(scope="module")
def log(shared_data):
    return read_ubx(shared_data / UBX)


def test_rawx_and_pvt(log):
    raw, pvt = log.rawx, log.nav_pvt
    assert raw.sizes["time"] == 536 and pvt.sizes["time"] == 536
    assert raw.attrs["time_system"] == "GPS"
    # GPS week 2381, rcvTow 408639.748-408773.498 s (SOURCE.md)
    sow = (raw.time.values - np.datetime64("1980-01-06", "ns")).astype(np.int64) * 1e-9 - 2381 * 604800
    assert sow[0] == pytest.approx(408639.748, abs=1e-6) and sow[-1] == pytest.approx(408773.498, abs=1e-6)
    assert raw["C1C"].attrs["units"] == "m" and raw["D1C"].attrs["units"] == "Hz" and raw["L1C"].attrs["units"] == "cycles"
    gps = [s for s in raw.sv.values if s.startswith("G")]
    assert len(gps) >= 8
    pr = raw["C1C"].sel(sv=gps).values
    assert np.nanmin(pr) > 1.9e7 and np.nanmax(pr) < 2.7e7
    assert int(raw["leap_seconds"][0]) == 18
    # NAV-PVT: lat/lon in rad, heights in m; hMSL - height = 21.39 m here (SOURCE.md)
    assert np.rad2deg(float(pvt["lat"][0])) == pytest.approx(40.0967, abs=1e-3)
    np.testing.assert_allclose((pvt["height_msl"] - pvt["height"]).values, 21.39, atol=0.01)
    assert set(np.unique(pvt["carr_soln"].values)) <= {1.0, 2.0}


def test_lnav_decoding_parity_and_values(log):
    sf = log.sfrbx
    gps = sf[(sf.gnss == 0) & (sf.sig_id == 0)]
    decoded = [decode_lnav_subframe(list(w)) for w in gps.words]
    assert all(d is not None for d in decoded)  # every GPS L1 C/A subframe passes parity
    assert {d["subframe"] for d in decoded} == {1, 2, 3, 4, 5}
    eph = log.ephemeris
    assert eph is not None and eph.sizes["record"] >= 4
    assert (eph["GPSWeek"] == 2381).all()
    assert np.all(np.abs(eph["sqrtA"] - 5153.6) < 2.0)
    assert np.all((eph["Eccentricity"] > 0) & (eph["Eccentricity"] < 0.03))
    assert np.all(np.abs(eph["Io"] - 0.3 * np.pi) < 0.05)
    assert np.all(eph["Toe"] % 16 == 0) and np.all(eph["health"] == 0)
    assert np.all(np.abs(eph["TGD"]) < 2e-8)


def test_decoded_ephemeris_positions_receiver(log):
    """SPP with the decoded ephemerides and the RAWX C/A pseudoranges lands on NAV-PVT (a wrong bit: km)."""
    from navsofe.earth import geodetic_to_ecef
    from navsofe.gnss.ephemeris import BroadcastEphemeris
    from navsofe.gnss.spp import SppOptions, solve_spp

    obs = log.rawx.sel(sv=[s for s in log.rawx.sv.values if s.startswith("G")]).isel(time=slice(0, 536, 10))
    sol = solve_spp(obs, BroadcastEphemeris(log.ephemeris), SppOptions(raim=False))
    pvt = log.nav_pvt.sel(time=sol.time, method="nearest")
    ref = geodetic_to_ecef(pvt["lat"].values, pvt["lon"].values, pvt["height"].values)
    d = np.stack([sol["ecef_x"], sol["ecef_y"], sol["ecef_z"]], axis=1) - ref
    ok = np.isfinite(d).all(axis=1)
    assert ok.sum() >= 50
    # 4-5 satellites, no ionosphere model available in 134 s of data (page 18 not received)
    assert np.sqrt(np.mean(np.sum(d[ok] ** 2, axis=1))) < 25.0


def test_ubx_corrupted(shared_data, tmp_path):
    data = (shared_data / UBX).read_bytes()[:60000]
    (tmp_path / "t.ubx").write_bytes(data[:-5])
    with pytest.raises(DataFormatError, match=r"t\.ubx: record \d+ .*truncated"):
        read_ubx(tmp_path / "t.ubx")
    flip = bytearray(data)
    flip[5000] ^= 0xFF
    (tmp_path / "c.ubx").write_bytes(bytes(flip))
    with pytest.raises(DataFormatError, match=r"c\.ubx: record 4 .*corrupt"):
        read_ubx(tmp_path / "c.ubx")
    (tmp_path / "x.ubx").write_bytes(b"not a ubx file\n" * 20)
    with pytest.raises(DataFormatError, match=r"x\.ubx: record 1: no UBX messages"):
        read_ubx(tmp_path / "x.ubx")
