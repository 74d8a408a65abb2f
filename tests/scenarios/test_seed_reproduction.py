"""The seed's own runs (§4.3, §4.4.3, §5.2) from the shipped seed-* scenarios: each quantitative
statement of the thesis held at navsofe's number of docs/seed-reproduction.md (agreements, and
the explained disagreements at navsofe's explained value)."""

from __future__ import annotations

import numpy as np
import pytest

import navsofe

FT = 0.3048


def _col(ds, name):
    names = [str(s) for s in ds["state"].values]
    return names.index(name)


def _scalars(ds, kind, t_min=0.0):
    ty = ds["update_type"].values.astype(str)
    sel = (ty == kind) & (ds["update_time"].values > t_min)
    return ds["residual_mean"].values[sel], ds["residual_sigma"].values[sel], ds["update_component"].values.astype(str)[sel]


def _multiple_of(r_ft, step):
    return np.allclose(r_ft / step, np.round(r_ft / step), atol=1e-6, rtol=0)


# ----- §4.3, Figure 4.1 -------------------------------------------------------------------------
def test_43_gps_model_alone_for_one_hour():
    ds = navsofe.run("seed-4.3-gps-alone", progress=False)
    t = ds["time"].values
    v = (ds["sigma_filter"].values / FT) ** 2
    assert t[1] == 10.0 and t[-1] == 3600.0
    np.testing.assert_allclose(v[:, _col(ds, "gps.clock_drift")], 9e10, rtol=1e-12)  # constant
    sb = np.sqrt(v[:, _col(ds, "gps.clock_bias")])
    i = np.searchsorted(t, 1800.0)
    assert abs((sb[-1] - sb[i]) / (t[-1] - t[i]) / 3e5 - 1) < 1e-3  # "a line with slope equal to the clock drift"
    atm, code = v[:, _col(ds, "gps.ch1.atm")], v[:, _col(ds, "gps.ch1.code")]
    assert atm[0] == pytest.approx(0.25) and code[0] == pytest.approx(1.0)  # switched P0
    assert atm[t == 500.0][0] == pytest.approx(1 - 0.75 * np.exp(-2), rel=1e-9)  # 0.8985 at tau
    assert abs(atm[-1] - 1.0) < 1e-6 and abs(code[1] - 0.25) < 2e-9  # final before the 10-s sample
    for k in range(1, 5):
        for s in ("atm", "code", "sat_x", "sat_y", "sat_z"):
            np.testing.assert_array_equal(v[:, _col(ds, f"gps.ch{k}.{s}")], v[:, _col(ds, f"gps.ch1.{s}")])
    np.testing.assert_allclose(v[:, _col(ds, "gps.ch3.sat_y")], 25.0, rtol=1e-12)


# ----- §4.4.3, Figures 4.2-4.7 --------------------------------------------------------------------
@pytest.fixture(scope="module")
def run443():
    sc = navsofe.load_scenario("seed-4.4.3-static")
    assert sc.run.mode == "montecarlo" and sc.run.runs == 1 and sc.filter.linearization == "estimate"
    gps = sc.truth.dynamics.parts[1]
    assert gps.frozen_satellites and gps.reset_times() == []
    return navsofe.run(sc, progress=False), navsofe.run(sc, mode="covariance", progress=False)


def test_443_residuals_no_discards_and_the_4_ft_grid(run443):
    mc, _ = run443
    ty = mc["update_type"].values.astype(str)
    assert {k: int((ty == k).sum()) for k in ("pseudorange", "delta_range", "baro")} == {
        "pseudorange": 720, "delta_range": 720, "baro": 1140}
    assert int(mc["rejected"].values.sum()) == 0  # "no measurements were discarded"
    r, s, comp = _scalars(mc, "pseudorange", 490.0)
    assert abs(np.mean(r / s)) < 0.05 and np.abs(r / s).max() < 4.0  # zero mean, a reasonable multiple
    assert np.sqrt(np.mean(r**2)) / FT == pytest.approx(32.5, abs=0.2)
    rall, _, call = _scalars(mc, "pseudorange")
    for c in ("ch1", "ch2", "ch3", "ch4"):
        assert _multiple_of(rall[call == c] / FT, 4.0)  # "all residuals are multiples of four"
        assert not _multiple_of(rall[call == c] / FT, 8.0)
    r, s, comp = _scalars(mc, "delta_range", 490.0)
    means = np.array([np.mean(r[comp == c] / s[comp == c]) for c in ("ch1", "ch2", "ch3", "ch4")])
    assert np.abs(r / s).max() < 10.0 and np.abs(means).max() == pytest.approx(0.16, abs=0.01)


