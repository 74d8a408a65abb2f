"""BeiDou D2 (GEO) subframe-1 pages built bit by bit from the ICD layout (BDS-SIS-ICD-B1I 3.0
§5.3.3): the decoder reassembles the split fields with their signs, keeps page cycles apart, and
the decoded ephemeris of a published C01 record puts the satellite on its geostationary slot."""

import numpy as np
import pandas as pd
import pytest

from navsofe.io.ubx_gnss import bds_d2_ephemeris, beidou_ephemerides, decode_bds_d2_page

#: subframe 1 of D2, page by page: the fields after the page number in transmission order (name,
#: bits on this page); a field continued on the next page sends its most significant bits first.
#: Page 2 (ionosphere) is sent as zeros; "rsv" are reserved bits.
_ORDER = {
    1: [("sath1", 1), ("aodc", 5), ("urai", 4), ("wn", 13), ("toc", 17), ("tgd1", 10), ("tgd2", 10)],
    2: [],
    3: [("rsv", 38), ("a0", 24), ("a1", 4)],
    4: [("a1", 18), ("a2", 11), ("aode", 5), ("deltan", 16), ("cuc", 14)],
    5: [("cuc", 4), ("m0", 32), ("cus", 18), ("e", 10)],
    6: [("e", 22), ("sqrta", 32), ("cic", 10)],
    7: [("cic", 8), ("cis", 18), ("toe", 17), ("i0", 21)],
    8: [("i0", 11), ("crc", 18), ("crs", 18), ("omegadot", 19)],
    9: [("omegadot", 5), ("omega0", 32), ("omega", 27)],
    10: [("omega", 5), ("idot", 14)],
}
_WIDTH = {"sath1": 1, "aodc": 5, "urai": 4, "wn": 13, "toc": 17, "tgd1": 10, "tgd2": 10, "rsv": 38, "a0": 24,
          "a1": 22, "a2": 11, "aode": 5, "deltan": 16, "cuc": 18, "m0": 32, "cus": 18, "e": 32, "sqrta": 32,
          "cic": 18, "cis": 18, "toe": 17, "i0": 32, "crc": 18, "crs": 18, "omegadot": 24, "omega0": 32,
          "omega": 32, "idot": 14}
PI = 3.1415926535898
#: LSB of each field in SI units (ICD Table 5-9; TGD 0.1 ns)
_LSB = {"toc": 8.0, "toe": 8.0, "tgd1": 1e-10, "tgd2": 1e-10, "a0": 2.0**-33, "a1": 2.0**-50, "a2": 2.0**-66,
        "deltan": 2.0**-43 * PI, "cuc": 2.0**-31, "m0": 2.0**-31 * PI, "e": 2.0**-33, "cus": 2.0**-31,
        "sqrta": 2.0**-19, "cic": 2.0**-31, "cis": 2.0**-31, "i0": 2.0**-31 * PI, "crc": 2.0**-6, "crs": 2.0**-6,
        "omegadot": 2.0**-43 * PI, "omega0": 2.0**-31 * PI, "omega": 2.0**-31 * PI, "idot": 2.0**-43 * PI}

#: a published broadcast record of C01 (GEO, 140 deg E), BDT 2019-05-09 01:00 (BDT week 696), as
#: RINEX 3 prints it: the values are the ICD integers times the LSBs above
C01 = {"a0": 5.602736491710e-04, "a1": 4.826539168334e-11, "a2": 0.0, "aode": 1, "crs": -6.211875e+02,
       "deltan": -3.925877814283e-09, "m0": -2.167503995504e+00, "cuc": -2.036709338427e-05,
       "e": 2.164692850783e-04, "cus": 2.449378371239e-07, "sqrta": 6.493401098251e+03, "toe": 349200.0,
       "cic": -2.691522240639e-07, "omega0": -3.043904224429e+00, "cis": -1.937150955200e-07,
       "i0": 9.950466975175e-02, "crc": -9.0625e-01, "omega": 1.703501283060e+00, "omegadot": 4.950206195958e-09,
       "idot": 6.410981328820e-10, "wn": 696, "sath1": 0, "tgd1": 1.42e-08, "tgd2": -1.04e-08, "toc": 349200.0,
       "urai": 1, "aodc": 0}


def _parity(x11: int) -> int:
    """The 4 BCH(15,11) parity bits of 11 information bits: (x11 x^4) mod (x^4 + x + 1)."""
    reg = x11 << 4
    for i in range(14, 3, -1):
        if (reg >> i) & 1:
            reg ^= 0b10011 << (i - 4)
    return reg


def _subframe_words(sow: int, page: int, ints: dict) -> list[int]:
    """Ten u-blox words (30 bits each: information bits, then parity) of one D2 subframe 1 page."""
    left = {k: (v & ((1 << _WIDTH[k]) - 1), _WIDTH[k]) for k, v in ints.items()}  # two's complement
    left["rsv"] = (0, 38)
    for q in range(1, page):  # the bits already sent on earlier pages
        for name, n in _ORDER[q]:
            left[name] = (left[name][0], left[name][1] - n)
    bits = [int(c) for c in "11100010010"] + [0] * 4 + [0, 0, 1]  # preamble, Rev, FraID = 1
    bits += [(sow >> (19 - i)) & 1 for i in range(20)] + [(page >> (3 - i)) & 1 for i in range(4)]
    for name, n in _ORDER[page]:
        v, rem = left[name]
        bits += [(v >> (rem - 1 - i)) & 1 for i in range(n)]
        left[name] = (v, rem - n)
    bits += [0] * (224 - len(bits))
    val = lambda bb: int("".join(map(str, bb)), 2)  # noqa: E731
    words = [(val(bits[:26]) << 4) | _parity(val(bits[15:26]))]
    for k in range(9):
        info = bits[26 + 22 * k:48 + 22 * k]
        words.append((val(info) << 8) | (_parity(val(info[:11])) << 4) | _parity(val(info[11:])))
    return words


