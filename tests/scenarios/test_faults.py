"""Faults injected in the truth from the scenario file ([[faults]]), issue 13: the seed's §5.2.1
check (a 1e6 ft pseudorange bias on one channel rejected by the 10-sigma monitor, the filter
staying consistent), a 100-sigma single outlier rejected, a slow ramp caught later with its
detection time reported, a state jump; in Monte Carlo and in covariance mode (fault response)."""

import json
import textwrap

import numpy as np
import pytest
from scipy import stats

import navsofe
from navsofe.errors import ScenarioError
from navsofe.scenarios.loader import library_dir, load_scenario

DEMO = (library_dir() / "demo.toml").read_text().replace('duration = "300 s"', 'duration = "120 s"')


def _with(tmp_path, base, faults, name="f.toml"):
    p = tmp_path / name
    p.write_text(base + "\n" + textwrap.dedent(faults))
    return p


def _detections(ds):
    return json.loads(ds.attrs["fault_detection_time_s"])


def test_seed_5_2_1_pseudorange_bias_rejected_by_10_sigma_monitor_filter_consistent(tmp_path):
    base = (library_dir() / "gps-ins-static.toml").read_text().replace('duration = "30 min"', 'duration = "4 min"')
    p = _with(tmp_path, base, """
        [[faults]]
        kind = "step"
        measurement = "pseudorange"
        component = "ch1"
        time = "600 s"
        size = "1e6 ft"
    """)
    assert load_scenario(p).truth.measurement("pseudorange").threshold == 10.0
    runs = 4
    mc = navsofe.run(p, mode="montecarlo", runs=runs, batch=runs, workers=1, seed=3, progress=False)
    ut, uc, tt = (mc[v].values for v in ("update_type", "update_component", "update_time"))
    rej = mc["rejected"].values
    ch1 = (ut == "pseudorange") & (uc == "ch1")
    assert np.all(rej[ch1 & (tt >= 600)] == runs) and np.any(ch1 & (tt >= 600))
    assert rej[(ut == "pseudorange") & ~(ch1 & (tt >= 600))].sum() == 0  # no other update is lost
    assert _detections(mc) == [600.0]
    # consistent: after the fault the mean NEES stays inside the 99.9% chi2 band whose number of
    # degrees of freedom is the NEES level of the GPS phase before the fault (NEES counts the
    # covariance's numerical rank, not the 115 states)
    t, nees = mc["time"].values, mc["nees_mean"].values
    dof = round(float(nees[(t > 490) & (t <= 600)].mean()))
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], dof * runs) / runs
    after = nees[t > 600]
    assert np.all((after > lo) & (after < hi)), (after.min(), after.max(), lo, hi)
    ratio = mc["error_std"].values[t > 600] / np.where(mc["sigma_filter"].values[t > 600] > 0, 1, np.nan)
    assert np.all(np.isfinite(mc["error_std"].values)) and ratio.size


def test_100_sigma_single_outlier_rejected_in_monte_carlo_and_covariance_mode(tmp_path):
    sigma = 2.0  # R = 4 m^2
    p = _with(tmp_path, DEMO, f"""
        [[faults]]
        kind = "outlier"
        measurement = "range"
        component = "beacon2"
        time = "60 s"
        size = "{100 * sigma} m"
    """)
    runs = 20
    mc = navsofe.run(p, mode="montecarlo", runs=runs, batch=10, workers=1, seed=2, progress=False)
    ut, uc, tt = (mc[v].values for v in ("update_type", "update_component", "update_time"))
    bad = (uc == "beacon2") & np.isclose(tt, 60.0)
    assert bad.sum() == 1 and mc["rejected"].values[bad][0] == runs
    assert mc["rejected"].values[~bad].sum() <= 2  # 5-sigma gate: false alarms are rare
    assert _detections(mc) == [60.0]
    cov = navsofe.run(p, mode="covariance", progress=False)
    assert cov["fault_rejected"].values[bad][0] == 1 and cov["fault_rejected"].values[~bad].sum() == 0
    assert np.all(cov["fault_error_mean"].values == 0.0)  # rejected: the filter never saw it
    assert _detections(cov) == [60.0]


