"""Scenario validation: every mistake gives a one-line error naming the file and the key."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import navsofe
from navsofe.errors import ScenarioError
from navsofe.scenarios.loader import list_scenarios, load_scenario

GOOD = textwrap.dedent("""
    [scenario]
    name = "t"
    [time]
    duration = "60 s"
    [truth]
    model = "demo_vehicle"
    [truth.options]
    sigma0 = ["10 m", "10 m", "0.5 m/s", "0.5 m/s", "30 m", "1 m/s"]
    [[measurements]]
    name = "range"
    type = "beacon_range"
    period = "1 s"
    beacons = [["1000 m", "0 m"], ["0 m", "1000 m"], ["-900 m", "-300 m"]]
    R = "4 m^2"
""")


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_file_loads_and_runs(tmp_path):
    sc = load_scenario(write(tmp_path, GOOD))
    ds = navsofe.run(sc, progress=False)
    assert ds.sizes["state"] == 6


@pytest.mark.parametrize(
    "change, key, expect",
    [
        (("[time]", "[time]\nbogus = 1"), "time", "unknown key"),
        (('duration = "60 s"', 'duration = "60 m"'), "time.duration", "wrong unit"),
        (('R = "4 m^2"', 'R = "-4 m^2"'), "measurements[0]", "positive variance"),
        (('R = "4 m^2"', 'R = "4 furlongs"'), "measurements[0]", "unknown unit"),
        (('model = "demo_vehicle"', 'model = "nope"'), "truth.model", "unknown model"),
        (('type = "beacon_range"', 'type = "nope"'), "measurements[0].type", "unknown measurement type"),
        (('"10 m", "10 m"', '"-10 m", "10 m"'), "truth.options", "positive standard deviation"),
        (("[scenario]", "[scenarioo]"), "", "unknown table"),
        (('period = "1 s"', 'period = "0 s"'), "measurements[0].period", "positive period"),
        (('duration = "60 s"', 'duration = "1e400 s"'), "time.duration", "expected a finite number"),
        (('period = "1 s"', 'period = nan'), "measurements[0].period", "expected a finite number"),
        # model and measurement options go through the one configuration reader (navsofe.config)
        (("[truth.options]", '[truth.options]\nq_accel = "1 m"'), "[truth.options]: option 'q_accel'", "wrong unit"),
        (("[truth.options]", '[truth.options]\ncolour = 1'), "[truth.options]", "unknown option 'colour'"),
        (("[truth.options]", '[truth.options]\nprefix = 3'), "[truth.options]: option 'prefix'", "expected a string"),
        (('R = "4 m^2"', 'R = "4 m"'), "[measurements[0]]: option 'R'", "wrong unit"),
    ],
)
def test_bad_values_name_file_and_key(tmp_path, change, key, expect):
    p = write(tmp_path, GOOD.replace(*change))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert str(p) in msg
    assert key in msg
    assert expect in msg
    assert "\n" not in msg


def test_non_positive_definite_p0(tmp_path):
    text = textwrap.dedent("""
        [time]
        duration = "10 s"
        [truth]
        model = "lti"
        [truth.options]
        states = [{name = "a", unit = "m", sigma0 = "1 m"}]
        [filter]
        states = ["a"]
        [filter.sigma0]
        a = "-2 m"
    """)
    with pytest.raises(ScenarioError, match=r"filter.sigma0.a.*non-negative"):
        load_scenario(write(tmp_path, text))


def test_invalid_toml_reports_line(tmp_path):
    p = write(tmp_path, "[time]\nduration = \n")
    with pytest.raises(ScenarioError, match=r"line 2"):
        load_scenario(p)


def test_unknown_scenario_name():
    with pytest.raises(ScenarioError, match="not a shipped scenario"):
        load_scenario("no-such-scenario")


def test_shipped_scenarios_all_load():
    names = [n for n, _ in list_scenarios()]
    assert "demo" in names
    for n, desc in list_scenarios():
        assert desc, f"{n} has no description"


def test_a_broken_shipped_scenario_is_an_error_not_a_hidden_line(tmp_path, monkeypatch):
    from navsofe.scenarios import catalog

    monkeypatch.setattr(catalog, "library_dir", lambda: tmp_path)
    (tmp_path / "good.toml").write_text('[scenario]\ndescription = "first line\\nsecond"\n')
    assert list_scenarios() == [("good", "first line")]
    (tmp_path / "nodesc.toml").write_text('[scenario]\ndescription = 3\n')
    with pytest.raises(ScenarioError, match=r"nodesc.toml \[scenario.description\]: expected a string"):
        list_scenarios()
    (tmp_path / "nodesc.toml").write_text("[scenario\n")
    with pytest.raises(ScenarioError, match=r"nodesc.toml: invalid TOML"):
        list_scenarios()


def test_cli_exit_status_2_and_one_line(tmp_path):
    p = write(tmp_path, GOOD.replace('R = "4 m^2"', 'R = "-4 m^2"'))
    r = subprocess.run([sys.executable, "-m", "navsofe.cli.main", "run", str(p), "--out", str(tmp_path / "x.nc")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("navsofe: error:") and str(p) in lines[0]
    assert "Traceback" not in r.stderr


def test_modified_scenario_in_code(tmp_path):
    sc = load_scenario(write(tmp_path, GOOD))
    base = navsofe.run(sc, progress=False)
    sc.truth.measurement("range")._R = 100.0
    worse = navsofe.run(sc, progress=False)
    assert np.all(worse["sigma_filter"].values[-1, :2] > base["sigma_filter"].values[-1, :2])


def test_stage_boundary_update_belongs_to_the_stage_that_ends(tmp_path):
    text = GOOD.replace('[time]\nduration = "60 s"', "[time]") + textwrap.dedent("""
        [[stages]]
        name = "a"
        duration = "30 s"
        measurements = ["range"]
        [[stages]]
        name = "b"
        duration = "30 s"
        measurements = []
    """)
    sc = load_scenario(write(tmp_path, text))
    times = sc.truth.measurement("range").schedule.times_in(0.0, 60.0)
    assert times.max() == 30.0 and times.min() == 1.0


def test_time_rule_reaches_the_problem_and_a_bad_one_is_one_line(tmp_path):
    text = GOOD.replace('duration = "60 s"', 'duration = "60 s"\n    rule = "magnus4"')
    sc = load_scenario(write(tmp_path, text))
    assert sc.problem().time_rule == "magnus4"
    # the demo model is time-invariant: every rule is its exact exponential
    a = navsofe.run(sc, progress=False)
    b = navsofe.run(load_scenario(write(tmp_path, GOOD, "g.toml")), progress=False)
    np.testing.assert_allclose(a["sigma_true"].values, b["sigma_true"].values, rtol=1e-10)
    with pytest.raises(ScenarioError, match=r"time.rule.*magnus4.*trapezoid"):
        load_scenario(write(tmp_path, text.replace('"magnus4"', '"trapezoid"'), "bad.toml"))
