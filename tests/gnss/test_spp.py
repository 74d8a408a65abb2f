"""Single-point positioning against GPSTk PRSolve (ARL1) and the GEONET station coordinates."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from navsofe.earth import ecef_to_geodetic
from navsofe.frames import dcm_nav_from_gps
from navsofe.gnss.ephemeris import BroadcastEphemeris, PreciseEphemeris
from navsofe.gnss.spp import SppOptions, solve_spp
from navsofe.gpstime import datetime64_to_gps_seconds
from navsofe.io.rinex import read_rinex_nav, read_rinex_obs
from navsofe.io.sp3 import read_sp3

ARL = "GPSTk-ARL1-rinex-2015"
GEO = "RTKLIB-test-rinex-GEONET-2005"


def _prsolve_reference(path):
    """NAV lines (week, sow, X, Y, Z, clock m) and RMS lines (nsat, rms, tdop, pdop, gdop) of PRSolve."""
    nav, rms = [], []
    for ln in path.read_text().splitlines():
        if ln.startswith("RPF GPS:12:WC NAV"):
            p = ln.split()
            nav.append([float(v) for v in p[3:8]] + [float(p[9])])
        elif ln.startswith("RPF GPS:12:WC RMS"):
            p = ln.split()
            rms.append([float(v) for v in p[5:10]])
    return np.array(nav), np.array(rms)


@pytest.fixture(scope="module")
def arl_solution(shared_data):
    obs = read_rinex_obs(shared_data / ARL / "arlm200b.15o")
    eph = PreciseEphemeris(read_sp3(shared_data / ARL / "test_input_sp3_nav_2015_200.sp3"))
    # PRSolve_Required.exp settings: GPS:12:WC (dual-frequency P(Y) codes, C as fallback), RAIM with
    # RMS limit 6.5 m, no elevation mask, no weighting, trop at 20 C / 1013 mb / 50 % RH
    opts = SppOptions(dual_frequency=True, elevation_mask=0.0, weighting="none", met=(20.0, 1013.0, 50.0),
                      rms_limit=6.5, convergence=3e-7)
    return solve_spp(obs, eph, opts)


def test_spp_matches_prsolve(shared_data, arl_solution):
    ref, ref_rms = _prsolve_reference(shared_data / ARL / "PRSolve_Required.exp")
    sol = arl_solution
    assert sol.sizes["time"] == len(ref) == 120
    week, sow = np.divmod(datetime64_to_gps_seconds(sol["time"].values), 604800.0)
    np.testing.assert_array_equal(week, ref[:, 0])
    np.testing.assert_allclose(sow, ref[:, 1])
    assert sol["valid"].all()
    xyz = np.stack([sol["ecef_x"], sol["ecef_y"], sol["ecef_z"]], axis=1)
    d = xyz - ref[:, 2:5]
    rms3d = np.sqrt(np.mean(np.sum(d**2, axis=1)))
    mean_diff = np.linalg.norm(xyz.mean(axis=0) - ref[:, 2:5].mean(axis=0))
    assert rms3d < 1.0, rms3d  # issue 6 acceptance: < 1 m 3-D RMS of the differences
    assert mean_diff < 0.3, mean_diff  # and the mean within 0.3 m of PRSolve's mean
    # PRSolve's printed summary mean
    np.testing.assert_allclose(xyz.mean(axis=0), [-740290.5038, -5457071.6836, 3207245.7494], atol=0.3)
    # same satellites (count per epoch, after RAIM) and DOPs to print precision
    np.testing.assert_array_equal(sol["nsat"].values, ref_rms[:, 0])
    np.testing.assert_allclose(sol["pdop"].values, ref_rms[:, 3], atol=0.006)
    np.testing.assert_allclose(sol["gdop"].values, ref_rms[:, 4], atol=0.006)
    # receiver clock (m) -- common to all satellites, so a strong check of clock/relativity handling
    assert np.sqrt(np.mean((sol["clock_bias"].values - ref[:, 5]) ** 2)) < 0.5
    for v in ("ecef_x", "ecef_y", "ecef_z", "clock_bias"):
        assert sol[v].attrs["units"] == "m"


def test_spp_doppler_velocity_static(arl_solution):
    speed = np.sqrt(arl_solution["vel_x"] ** 2 + arl_solution["vel_y"] ** 2 + arl_solution["vel_z"] ** 2)
    # a static antenna: Doppler velocity noise is at the cm/s level for this receiver
    assert float(np.sqrt(np.mean(speed.values**2))) < 0.1
    assert arl_solution["vel_x"].attrs["units"] == "m/s"


@pytest.mark.parametrize("station", ["0759", "3040"])
def test_spp_single_frequency_broadcast_geonet(shared_data, station):
    obs = read_rinex_obs(shared_data / GEO / f"{station}0920.05o")
    nav = read_rinex_nav(shared_data / GEO / f"{station}0920.05n")
    opts = SppOptions(ion_alpha=nav.attrs["ion_alpha"], ion_beta=nav.attrs["ion_beta"])
    sol = solve_spp(obs, BroadcastEphemeris(nav), opts)
    truth = np.array(obs.attrs["position"])  # header APPROX POSITION, GSI station coordinate
    xyz = np.stack([sol["ecef_x"], sol["ecef_y"], sol["ecef_z"]], axis=1)
    d = xyz - truth
    rms3d = np.sqrt(np.mean(np.sum(d**2, axis=1)))
    assert sol["valid"].sum() == 120
    assert rms3d < 10.0, rms3d  # issue 6 acceptance; measured ~1.0 m (0759) and ~1.3 m (3040)
    assert rms3d < 2.0  # regression guard on the models (Klobuchar, Saastamoinen, T_GD, weights)
    lat, lon, _ = ecef_to_geodetic(truth)
    enu = d @ dcm_nav_from_gps(lat, lon).T
    assert np.all(np.abs(enu.mean(axis=0)) < 1.5)
    assert float(sol["gdop"].max()) < 6.0


def test_spp_ionosphere_matters_single_frequency(shared_data):
    obs = read_rinex_obs(shared_data / GEO / "07590920.05o").isel(time=slice(0, 20))
    nav = read_rinex_nav(shared_data / GEO / "07590920.05n")
    truth = np.array(obs.attrs["position"])

    def up_bias(**kw):
        sol = solve_spp(obs, BroadcastEphemeris(nav), SppOptions(**kw))
        d = np.stack([sol["ecef_x"], sol["ecef_y"], sol["ecef_z"]], axis=1) - truth
        return float(np.mean(d @ (truth / np.linalg.norm(truth))))

    with_iono = up_bias(ion_alpha=nav.attrs["ion_alpha"], ion_beta=nav.attrs["ion_beta"])
    without = up_bias(ionosphere="none")
    # the uncorrected ionosphere pushes the solution up by metres; Klobuchar removes most of it
    assert without > 3.0 and abs(with_iono) < 1.5


def test_cli_spp_writes_netcdf(shared_data, tmp_path):
    from navsofe.cli.main import main

    out = tmp_path / "arl.nc"
    rc = main(["spp", str(shared_data / ARL / "arlm200b.15o"), "--sp3",
               str(shared_data / ARL / "test_input_sp3_nav_2015_200.sp3"), "--dual-frequency", "--mask", "0",
               "--weighting", "none", "--met", "20,1013,50", "--out", str(out)])
    assert rc == 0
    ds = xr.load_dataset(out)
    for v in ("ecef_x", "ecef_y", "ecef_z", "clock_bias", "nsat", "gdop", "pdop"):
        assert ds[v].dims == ("time",)
        assert "units" in ds[v].attrs
    assert ds.sizes["time"] == 120 and ds.attrs["time_system"] == "GPS"
    ref, _ = _prsolve_reference(shared_data / ARL / "PRSolve_Required.exp")
    d = np.stack([ds["ecef_x"], ds["ecef_y"], ds["ecef_z"]], axis=1) - ref[:, 2:5]
    assert np.sqrt(np.mean(np.sum(d**2, axis=1))) < 1.0


def test_cli_spp_user_errors(shared_data, tmp_path, capsys):
    from navsofe.cli.main import main

    obs = str(shared_data / ARL / "arlm200b.15o")
    assert main(["spp", obs, "--out", str(tmp_path / "x.nc")]) == 2
    assert "--nav" in capsys.readouterr().err
    assert main(["spp", obs, "--nav", str(tmp_path / "missing.15n"), "--out", str(tmp_path / "x.nc")]) == 2
    assert main(["spp", obs, "--nav", str(shared_data / ARL / "arlm2000.15n"), "--out", str(tmp_path / "x.txt")]) == 2
    bad = tmp_path / "bad.15o"
    bad.write_text("".join((shared_data / ARL / "arlm200b.15o").read_text().splitlines(keepends=True)[:40]))
    assert main(["spp", str(bad), "--nav", str(shared_data / ARL / "arlm2000.15n"), "--out", str(tmp_path / "x.nc")]) == 2
    err = capsys.readouterr().err
    assert "bad.15o: line" in err and "Traceback" not in err