def test_slow_ramp_caught_later_with_detection_time_reported(tmp_path):
    rate = 2.5  # m/s on one beacon range (slower ramps are absorbed by the vehicle states: never caught)
    p = _with(tmp_path, DEMO, f"""
        [[faults]]
        kind = "ramp"
        measurement = "range"
        component = "beacon1"
        time = "30 s"
        rate = "{rate} m/s"
        [[faults]]
        kind = "step"
        measurement = "range"
        component = "beacon3"
        time = "30 s"
        size = "40 m"
    """)
    cov = navsofe.run(p, mode="covariance", progress=False)
    t_ramp, t_step = _detections(cov)
    assert t_step == 30.0
    assert t_ramp is not None and t_ramp > t_step
    # independent bound: the residual never exceeds the raw ramp (the filter absorbs part of
    # it), so it cannot pass k sigma_r before rate (t - t0) = k min(sigma_r)
    ut, uc = cov["update_type"].values, cov["update_component"].values
    b1 = (ut == "range") & (uc == "beacon1")
    k, sig_min = 5.0, float(cov["residual_sigma"].values[b1].min())
    assert t_ramp >= 30.0 + k * sig_min / rate
    res = cov["fault_residual_mean"].values[b1]
    t1 = cov["update_time"].values[b1]
    assert np.all(np.abs(res[t1 > 30.0]) <= rate * (t1[t1 > 30.0] - 30.0) + 1e-9)
    assert np.abs(cov["fault_error_mean"].values).max() > 0  # before it was caught it pulled the filter
    # Monte Carlo: caught at about the same time (noise moves it by a few epochs)
    mc = navsofe.run(p, mode="montecarlo", runs=10, batch=10, workers=1, seed=4, progress=False)
    mc_ramp, mc_step = _detections(mc)
    assert mc_step == 30.0 and mc_ramp is not None and abs(mc_ramp - t_ramp) <= 15.0


@pytest.mark.parametrize("size, recovers", [(6.0, True), (30.0, False)])
def test_state_jump_moves_the_truth(tmp_path, size, recovers):
    p = _with(tmp_path, DEMO, f"""
        [[faults]]
        kind = "state_jump"
        state = "veh.pos_east"
        time = "60 s"
        size = "{size} m"
    """)
    cov = navsofe.run(p, mode="covariance", progress=False)
    e = cov["fault_error_mean"].sel(state="veh.pos_east").values
    t = cov["time"].values
    assert np.all(e[t < 60] == 0) and 0.5 * size < e[np.searchsorted(t, 60.0)] <= size  # after the 60-s update
    rejected = cov["fault_rejected"].values.sum()
    if recovers:  # inside the 5-sigma gate: the ranges pull the estimate onto the jumped truth
        assert abs(e[-1]) < 0.1 * size and rejected == 0
    else:  # a 30 m jump fails the gate on every beacon: the monitor keeps out the very updates
        assert abs(e[-1]) > 0.5 * size and rejected > 0  # that would correct it (no recovery)


@pytest.mark.parametrize("fault, key", [
    ('kind = "drift"\nmeasurement = "range"\ntime = "10 s"\nsize = "1 m"', "faults[0].kind"),
    ('kind = "step"\nmeasurement = "nope"\ntime = "10 s"\nsize = "1 m"', "faults[0].measurement"),
    ('kind = "step"\nmeasurement = "range"\ntime = "999 s"\nsize = "1 m"', "faults[0].time"),
    ('kind = "step"\nmeasurement = "range"\ntime = "10 s"\nsize = "1 s"', "faults[0].size"),
    ('kind = "state_jump"\nstate = "veh.nope"\ntime = "10 s"\nsize = "1 m"', "faults[0].state"),
    ('kind = "step"\nmeasurement = "range"\ntime = "10 s"\nsize = nan', "faults[0].size"),
])
def test_bad_fault_tables_name_the_key(tmp_path, fault, key):
    p = _with(tmp_path, DEMO, "[[faults]]\n" + fault)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    assert key in str(exc.value) and "\n" not in str(exc.value), str(exc.value)
