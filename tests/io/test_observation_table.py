"""Observation tables with given satellite states: read from CSV, Parquet and a DataFrame, solved
by SPP against the same data through the RINEX + SP3 path and the station's known position."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from navsofe.errors import DataFormatError
from navsofe.gnss.ephemeris import PreciseEphemeris, state_at_transmission
from navsofe.gnss.given import GivenSatellites, spp_from_table
from navsofe.gnss.spp import SppOptions, select_pseudoranges, solve_spp
from navsofe.gpstime import datetime64_to_gps_seconds
from navsofe.io.observation_table import ObservationTableSpec, read_observation_table
from navsofe.io.rinex import read_rinex_obs
from navsofe.io.sp3 import read_sp3
from navsofe.io.tables import TimeSpec

ARL = "GPSTk-ARL1-rinex-2015"
ARL_XYZ = np.array([-740290.5139, -5457071.6954, 3207245.7728])  # PRSolve's weighted-average position
OPTS = SppOptions(dual_frequency=True, elevation_mask=0.0, weighting="none", met=(20.0, 1013.0, 50.0), doppler=False)


@pytest.fixture(scope="module")
def arl(shared_data):
    obs = read_rinex_obs(shared_data / ARL / "arlm200b.15o").isel(time=slice(0, 30))
    sp3 = PreciseEphemeris(read_sp3(shared_data / ARL / "test_input_sp3_nav_2015_200.sp3"))
    pr, _, is_gps, svs = select_pseudoranges(obs, OPTS)
    t = datetime64_to_gps_seconds(obs["time"].values)
    rows = []
    for k in range(len(t)):
        m = is_gps & np.isfinite(pr[k])
        s = np.array(svs)[m]
        st, _ = state_at_transmission(sp3, s, t[k], pr[k, m])
        for i in np.flatnonzero(st.valid):
            rows.append(dict(gps_s=t[k], constellation="GPS", svid=int(s[i][1:]), rho=pr[k, m][i],
                             x_km=st.pos[i, 0] / 1e3, y_km=st.pos[i, 1] / 1e3, z_km=st.pos[i, 2] / 1e3,
                             vx=st.vel[i, 0], vy=st.vel[i, 1], vz=st.vel[i, 2], clk_m=299792458.0 * st.clock[i]))
    return obs, sp3, pd.DataFrame(rows)


def _spec_for(df):
    """The table in metres (the file layout below is in km: renamed and scaled by the test)."""
    return ObservationTableSpec(TimeSpec("gps"), sat_clock_units="m",
                                rename=dict(time="gps_s", system="constellation", prn="svid", pseudorange="rho",
                                            sat_x="x_m", sat_y="y_m", sat_z="z_m", sat_vx="vx", sat_vy="vy",
                                            sat_vz="vz", sat_clock="clk_m"))


def _metres(df):
    out = df.drop(columns=["x_km", "y_km", "z_km"])
    for c in "xyz":
        out[f"{c}_m"] = df[f"{c}_km"] * 1e3
    return out


def test_table_spp_matches_the_rinex_sp3_path_and_the_station(arl, tmp_path):
    obs, sp3, df = arl
    df = _metres(df)
    ds = read_observation_table(df, _spec_for(df))
    assert ds.attrs["navsofe_kind"] == "observation_table" and ds.sizes["time"] == 30
    assert np.isnan(ds["range_rate"].values).all() and ds["sat_clock"].attrs["units"] == "s"
    # CSV and Parquet give the same Dataset
    df.to_csv(tmp_path / "obs.csv", index=False)
    df.to_parquet(tmp_path / "obs.parquet")
    for f in ("obs.csv", "obs.parquet"):
        other = read_observation_table(tmp_path / f, _spec_for(df))
        assert np.allclose(other["sat_x"].values, ds["sat_x"].values, equal_nan=True, rtol=0, atol=1e-6)
    sol = spp_from_table(ds, OPTS)
    ref = solve_spp(obs, sp3, OPTS)
    a = np.stack([sol[k].values for k in ("ecef_x", "ecef_y", "ecef_z")], axis=1)
    b = np.stack([ref[k].values for k in ("ecef_x", "ecef_y", "ecef_z")], axis=1)
    assert np.all(sol["valid"].values == 1) and np.nanmax(np.abs(a - b)) < 1e-3
    assert np.allclose(sol["clock_bias"].values, ref["clock_bias"].values, atol=1e-3)
    assert np.linalg.norm(np.mean(a, axis=0) - ARL_XYZ) < 3.0


def test_given_states_carried_to_the_requested_time(arl):
    _, sp3, df = arl
    df = _metres(df)
    src = GivenSatellites(read_observation_table(df, _spec_for(df)))
    sv = src.satellites[0]
    row = df[df["svid"] == int(sv[1:])].iloc[0]
    t_tx = row["gps_s"] - row["rho"] / 299792458.0 - row["clk_m"] / 299792458.0
    st = src.state([sv], [t_tx + 0.01])
    truth = sp3.state([sv], [t_tx + 0.01])
    assert st.valid[0] and np.linalg.norm(st.pos[0] - truth.pos[0]) < 0.01
    assert not src.state([sv], [t_tx + 5.0]).valid[0]


@pytest.mark.parametrize(("change", "fragment"), [
    (lambda d: d.assign(constellation="Glonas"), "column 'constellation': row 1: 'Glonas' is not a satellite system"),
    (lambda d: d.assign(svid=0), "column 'svid': row 1: 0 is not a satellite number"),
    (lambda d: d.assign(gps_s=d["gps_s"].values[::-1]), "time decreases"),
    (lambda d: pd.concat([d.iloc[:1], d.iloc[:1]]), "row 2: G"),
    (lambda d: d.assign(x_m=d["x_m"] / 1e3, y_m=d["y_m"] / 1e3, z_m=d["z_m"] / 1e3),
     "column 'x_m': row 1: the satellite is"),
    (lambda d: d.drop(columns=["rho"]), "no column 'rho'"),
])
def test_bad_tables_are_one_line_errors_naming_the_column(arl, change, fragment):
    df = _metres(arl[2]).iloc[:20].reset_index(drop=True)
    with pytest.raises(DataFormatError) as exc:
        read_observation_table(change(df), _spec_for(df))
    msg = str(exc.value)
    assert "\n" not in msg and fragment in msg and "observation DataFrame" in msg, msg
