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