def _integers(values: dict) -> dict:
    out = {}
    for k, v in values.items():
        q = v / _LSB[k] if k in _LSB else v
        assert abs(q - round(q)) < 1e-2 + 1e-12 * abs(q), k  # the record lies on the ICD's grid
        out[k] = int(round(q))
    return out


def _cycle(sow1: int, ints: dict, pages=range(1, 11)) -> list[list[int]]:
    return [_subframe_words(sow1 + 3 * (p - 1), p, ints) for p in pages]


def _table(sv: str, frames: list[list[int]], sig: int = 1) -> pd.DataFrame:
    return pd.DataFrame({"gnss": 3, "sig_id": sig, "n_words": 10, "sv": sv, "words": [tuple(w) for w in frames]})


def test_d2_pages_decode_to_the_icd_values_split_fields_and_signs():
    ints = _integers(C01)
    flipped = {k: -v if k in _LSB and k not in ("toc", "toe", "e", "sqrta") else v for k, v in ints.items()}
    for case in (ints, flipped):  # the real record, then every signed field negated
        pages = {p["page"]: p for p in map(decode_bds_d2_page, _cycle(348900, case))}
        assert sorted(pages) == list(range(1, 11)) and pages[4]["sow"] == 348909
        eph = bds_d2_ephemeris(pages)
        for k, q in case.items():
            want = q * _LSB[k] if k in _LSB else q
            assert eph[k] == pytest.approx(want, rel=1e-15, abs=1e-300), k
    assert eph["a1"] < 0 and eph["i0"] < 0 and eph["omega"] < 0 and eph["omegadot"] < 0 and eph["cuc"] > 0
    # a flipped bit fails the BCH check; a missing page or one from another cycle gives nothing
    bad = _cycle(348900, ints)[5]
    bad[3] ^= 1 << 20
    assert decode_bds_d2_page(bad) is None
    pages = {p["page"]: p for p in map(decode_bds_d2_page, _cycle(348900, ints))}
    assert bds_d2_ephemeris({k: v for k, v in pages.items() if k != 6}) is None
    pages[6] = decode_bds_d2_page(_subframe_words(348900 + 15 + 30, 6, ints))
    assert bds_d2_ephemeris(pages) is None


def test_d2_table_keeps_cycles_apart_and_gives_a_geostationary_orbit():
    from navsofe.earth import ecef_to_geodetic
    from navsofe.gnss.systems import BeidouEphemeris
    from navsofe.gpstime import week_sow_to_gps_seconds

    ints = _integers(C01)
    other = dict(ints, aode=2, toe=ints["toe"] + 3600 // 8, toc=ints["toc"] + 3600 // 8, m0=ints["m0"] + 12345)
    frames = _cycle(348900, ints)
    frames += _cycle(348930, other, pages=[p for p in range(1, 11) if p != 5])  # page 5 lost: no record
    # a cycle whose pages 7-10 carry the next issue (toe != toc): no record either
    frames += _cycle(348960, ints, pages=range(1, 7)) + _cycle(348960, other, pages=range(7, 11))
    nav = beidou_ephemerides(_table("C01", frames))
    assert nav.sizes["record"] == 1 and int(nav["IODE"].values[0]) == 1
    for k, name in (("sqrta", "sqrtA"), ("e", "Eccentricity"), ("i0", "Io"), ("omega", "omega"), ("cuc", "Cuc"),
                    ("omegadot", "OmegaDot"), ("a1", "SVclockDrift"), ("tgd2", "IODC"), ("crs", "Crs")):
        assert float(nav[name].values[0]) == pytest.approx(C01[k], rel=1e-9, abs=0.01 * _LSB[k]), k
    assert float(nav["GPSWeek"].values[0]) == 696 + 1356 and float(nav["TransTime"].values[0]) == 348900
    # the orbit (GEO: the -5 deg rotation about x of the ICD) at t_oe and over two hours
    eph = BeidouEphemeris(nav)
    t = week_sow_to_gps_seconds(696 + 1356, 349200.0) + 14.0 + np.arange(-3600.0, 3601.0, 900.0)
    st = eph.state(["C01"] * len(t), t)
    assert st.valid.all()
    r = np.linalg.norm(st.pos, axis=1)
    lat, lon, _ = ecef_to_geodetic(st.pos)
    assert np.all(np.abs(r - 42164.2e3) < 15e3)  # a = sqrtA^2 = 42,164.26 km, e = 2.2e-4
    assert np.all(np.abs(np.rad2deg(lat)) < 2.0) and np.all(np.abs(np.rad2deg(lon) - 140.0) < 1.0)
    assert np.all(np.linalg.norm(st.vel, axis=1) < 100.0)  # nearly at rest in ECEF
    d = np.diff(st.pos, axis=0) / 900.0  # the velocity is the position's derivative
    assert np.allclose(d, 0.5 * (st.vel[1:] + st.vel[:-1]), atol=0.05)
