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
