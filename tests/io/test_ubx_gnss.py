"""Galileo I/NAV and BeiDou D1 from the walk's RXM-SFRBX: every page passes its CRC / BCH check,
and the decoded ephemerides position the walk within metres of its RTK track (a wrongly decoded
field gives kilometres)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from navsofe.io.ubx_gnss import bch15_ok, crc24q_ok, inav_page


def test_crc24q_and_bch_detect_a_flipped_bit():
    bits = [1, 0, 1, 1, 0, 0, 1, 0] * 3
    reg = 0
    for b in bits:  # the CRC of the message, then check it and a corrupted copy
        top = ((reg >> 23) & 1) ^ b
        reg = (reg << 1) & 0xFFFFFF
        reg ^= 0x864CFB if top else 0
    assert crc24q_ok(bits, reg) and not crc24q_ok([1 - bits[0]] + bits[1:], reg)
    assert bch15_ok(0) and not bch15_ok(1 << 14)


@pytest.fixture(scope="module")
def walk(shared_data):
    from navsofe.io.ubx import read_ubx

    p = shared_data / "rtklibexplorer-GNSS_IMU" / "walk_0827" / "gnss_1730.ubx"
    if not p.is_file():
        pytest.skip(f"{p} missing")
    return read_ubx(p)


def test_walk_galileo_and_beidou_ephemerides(walk):
    sf = walk.sfrbx
    pages = sf[(sf["gnss"] == 2) & (sf["sig_id"] == 1)]
    assert all(inav_page(list(w)) is not None for w in pages["words"])  # 396/396 CRC pass
    e, c = walk.navigation["E"], walk.navigation["C"]
    assert sorted(set(e["sv"].values)) == ["E07", "E08", "E13", "E14", "E26", "E29", "E33"]
    assert len(set(c["sv"].values)) == 8 and c.attrs["time_system"] == "BDT"
    nominal = e["sv"].values != "E14"  # E14 is on the eccentric orbit of the 2014 launch (e = 0.16)
    assert np.all(np.abs(e["sqrtA"].values[nominal] - 5440.6) < 0.1)  # a = 29,600 km
    assert np.all(e["Eccentricity"].values[nominal] < 0.01)
    assert 0.15 < float(e["Eccentricity"].values[~nominal][0]) < 0.17


def test_walk_multi_gnss_spp_against_rtk(walk, shared_data):
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples"))
    from walk_multignss import walk_spp

    h, n, _, _ = walk_spp(shared_data, "GEC")
    assert len(h) > 250 and np.median(n) >= 10
    assert np.sqrt(np.mean(h**2)) < 7.5  # 6.89 m with 11 satellites (7.85 m GPS only, 4 satellites)


def test_walk_tight_input_all_constellations(walk):
    """The tightly coupled filter's input from the walk's GPS, Galileo and BeiDou codes (first
    30 s): one inter-system bias per further system, each code with its own ionosphere-free
    noise factor and Doppler wavelength; the initial biases from the per-system SPP clocks.
    (The whole run, walk-tc-gec: examples/walk_tc_multignss.py, docs/real-data.md.)"""
    from navsofe.gnss.systems import FREQUENCIES
    from navsofe.ins.settings import GnssSettings
    from navsofe.ins.tight import TightInput

    raw = walk.rawx.isel(time=slice(0, 120))
    inp = TightInput.from_observations(raw, walk.navigation, GnssSettings(systems="GEC"))
    assert (inp.isb_systems, inp.clock_system, inp.combination) == ("EC", "G", "iono-free")
    ep = inp.epochs[60]
    letters = np.array([s[0] for s in ep.svs])
    assert set(letters) == {"G", "E", "C"} and len(ep.svs) >= 12
    assert np.array_equal(ep.isb, np.select([letters == "E", letters == "C"], [0, 1], -1))
    g_l1l2 = (FREQUENCIES["G", "1"] / FREQUENCIES["G", "2"]) ** 2
    assert np.allclose(ep.sigma_factor[letters == "G"], np.sqrt(g_l1l2**2 + 1) / (g_l1l2 - 1))  # 2.98
    g_e = (FREQUENCIES["E", "1"] / FREQUENCIES["E", "5"]) ** 2
    assert np.allclose(ep.sigma_factor[letters == "E"], np.sqrt(g_e**2 + 1) / (g_e - 1))  # 2.59
    assert np.allclose(ep.wavelength[letters == "G"], 299792458.0 / 1575.42e6)
    inp.spp_track(inp.t_abs[0])
    isb = inp.clock0(0.0)[2:]
    assert isb.shape == (2,) and np.all(np.abs(isb) < 30.0)
    assert inp.clock_sigmas == (30.0, 3.0, 10.0, 10.0)


def test_walk_tight_input_from_an_observation_table(walk):
    """The same walk epochs as an observation table (pseudorange, range rate, satellite states
    given per row): TightInput.from_table gives the epochs and clocks of the raw path."""
    import pandas as pd

    from navsofe.gpstime import gps_seconds_to_datetime64
    from navsofe.ins.settings import GnssSettings
    from navsofe.ins.tight import TightInput
    from navsofe.io.observation_table import read_observation_table

    raw = walk.rawx.isel(time=slice(0, 80))
    g = GnssSettings(systems="GEC")
    a = TightInput.from_observations(raw, walk.navigation, g)
    rows = [dict(time=str(gps_seconds_to_datetime64(ep.t)), system=s[0], prn=int(s[1:]), pseudorange=ep.pr[i],
                 range_rate=ep.rr[i], sat_x=ep.pos_s[i, 0], sat_y=ep.pos_s[i, 1], sat_z=ep.pos_s[i, 2],
                 sat_vx=ep.vel_s[i, 0], sat_vy=ep.vel_s[i, 1], sat_vz=ep.vel_s[i, 2], sat_clock=ep.clk_s[i],
                 sat_clock_rate=ep.clkr_s[i]) for ep in a.epochs for i, s in enumerate(ep.svs)]
    b = TightInput.from_table(read_observation_table(pd.DataFrame(rows)), g)
    assert (b.isb_systems, b.clock_system) == (a.isb_systems, a.clock_system) == ("EC", "G")
    for ea, eb in zip(a.epochs[::10], b.epochs[::10], strict=True):
        order = np.argsort(eb.svs)
        ia = np.argsort(ea.svs)
        assert np.array_equal(ea.svs[ia], eb.svs[order]) and np.array_equal(ea.isb[ia], eb.isb[order])
        assert np.allclose(ea.pos_s[ia], eb.pos_s[order], atol=1e-3)
        assert np.allclose(ea.pr[ia], eb.pr[order]) and np.allclose(ea.rr[ia], eb.rr[order], equal_nan=True)
    a.spp_track(a.t_abs[0])
    b.spp_track(b.t_abs[0])
    assert np.allclose(a.clock0(0.0), b.clock0(0.0), atol=0.05)


def _glonass_words(fields: list[tuple[int, int, float, bool]]) -> tuple[int, ...]:
    """Four u-blox words of one GLONASS string: (list index = 85 - ICD bit, n bits, value,
    sign-magnitude) per field; the idle bit and the Hamming bits 0."""
    bits = [0] * 128
    for start, n, value, sm in fields:
        v = int(round(value))
        mag = abs(v) if sm else v & ((1 << n) - 1)
        for i in range(n - (1 if sm else 0)):
            bits[start + n - 1 - i] = (mag >> i) & 1
        if sm:
            bits[start] = 1 if v < 0 else 0
    return tuple(int("".join(map(str, bits[32 * k:32 * k + 32])), 2) for k in range(4))


def test_glonass_strings_decoded_and_the_icd_example_orbit():
    """Strings 1-4 built from the ICD 5.1 Table 4.5 layout with the state of the ICD's
    numerical-integration example (t_b = 11700 s: x = 7003.008789 km, ..., its result 600 s
    later x = 7523.174819 km, y = -10506.961965 km, z = 21999.239413 km, v = (0.950126,
    2.855687, 1.040679) km/s), negative sign-magnitude fields, the channel from freqId: the
    decoded record integrated by GlonassEphemeris reproduces the ICD's result."""
    import pandas as pd

    from navsofe.gnss.glonass import GlonassEphemeris
    from navsofe.gpstime import datetime64_to_gps_seconds
    from navsofe.io.ubx_gnss import decode_glonass_string, glonass_ephemerides, glonass_string

    state = {"x": (7003.008789, 0.7835417, 0.0), "y": (-12206.626953, 2.8042530, 1.7e-9),
             "z": (21280.765625, 1.3525150, -5.41e-9)}
    tau_n, gamma_n, tb = -2.1e-5, -1.8e-12, 11700.0

    def orbit(axis):
        p, v, a = state[axis]
        return [(21, 24, v * 2**20, True), (45, 5, a * 2**30, True), (50, 27, p * 2**11, True)]

    s1 = [(1, 4, 1, False), (7, 2, 1, False), (9, 5, 3, False), (14, 6, 14, False), (20, 1, 1, False)] + orbit("x")
    s2 = [(1, 4, 2, False), (5, 3, 0, False), (9, 7, tb / 900, False)] + orbit("y")
    s3 = [(1, 4, 3, False), (6, 11, gamma_n * 2**40, True), (20, 1, 0, False)] + orbit("z")
    s4 = [(1, 4, 4, False), (5, 22, tau_n * 2**30, True), (32, 5, 3, False), (59, 11, 1234, False),
          (70, 5, 7, False)]
    words = [_glonass_words(s) for s in (s1, s2, s3, s4)]
    d = [decode_glonass_string(glonass_string(w)) for w in words]
    assert [x["string"] for x in d] == [1, 2, 3, 4]
    assert d[0]["tk"] == 3 * 3600 + 14 * 60 + 30 and d[1]["tb"] == tb and d[3]["nt"] == 1234 and d[3]["n"] == 7
    assert d[0]["x"] == pytest.approx(7003.008789e3, abs=0.5) and d[1]["y"] == pytest.approx(-12206.626953e3, abs=0.5)
    assert d[2]["az"] == pytest.approx(-5.41e-6, abs=4.7e-7) and d[2]["gamma_n"] == pytest.approx(gamma_n, abs=1e-12)
    assert d[3]["tau_n"] == pytest.approx(tau_n, abs=1e-9) and d[3]["en"] == 3
    # the frame as an SFRBX table: Moscow day 2024-05-19 (UTC 2024-05-18 21:00), GPS - UTC = 18 s
    t_b = float(datetime64_to_gps_seconds(np.datetime64("2024-05-18T21:00:00"))) + 18.0 + tb
    sf = pd.DataFrame(dict(gnss=6, sv="R07", sig_id=0, freq_id=7 - 3, n_words=4, words=words, record=np.arange(4),
                           t_rawx=t_b + 100.0 + 2.0 * np.arange(4)))
    nav = glonass_ephemerides(sf, 18)
    assert nav.sizes["record"] == 1 and nav["t_toe"].values[0] == t_b and nav["channel"].values[0] == -3
    assert nav["tau_n"].values[0] == pytest.approx(-tau_n, abs=1e-9)  # the RINEX sign
    eph = GlonassEphemeris(nav)
    st = eph.state(["R07"], [t_b + 600.0])
    assert st.valid[0] and st.clock[0] == pytest.approx(-tau_n + gamma_n * 600.0, abs=1e-9)
    icd = np.array([7523.174819, -10506.961965, 21999.239413]) * 1e3
    assert np.linalg.norm(st.pos[0] - icd) < 1.5, st.pos[0] - icd
    assert np.linalg.norm(st.vel[0] - np.array([0.950126, 2.855687, 1.040679]) * 1e3) < 5e-3
    # a string whose idle bit is set is refused; an incomplete frame gives no ephemeris
    bad = list(words[0])
    bad[0] |= 1 << 31
    assert glonass_string(bad) is None
    assert glonass_ephemerides(sf.iloc[:3], 18) is None
