"""navsofe.budget on the 115-state GPS/INS model (shortened), its groups, names and CLI.

The scenario is gps-ins-static with a 100 s alignment, baro every 10 s and the navigation
stage up to 880 s, so that PRN 24's channel reset at 862 s is inside the run.
"""

import re
import subprocess
import sys

import numpy as np
import pytest

import navsofe
from navsofe.cli.main import main
from navsofe.errors import ScenarioError
from navsofe.scenarios.loader import resolve_scenario_path

GROUPS = """
[budget.groups]
"gps.ranging" = ["gps.ch*.atm", "gps.ch*.code"]
"ins.gyro" = ["ins.b_*"]
"""


def short_toml(tmp_path, extra: str = "") -> str:
    text = resolve_scenario_path("gps-ins-static").read_text()
    text = text.replace('duration = "480 s"', 'duration = "100 s"').replace('duration = "30 min"', 'duration = "780 s"')
    text = text.replace('start = "490 s"', 'start = "110 s"')
    text = re.sub(r'(name = "baro"\ntype = "baro"[^\n]*\nperiod = )"2 s"', r'\1"10 s"', text)
    assert 'period = "10 s"\nR = "1e-4 ft^2"' in text
    path = tmp_path / "short.toml"
    path.write_text(text + extra)
    return str(path)


@pytest.fixture(scope="module")
def short_budget(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("budget")
    path = short_toml(tmp)
    return navsofe.budget(path, out=tmp / "b.nc"), navsofe.run(path, mode="covariance"), tmp


def test_default_groups_and_names(short_budget):
    ds, _, _ = short_budget
    src = [str(s) for s in ds["source"].values]
    for label in ("initial:ins.navigation", "initial:ins.gyro_drift", "initial:ins.accel_bias",
                  "initial:gps.clock", "initial:gps.atmosphere", "initial:gps.satellite_position",
                  "process:ins.gyro_noise", "process:ins.gyro_drift", "process:gps.atmosphere",
                  "process:gps.code_loop", "measurement:pseudorange", "measurement:delta_range",
                  "measurement:baro", "measurement:vel_x"):
        assert label in src, label
    assert ds["budget_lat_error"].dims == ("time", "source")
    assert ds["budget_lat_error"].attrs["units"] == "ft^2"
    assert ds["budget_vel_east_error"].attrs["units"] == "(ft/s)^2"
    assert ds["sigma_lat_error"].attrs["units"] == "ft"
    assert "budget_gps.clock_bias" in ds and "sigma_filter_ins.dV_x" in ds
    assert ds.attrs["mode"] == "budget"


def test_sum_over_sources_is_sigma_squared_everywhere(short_budget):
    """Every budget_<name>: the sum over sources equals sigma_<name>^2 to 1e-9 at every time,
    and sigma_<name> equals navsofe run's true sigma (the compiled U-D path) to 1e-9."""
    ds, nom, _ = short_budget
    names = [k[len("budget_"):] for k in ds.data_vars if k.startswith("budget_")]
    assert len(names) == 115 + 10
    for name in names:
        total = ds[f"budget_{name}"].sum("source").values
        s2 = ds[f"sigma_{name}"].values ** 2
        np.testing.assert_allclose(total, s2, rtol=1e-9, atol=1e-300, err_msg=name)
    np.testing.assert_allclose(ds["sigma_true"].values, nom["sigma_true"].values, rtol=1e-9)
    for d in ("lat_error", "alt_error", "azimuth_error"):
        np.testing.assert_allclose(ds[f"sigma_{d}"].values, nom[f"sigma_{d}"].values, rtol=1e-9)


def test_groups_table_regroups(tmp_path, short_budget):
    ds, _, _ = short_budget
    path = short_toml(tmp_path, GROUPS)
    sc = navsofe.load_scenario(path)
    from navsofe.analysis.budget import budget_sources

    labels = [s.label for s in budget_sources(sc, sc.problem())]
    assert "process:gps.ranging" in labels and "initial:gps.ranging" in labels
    assert "process:gps.atmosphere" not in labels and "initial:ins.gyro" in labels
    assert "initial:ins.gyro_drift" not in labels
    bad = tmp_path / "bad.toml"
    bad.write_text('[budget.groups]\n"x" = ["gps.nothing*"]\n')
    with pytest.raises(ScenarioError, match="no truth state matches 'gps.nothing"):
        budget_sources(sc, sc.problem(), bad)


def test_cli_budget_info_and_plots(tmp_path, short_budget, capsys):
    ds, _, tmp = short_budget
    assert main(["info", str(tmp / "b.nc"), "--at", "300"]) == 0
    text = capsys.readouterr().out
    assert "lat_error at t = 880 s" in text and "lat_error at t = 300 s" in text
    assert "measurement:pseudorange" in text and "share" in text
    from navsofe.plotting.budget import bar_figure, plot_budget, sandpile_figure

    fig = sandpile_figure(ds, "lat_error")
    assert fig.axes and bar_figure(ds, "lat_error", 300.0).axes
    files = plot_budget(ds, tmp_path / "p", names=["lat_error"])
    assert sorted(f.name for f in files) == ["budget_bars_lat_error.png", "budget_sandpile_lat_error.png"]


@pytest.mark.parametrize("args", [["budget", "nope"], ["budget", "demo", "--groups", "missing.toml"]])
def test_budget_user_errors_exit_2(args, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("navsofe: error: ") and err.count("\n") == 1


def test_info_at_outside_the_run_is_a_user_error(short_budget):
    from navsofe.cli.budget_info import print_budget
    from navsofe.errors import UserError

    with pytest.raises(UserError, match="--at 1e\\+09: outside the file's times 0 .. 880 s"):
        print_budget(short_budget[0], [1e9])


def test_budget_cli_exits_2_in_a_subprocess(tmp_path):
    r = subprocess.run([sys.executable, "-m", "navsofe.cli.main", "budget", "nope"], capture_output=True, text=True,
                       cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
