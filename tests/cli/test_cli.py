"""The command line end to end: run, info, plot, scenarios."""

import subprocess
import sys

import pytest

from navsofe.cli.main import main


def test_run_info_plot_cycle(tmp_path, capsys):
    out = tmp_path / "demo.nc"
    assert main(["run", "demo", "--out", str(out), "--no-progress"]) == 0
    assert out.exists()
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "veh.pos_east" in text and "covariance" in text
    assert main(["plot", str(out), "--out", str(tmp_path / "plots")]) == 0
    pngs = list((tmp_path / "plots").glob("*.png"))
    assert len(pngs) >= 4


def test_montecarlo_cli_with_plots(tmp_path):
    out = tmp_path / "mc.nc"
    assert main(["run", "demo", "--mode", "montecarlo", "--runs", "20", "--batch", "10", "--workers", "1",
                 "--out", str(out), "--plots", str(tmp_path / "p"), "--no-progress"]) == 0
    assert (tmp_path / "p" / "residuals_range.png").exists()


def test_scenarios_lists_demo(capsys):
    assert main(["scenarios"]) == 0
    assert "demo" in capsys.readouterr().out


@pytest.mark.parametrize("args", [["info", "missing.nc"], ["run", "nope"], ["run", "demo", "--runs", "0"]])
def test_user_errors_exit_2(args, tmp_path):
    r = subprocess.run([sys.executable, "-m", "navsofe.cli.main", *args], capture_output=True, text=True,
                       cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert r.stderr.startswith("navsofe: error:")
