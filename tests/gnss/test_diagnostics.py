"""Pseudorange diagnostics on ARL1: injected bias/drift, outlier, cycle slip and time-tag offset are found."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from navsofe.gnss.diagnostics import pseudorange_diagnostics
from navsofe.gnss.ephemeris import PreciseEphemeris
from navsofe.gnss.spp import SppOptions
from navsofe.io.rinex import read_rinex_obs
from navsofe.io.sp3 import read_sp3

ARL = "GPSTk-ARL1-rinex-2015"
#: PRSolve's weighted-average position of ARL1 (PRSolve_Required.exp), the reference point
ARL_XYZ = np.array([-740290.5139, -5457071.6954, 3207245.7728])
OPTS = SppOptions(dual_frequency=True, elevation_mask=0.0, met=(20.0, 1013.0, 50.0))


@pytest.fixture(scope="module")
def arl(shared_data):
    obs = read_rinex_obs(shared_data / ARL / "arlm200b.15o")
    eph = PreciseEphemeris(read_sp3(shared_data / ARL / "test_input_sp3_nav_2015_200.sp3"))
    return obs, eph


def test_clean_data(arl):
    obs, eph = arl
    dg = pseudorange_diagnostics(obs, eph, ARL_XYZ, options=OPTS)
    assert dg["residual"].attrs["units"] == "m" and dg["drift"].attrs["units"] == "m/s"
    long_arcs = dg["n_obs"].values > 60
    # precise orbits + dual-frequency P code at a good station: biases of a few m at most, fits ~1-2 m
    assert np.all(np.abs(dg["bias"].values[long_arcs]) < 4.0)
    assert np.all(dg["fit_rms"].values[long_arcs] < 3.0)
    # time tags are right: |offset| within 2 sigma of zero and under 1.5 ms
    dt, sig = dg.attrs["time_tag_offset"], dg.attrs["time_tag_offset_sigma"]
    assert abs(dt) < max(2.5 * sig, 1e-4) and abs(dt) < 1.5e-3


def test_injected_faults_are_found(arl):
    obs, eph = arl
    sv, k_out, k_slip = "G12", 40, 70
    o = obs.copy(deep=True)
    i = list(o.sv.values).index(sv)
    t = (o.time.values - o.time.values[0]).astype(np.int64) * 1e-9
    ramp = 5.0 + 0.01 * t  # 5 m bias + 1 cm/s drift on both codes (survives the iono-free combination)
    for code in ("P1", "P2"):
        o[code][:, i] = o[code].values[:, i] + ramp
    o["P1"][k_out, i] = o["P1"].values[k_out, i] + 40.0  # a 40 m outlier (x 2.55 in the IF combination)
    o["L1"][k_slip:, i] = o["L1"].values[k_slip:, i] + 7.0  # a 7-cycle slip on L1
    base = pseudorange_diagnostics(obs, eph, ARL_XYZ, options=OPTS)
    dg = pseudorange_diagnostics(o, eph, ARL_XYZ, options=OPTS)
    assert float(dg["drift"].sel(sv=sv) - base["drift"].sel(sv=sv)) == pytest.approx(0.01, abs=2e-3)
    assert float(dg["bias"].sel(sv=sv) - base["bias"].sel(sv=sv)) == pytest.approx(5.0, abs=1.0)
    assert dg["outlier"].sel(sv=sv).values[k_out] == 1
    assert dg["cycle_slip"].sel(sv=sv).values[k_slip] == 1
    assert base["cycle_slip"].sel(sv=sv).values[k_slip] == 0


@pytest.mark.parametrize("offset", [3e-3, -5e-3])
def test_time_tag_offset_estimated(arl, offset):
    obs, eph = arl
    shifted = obs.assign_coords(time=obs.time.values + np.timedelta64(int(offset * 1e9), "ns"))
    base = pseudorange_diagnostics(obs, eph, ARL_XYZ, options=OPTS).attrs["time_tag_offset"]
    dg = pseudorange_diagnostics(shifted, eph, ARL_XYZ, options=OPTS)
    assert dg.attrs["time_tag_offset"] - base == pytest.approx(offset, abs=3e-4)


def test_plot(arl, tmp_path):
    from navsofe.plotting.gnss import plot_pseudorange_diagnostics, plot_spp_errors

    obs, eph = arl
    dg = pseudorange_diagnostics(obs.isel(time=slice(0, 40)), eph, ARL_XYZ, options=OPTS)
    fig = plot_pseudorange_diagnostics(dg)
    fig.savefig(tmp_path / "diag.png", dpi=60)
    assert (tmp_path / "diag.png").stat().st_size > 1000
    from navsofe.gnss.spp import solve_spp

    sol = solve_spp(obs.isel(time=slice(0, 20)), eph, OPTS)
    plot_spp_errors(sol, ARL_XYZ).savefig(tmp_path / "spp.png", dpi=60)


def _multi_constellation():
    """GPS, Galileo and BeiDou MEO records (no harmonic terms) spread over the sky."""
    from navsofe.gnss.systems import MultiEphemeris
    from navsofe.gpstime import gps_seconds_to_datetime64
    from navsofe.io.navrecords import NAV_FIELDS, nav_records

    week, toe = 2381, 410400.0
    tables = {}
    for sys_, a, prns in (("G", 26_560e3, (1, 2, 3, 4, 5)), ("E", 29_600e3, (11, 12, 13, 14)),
                          ("C", 27_900e3, (21, 22, 23, 24))):
        rows, svs, tocs = [], [], []
        for k, prn in enumerate(prns):
            v = dict.fromkeys(NAV_FIELDS, 0.0)
            v.update(sqrtA=np.sqrt(a), Eccentricity=0.005, Io=np.deg2rad(55.0), Omega0=-0.6 + 0.5 * k,
                     omega=0.3, M0=0.9 * k + (0.4 if sys_ == "E" else 0.0), Toe=toe - (14.0 if sys_ == "C" else 0.0),
                     GPSWeek=week, FitIntvl=4.0, SVclockBias=2e-5 * (k + 1), SVclockDrift=1e-11)
            rows.append([v[f] for f in NAV_FIELDS])
            svs.append(f"{sys_}{prn:02d}")
            tocs.append(gps_seconds_to_datetime64(week * 604800.0 + v["Toe"]))
        tables[sys_] = nav_records(svs, tocs, rows)
    return MultiEphemeris.from_tables(tables), week * 604800.0 + toe


def test_multi_gnss_residuals_with_one_clock_per_system():
    """Synthetic G+E+C codes (light time solved by fixed-point iteration, independent of the
    SPP's transmission-time step) with a receiver clock per system: the diagnostics recover
    each system's clock and leave residuals < 1 cm; a 20 m Galileo fault is the one outlier."""
    import xarray as xr

    from navsofe.earth import C_LIGHT
    from navsofe.gnss.geometry import sagnac_rotate
    from navsofe.gpstime import gps_seconds_to_datetime64

    src, t0 = _multi_constellation()
    rx = ARL_XYZ
    t = t0 + 30.0 * np.arange(24)
    svs = src.satellites
    clocks = {"G": 1000.0 + 0.5 * (t - t0), "E": 1030.0 + 0.5 * (t - t0), "C": 920.0 + 0.5 * (t - t0)}
    pr = np.full((t.size, len(svs)), np.nan)
    for k, tk in enumerate(t):
        tau = np.full(len(svs), 0.07)
        for _ in range(8):
            st = src.state(svs, tk - tau)
            tau = np.linalg.norm(sagnac_rotate(st.pos, tau) - rx, axis=1) / C_LIGHT
        pr[k] = C_LIGHT * tau + np.array([clocks[sv[0]][k] for sv in svs]) - C_LIGHT * st.clock
    pr[10, svs.index("E12")] += 20.0
    code = np.where([[s[0] == "C" for s in svs]], np.nan, pr)
    obs = xr.Dataset({"C1C": (("time", "sv"), code), "C2I": (("time", "sv"), np.where(np.isnan(code), pr, np.nan))},
                     coords={"time": gps_seconds_to_datetime64(t), "sv": svs})
    opts = SppOptions(systems="GEC", elevation_mask=-np.pi / 2, apply_tgd=False)
    ds = pseudorange_diagnostics(obs, src, rx, options=opts, apply_models=False)
    assert list(ds["system"].values) == ["G", "E", "C"] and ds.attrs["systems"] == "GEC"
    for c in "GEC":
        got = ds["system_clock"].sel(system=c).values
        assert np.allclose(got, clocks[c], atol=1e-2), c
    assert np.allclose(ds["clock"].values, clocks["G"], atol=1e-2)
    res = ds["residual"].values.copy()
    res[10, svs.index("E12")] = 0.0
    assert np.nanmax(np.abs(res)) < 1e-2 and np.isfinite(ds["residual"].values).all()
    flagged = np.argwhere(ds["outlier"].values == 1)
    assert flagged.tolist() == [[10, svs.index("E12")]]
