"""RINEX 3 paths: ARL1 data re-written as RINEX 3.03 observation and navigation files (made in tmp_path)."""

from __future__ import annotations

import numpy as np
import pytest

from navsofe.errors import DataFormatError
from navsofe.io.rinex import NAV_FIELDS, read_rinex_nav, read_rinex_obs

ARL = "GPSTk-ARL1-rinex-2015"
#: RINEX 2 code -> RINEX 3 code for this receiver (P1/P2 are the P(Y) "W" tracking)
CODES = {"C1": "C1C", "L1": "L1C", "D1": "D1C", "S1": "S1C", "P1": "C1W", "P2": "C2W", "L2": "L2W"}


def _hdr(label: str, text: str = "") -> str:
    return f"{text:<60}{label}\n"


def write_obs3(obs2, path, n_epochs=12):
    codes3 = list(CODES.values())
    lines = [_hdr("RINEX VERSION / TYPE", f"{'3.03':>9}{'':11}{'OBSERVATION DATA':<20}{'G':<20}"),
             _hdr("PGM / RUN BY / DATE", "navsofe-test"),
             _hdr("MARKER NAME", "ARL1"),
             _hdr("APPROX POSITION XYZ", "".join(f"{v:14.4f}" for v in obs2.attrs["position"])),
             _hdr("SYS / # / OBS TYPES", f"G{len(codes3):5d} " + " ".join(codes3)),
             _hdr("INTERVAL", f"{30.0:10.3f}"),
             _hdr("TIME OF FIRST OBS", "  2015     7    19     1     0    0.0000000     GPS"),
             _hdr("END OF HEADER")]
    for k in range(n_epochs):
        t = obs2.time.values[k].astype("datetime64[s]").item()
        e = obs2.isel(time=k)
        svs = [s for s in e.sv.values if np.isfinite(e["C1"].sel(sv=s)) or np.isfinite(e["P1"].sel(sv=s))]
        lines.append(f"> {t.year:4d} {t.month:02d} {t.day:02d} {t.hour:02d} {t.minute:02d}{t.second:11.7f}  0{len(svs):3d}\n")
        for s in svs:
            row = s
            for c2 in CODES:
                v = float(e[c2].sel(sv=s))
                row += f"{v:14.3f}  " if np.isfinite(v) and v != 0.0 else " " * 16
            lines.append(row.rstrip() + "\n")
    path.write_text("".join(lines))
    return path


def _d19(x: float) -> str:
    return f"{x:19.12E}" if np.isfinite(x) else " " * 19


def write_nav3(nav2, path, n_records=40):
    lines = [_hdr("RINEX VERSION / TYPE", f"{'3.03':>9}{'':11}{'N: GNSS NAV DATA':<20}{'G: GPS':<20}"),
             _hdr("PGM / RUN BY / DATE", "navsofe-test"),
             _hdr("IONOSPHERIC CORR", "GPSA " + "".join(f"{v:12.4E}" for v in nav2.attrs["ion_alpha"])),
             _hdr("IONOSPHERIC CORR", "GPSB " + "".join(f"{v:12.4E}" for v in nav2.attrs["ion_beta"])),
             _hdr("END OF HEADER")]
    for r in range(n_records):
        rec = nav2.isel(record=r)
        t = rec["toc"].values.astype("datetime64[s]").item()
        vals = [float(rec[f]) for f in NAV_FIELDS]
        lines.append(f"{str(rec['sv'].values)} {t.year:4d} {t.month:02d} {t.day:02d} {t.hour:02d} {t.minute:02d} "
                     f"{t.second:02d}" + "".join(_d19(v) for v in vals[:3]) + "\n")
        rest = vals[3:] + [np.nan] * (28 - len(vals[3:]))
        for j in range(7):
            lines.append("    " + "".join(_d19(v) for v in rest[4 * j: 4 * j + 4]).rstrip() + "\n")
    path.write_text("".join(lines))
    return path


def test_obs3_roundtrip_and_spp(shared_data, tmp_path):
    obs2 = read_rinex_obs(shared_data / ARL / "arlm200b.15o")
    p = write_obs3(obs2, tmp_path / "ARL100USA_R_20152000100_01H_30S_GO.rnx")
    obs3 = read_rinex_obs(p)
    assert obs3.attrs["version"] == 3.03 and obs3.sizes["time"] == 12
    for c2, c3 in CODES.items():
        a = obs2[c2].isel(time=slice(0, 12)).sel(sv=obs3.sv.values).values
        np.testing.assert_allclose(obs3[c3].values, np.where(a == 0.0, np.nan, a), atol=1e-3, equal_nan=True, err_msg=c3)
    assert obs3["C1W"].attrs["units"] == "m" and obs3["D1C"].attrs["units"] == "Hz"
    from navsofe.gnss.ephemeris import PreciseEphemeris
    from navsofe.gnss.spp import SppOptions, solve_spp
    from navsofe.io.sp3 import read_sp3

    eph = PreciseEphemeris(read_sp3(shared_data / ARL / "test_input_sp3_nav_2015_200.sp3"))
    opts = SppOptions(dual_frequency=True, elevation_mask=0.0, weighting="none")
    s2 = solve_spp(obs2.isel(time=slice(0, 12)), eph, opts)
    s3 = solve_spp(obs3, eph, opts)
    for v in ("ecef_x", "ecef_y", "ecef_z", "clock_bias"):
        np.testing.assert_allclose(s3[v].values, s2[v].values, atol=1e-3)


def test_obs3_corrupted(shared_data, tmp_path):
    obs2 = read_rinex_obs(shared_data / ARL / "arlm200b.15o")
    p = write_obs3(obs2, tmp_path / "a.rnx")
    lines = p.read_text().splitlines(keepends=True)
    (tmp_path / "t.rnx").write_text("".join(lines[:-3]))
    with pytest.raises(DataFormatError, match=r"t\.rnx: line \d+: file ends inside the epoch record .*truncated"):
        read_rinex_obs(tmp_path / "t.rnx")
    bad = list(lines)
    bad[9] = bad[9][:8] + "x" + bad[9][9:]
    (tmp_path / "b.rnx").write_text("".join(bad))
    with pytest.raises(DataFormatError, match=r"b\.rnx: line 10: observation"):
        read_rinex_obs(tmp_path / "b.rnx")


def test_nav3_roundtrip(shared_data, tmp_path):
    nav2 = read_rinex_nav(shared_data / ARL / "arlm2000.15n")
    p = write_nav3(nav2, tmp_path / "BRDC00USA_R_20152000000_01D_GN.rnx")
    nav3 = read_rinex_nav(p)
    assert nav3.sizes["record"] == 40
    np.testing.assert_allclose(nav3.attrs["ion_alpha"], nav2.attrs["ion_alpha"], rtol=1e-3)
    sub = nav2.isel(record=slice(0, 40))
    for f in ("sqrtA", "Eccentricity", "M0", "Toe", "TGD", "SVclockBias", "GPSWeek"):
        np.testing.assert_allclose(nav3[f].values, sub[f].values, rtol=1e-11, err_msg=f)
    lines = p.read_text().splitlines(keepends=True)
    (tmp_path / "t.rnx").write_text("".join(lines[:-2]))
    with pytest.raises(DataFormatError, match=r"t\.rnx: line \d+: file ends inside the record"):
        read_rinex_nav(tmp_path / "t.rnx")
