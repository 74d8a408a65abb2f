"""``navsofe sweep`` on the command line: the file, the plots, and bad keys (exit 2, one line)."""

import subprocess
import sys

import pytest

from navsofe.cli.main import main
from navsofe.io.results import read_results


def test_sweep_writes_the_file_and_the_plots(tmp_path, capsys):
    out = tmp_path / "s.nc"
    assert main(["sweep", "demo", "--set", "measurements[range].R=1,16 m^2", "--set", "filter.update=ud,joseph",
                 "--workers", "2", "--out", str(out), "--plots", str(tmp_path / "p"), "--outputs",
                 "veh.pos_east,horizontal_error_east", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "4 points: measurements_range_R=2, filter_update=2" in text
    ds = read_results(out)
    assert ds["sigma_true"].dims[:2] == ("measurements_range_R", "filter_update")
    assert list(ds["filter_update"].values) == ["ud", "joseph"]
    assert sorted(p.name for p in (tmp_path / "p").glob("*.png")) == ["sweep_filter_update.png",
                                                                       "sweep_measurements_range_R.png"]
    assert main(["info", str(out)]) == 0  # the swept keys and a table of the points
    text = capsys.readouterr().out
    assert "measurements[range].R  1 m^2, 16 m^2  (dimension measurements_range_R [m^2])" in text
    assert len([ln for ln in text.splitlines() if ln.strip().startswith(("1 ", "16 "))]) == 4
    assert main(["plot", str(out), "--out", str(tmp_path / "q")]) == 0
    assert len(list((tmp_path / "q").glob("sweep_*.png"))) == 2


@pytest.mark.parametrize("args, words", [
    (["--set", "measurements[range].R=1,-1 m^2"], "measurements[range].R=-1 m^2"),
    (["--set", "truth.options.q_acel=1,2"], "q_acel"),
    (["--set", "measurements[beacons].R=1,2"], "measurements[beacons].R: no single entry named 'beacons'"),
    (["--set", "measurements[range].R"], "expected KEY=V1,V2"),
    (["--set", "measurements[range].R=1 m^2,2 s"], "different dimensions"),
])
def test_bad_keys_and_values_exit_2_naming_the_key(args, words, tmp_path, capsys):
    assert main(["sweep", "demo", *args, "--workers", "1", "--out", str(tmp_path / "x.nc")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], lines
    assert not list(tmp_path.glob("x.nc.partial/point_*"))


def test_bad_key_from_the_shell_is_one_line_and_status_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "navsofe.cli.main", "sweep", "demo", "--set", "time.step.x=1,2",
                        "--out", str(tmp_path / "x.nc")], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == "navsofe: error: time.step.x: time.step is not a table"