def test_443_position_velocity_and_channel_states(run443):
    mc, cov = run443
    nav = mc["time"].values > 480.0
    lon = mc["mean_lon_error"].values[nav]
    assert np.abs(lon).max() < 60.0 and np.abs(lon).max() == pytest.approx(21.6, abs=0.2)  # "within 60 feet"
    alt = mc["mean_alt_error"].values[nav]
    assert np.abs(alt).max() < 0.03 and abs(np.corrcoef(alt[:-1], alt[1:])[0, 1]) < 0.1  # oscillates rapidly
    bias = {v: mc[f"mean_{v}"].values[nav].mean() / mc[f"sigma_filter_{v}"].values[nav].mean()
            for v in ("vel_east_error", "vel_north_error", "vel_up_error")}
    assert bias["vel_north_error"] == pytest.approx(-0.74, abs=0.02) and abs(bias["vel_up_error"]) < 0.1
    # the latitude: no ten-minute settling (the disagreement): the filter sigma is steady 3.8 min in
    s, tc = cov["sigma_filter_lat_error"].values, cov["time"].values
    settled = tc[np.nonzero(np.abs(s - s[-1]) > 0.1 * s[-1])[0][-1] + 1]
    assert settled == pytest.approx(710.0, abs=10.0) and s[tc == 480.0][0] < 0.5 * s[-1]
    # the code loop stays at its prior, the satellite errors at their initial draws, the clock drops
    code = [mc["sigma_filter"].values[-1, _col(mc, f"gps.ch{k}.code")] / FT for k in range(1, 5)]
    np.testing.assert_allclose(code, 0.49994, atol=1e-5)
    for k in range(1, 5):
        for a in "xyz":
            e = mc["error_mean"].values[nav, _col(mc, f"gps.ch{k}.sat_{a}")] / FT
            assert e.std() < 1.1
    e = mc["error_mean"].values[:, _col(mc, "gps.ch3.sat_z")] / FT
    assert e[mc["time"].values == 480.0][0] == pytest.approx(8.05, abs=0.01) and e[-1] == pytest.approx(8.03, abs=0.02)
    cb = np.abs(mc["error_mean"].values[:, _col(mc, "gps.clock_bias")]) / FT
    t = mc["time"].values
    assert cb[t == 480.0][0] > 1e8 and cb[t >= 490.0].max() < 20.0


def test_443_quantisation_effect_on_the_residuals():
    """Same noise and gains (nominal filter): a 4-ft grid changes each residual by two
    independent roundings (sqrt(q^2/6) = 1.63 ft rms) and nothing else measurable; single
    precision of the whole pseudorange in ft (steps 16-64 ft here) enlarges them by ~18 %."""
    out = {}
    for q in (None, 4 * FT, "float32"):
        sc = navsofe.load_scenario("seed-4.4.3-static")
        sc.filter.linearization = "nominal"
        sc.truth.measurement("pseudorange").quantization = q
        out[q] = navsofe.run(sc, progress=False)
    r0 = _scalars(out[None], "pseudorange", 490.0)[0] / FT
    r4 = _scalars(out[4 * FT], "pseudorange", 490.0)[0] / FT
    r32 = _scalars(out["float32"], "pseudorange", 490.0)[0] / FT
    d = r4 - r0
    assert np.sqrt(np.mean(d**2)) == pytest.approx(np.sqrt(16 / 6), rel=0.1)
    assert abs(np.sqrt(np.mean(r4**2)) / np.sqrt(np.mean(r0**2)) - 1) < 0.005
    assert np.abs(out[4 * FT]["mean_lat_error"].values - out[None]["mean_lat_error"].values).max() < 1.0
    rall = _scalars(out["float32"], "pseudorange")[0] / FT
    assert _multiple_of(rall, 16.0) and np.mean(rall == 0.0) > 0.3
    assert np.sqrt(np.mean(r32**2)) / np.sqrt(np.mean(r0**2)) == pytest.approx(1.18, abs=0.03)


# ----- §5.2, simulated with selective availability ------------------------------------------------
@pytest.fixture(scope="module")
def cov52():
    return {n: navsofe.run(f"seed-5.2-{n}", mode="covariance", progress=False)
            for n in ("first-attempt", "biasdrift", "atm100", "atm50")}


def test_52_positions_ramp_and_the_best_tuning_is_worse_against_sa(cov52):
    t = cov52["atm50"]["time"].values
    lat = {n: ds["sigma_lat_error"].values for n, ds in cov52.items()}
    for n in ("biasdrift", "atm100", "atm50"):
        assert lat[n][t == 480.0][0] == pytest.approx(4.1, abs=0.1)
        assert lat[n][-1] > 5 * lat[n][t == 480.0][0]  # "the position errors tend to ramp away"
        assert lat[n][-1] > 2 * cov52[n]["sigma_filter_lat_error"].values[-1]  # the filter does not know
    assert lat["atm100"][-1] == pytest.approx(43.1, abs=0.3)
    assert lat["atm50"][-1] == pytest.approx(61.3, abs=0.3)  # faster, not slower: the disagreement
    pr = {n: np.median(ds["residual_sigma_true"].values[ds["update_type"].values.astype(str) == "pseudorange"]) / FT
          for n, ds in cov52.items()}
    assert pr["first-attempt"] == pytest.approx(69, abs=1) and pr["biasdrift"] == pytest.approx(52, abs=1)
    assert abs(pr["atm100"] - pr["biasdrift"]) < 1.0


def test_52_single_runs_residuals_of_sa_and_no_rejections():
    mc = navsofe.run("seed-5.2-atm50", progress=False)
    r, _s, _c = _scalars(mc, "pseudorange", 500.0)
    assert int(mc["rejected"].values.sum()) == 0
    assert 80.0 < np.abs(r).max() / FT < 250.0  # "residuals with magnitudes around two hundred feet"
    sc = navsofe.load_scenario("seed-5.2-first-attempt")
    sc.t_end = 480.0 + 300.0  # the first 5 min of the 20: enough to see that nothing is rejected
    mc = navsofe.run(sc, progress=False)
    assert int(mc["rejected"].values.sum()) == 0  # the thesis's rejections are not SA's
