"""Issue 13, items 2-4: a restart file's P is checked like P0; every number in scenario, profile
and processing files is finite and in range; residual-monitoring thresholds are validated.

Each failure is one line naming the file and the key, raised as a UserError (exit 2)."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest
import xarray as xr

import navsofe
from navsofe.errors import ScenarioError, UserError
from navsofe.scenarios.loader import load_scenario

LTI = textwrap.dedent("""
    [time]
    duration = "20 s"
    output_interval = "5 s"
    [truth]
    model = "lti"
    [truth.options]
    states = [{name = "a", unit = "m", sigma0 = "1 m", kind = "random_walk", q = "0.01 m^2/s"},
              {name = "b", unit = "m", sigma0 = "2 m"}]
    [[measurements]]
    name = "za"
    type = "state"
    period = "1 s"
    states = "a"
    R = "0.25 m^2"
    threshold = 5.0
    [run]
    save_restart = true
""")

DEMO = textwrap.dedent("""
    [time]
    duration = "20 s"
    [truth]
    model = "demo_vehicle"
    [truth.options]
    q_accel = "1e-3 m^2/s^3"
    [[measurements]]
    name = "range"
    type = "beacon_range"
    period = "1 s"
    beacons = [["1000 m", "0 m"], ["0 m", "1000 m"], ["-900 m", "-300 m"]]
    R = "4 m^2"
""")


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _one_line_error(path, key, expect):
    with pytest.raises(UserError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert str(path) in msg and key in msg and expect in msg, msg
    assert "\n" not in msg
    return msg


# ---- item 2: a restart file's P is checked like P0 -------------------------------------------
@pytest.mark.parametrize("damage, expect", [
    ("nan", "not finite"),
    ("asymmetric", "not symmetric"),
    ("indefinite", "not positive semi-definite"),
])
def test_item2_restart_p_checked_like_p0(tmp_path, damage, expect):
    src = _write(tmp_path, LTI, "first.toml")
    navsofe.run(src, out=tmp_path / "first.nc", progress=False)
    with xr.open_dataset(tmp_path / "first.nc") as ds:
        ds = ds.load()
    P = ds["restart_p_filter"].values.copy()
    if damage == "nan":
        P[1, 1] = np.nan
    elif damage == "asymmetric":
        P[0, 1] += 0.5
    else:
        P[0, 1] = P[1, 0] = 10.0 * np.sqrt(P[0, 0] * P[1, 1])
    ds["restart_p_filter"].values[:] = P
    ds.to_netcdf(tmp_path / "bad.nc")
    nxt = _write(tmp_path, LTI.replace("[run]", '[initial]\nrestart = "bad.nc"\n[run]'), "next.toml")
    _one_line_error(nxt, "restart_p_filter", expect)
    ok = _write(tmp_path, LTI.replace("[run]", '[initial]\nrestart = "first.nc"\n[run]'), "ok.toml")
    assert load_scenario(ok).initial is not None


# ---- item 3: every number finite and in range -------------------------------------------------
@pytest.mark.parametrize("change, key", [
    (('R = "4 m^2"', "R = nan"), "measurements[0].R"),             # model option, bare NaN
    (('R = "4 m^2"', "R = inf"), "measurements[0].R"),             # ... bare inf
    (('q_accel = "1e-3 m^2/s^3"', 'q_accel = "1e400 m^2/s^3"'), "q_accel"),  # overflows in to_si
    (('duration = "20 s"', 'duration = "20 s"\nstep = nan'), "time.step"),
    (('R = "4 m^2"', 'R = "4 m^2"\nstart = -inf'), "measurements[0].start"),
    (('beacons = [["1000 m"', 'beacons = [[nan'), "measurements[0].beacons[0][0]"),
])
def test_item3_non_finite_numbers_refused_naming_the_key(tmp_path, change, key):
    _one_line_error(_write(tmp_path, DEMO.replace(*change)), key, "finite")


def test_item3_out_of_range_numbers(tmp_path):
    huge = DEMO.replace('R = "4 m^2"', 'R = "4 m^2"\nperiod_count = 1' + "0" * 30)
    _one_line_error(_write(tmp_path, huge), "measurements[0].period_count", "out of range")
    long = DEMO.replace('duration = "20 s"', 'duration = "1e300 s"')
    _one_line_error(_write(tmp_path, long, "long.toml"), "[time]", "steps")
    big_p0 = LTI.replace('sigma0 = "2 m"', 'sigma0 = "1e200 m"')  # finite, but its square is not
    _one_line_error(_write(tmp_path, big_p0, "p0.toml"), "P0", "not finite")
    lat = textwrap.dedent("""
        [time]
        duration = "10 s"
        [truth]
        model = "ln93"
        [truth.options]
        latitude_deg = "nan"
    """)
    _one_line_error(_write(tmp_path, lat, "lat.toml"), "latitude_deg", "finite")
    _one_line_error(_write(tmp_path, lat.replace('"nan"', "95.0"), "lat2.toml"), "latitude_deg", "between")


def test_item3_profile_and_processing_files_checked(tmp_path):
    from navsofe.scenarios.processing import load_config
    from navsofe.trajectory.profile import load_profile

    prof = tmp_path / "p.toml"
    prof.write_text("[start]\nlat = nan\n")
    with pytest.raises(UserError, match=r"p\.toml: start: key .lat.: expected a finite number"):
        load_profile(prof)
    proc = tmp_path / "c.toml"
    proc.write_text("[gnss]\nsigma_scale = [1.0, inf]\n")
    with pytest.raises(UserError, match=r"c\.toml: \[gnss\] sigma_scale\[1\]: expected a finite number"):
        load_config(proc)


def test_item3_cli_exit_2_one_line(tmp_path):
    p = _write(tmp_path, DEMO.replace('R = "4 m^2"', "R = nan"))
    r = subprocess.run([sys.executable, "-m", "navsofe.cli.main", "run", str(p), "--mode", "montecarlo",
                        "--runs", "2"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "measurements[0].R" in r.stderr


# ---- item 4: threshold validated --------------------------------------------------------------
@pytest.mark.parametrize("value", ["nan", "-1", "0", '"five"', "true"])
def test_item4_measurement_threshold_validated(tmp_path, value):
    p = _write(tmp_path, LTI.replace("threshold = 5.0", f"threshold = {value}"))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert "measurements[0]" in msg and "threshold" in msg and "\n" not in msg, msg


@pytest.mark.parametrize("value", ["-1", "0", '"five"', "nan"])
def test_item4_filter_threshold_table_validated(tmp_path, value):
    p = _write(tmp_path, LTI.replace("[run]", f"[filter.threshold]\nza = {value}\n[run]"))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    assert "filter.threshold.za" in str(exc.value), str(exc.value)


def test_item4_valid_threshold_still_monitors(tmp_path):
    sc = load_scenario(_write(tmp_path, LTI.replace("threshold = 5.0", "threshold = 3")))
    assert sc.truth.measurement("za").threshold == 3.0
