"""``navsofe profile`` and the trajectory plots."""

from __future__ import annotations

import numpy as np
import pytest

from navsofe.cli.main import main
from navsofe.io.trajectory import read_trajectory, read_trajectory_csv
from navsofe.plotting.trajectory import plot_trajectory

PROFILE = """
[initial]
lat = 45.0
lon = 0.0
alt = 200.0
[[segment]]
type = "hold"
duration = 5
[[segment]]
type = "takeoff"
to_height = 200
[[segment]]
type = "turn"
bank = 30
heading_change = 90
[[segment]]
type = "land"
"""


def test_cli_profile_writes_netcdf_and_csv(tmp_path, capsys):
    prof = tmp_path / "p.toml"
    prof.write_text(PROFILE)
    out = tmp_path / "t.nc"
    rc = main(["profile", str(prof), "--out", str(out), "--rate", "2", "--imu-rate", "20",
               "--csv", str(tmp_path / "t.csv")])
    assert rc == 0
    assert "wrote" in capsys.readouterr().out
    ds = read_trajectory(out)
    assert ds.attrs["rate_hz"] == 2.0 and ds.attrs["imu_rate_hz"] == 20.0
    back = read_trajectory_csv(tmp_path / "t.csv")
    np.testing.assert_array_equal(back["lat"].values, ds["lat"].values)
    assert (tmp_path / "t_imu.csv").exists()


@pytest.mark.parametrize(
    ("args", "fragment"),
    [(["no-such-profile"], "no such profile"),
     (["fighter-45n", "--rate", "3"], "integer multiple"),
     (["fighter-45n", "--rate", "-1"], "must be positive")],
)
def test_cli_profile_errors_are_one_line(tmp_path, capsys, args, fragment):
    rc = main(["profile", *args, "--out", str(tmp_path / "x.nc")])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("navsofe: error:") and fragment in err and err.count("\n") == 1


def test_bad_profile_through_cli(tmp_path, capsys):
    prof = tmp_path / "bad.toml"
    prof.write_text(PROFILE.replace("bank = 30", "bank = 30\nwingspan = 9"))
    assert main(["profile", str(prof), "--out", str(tmp_path / "x.nc")]) == 2
    err = capsys.readouterr().err
    assert "segment 3 (turn)" in err and "unknown key 'wingspan'" in err and str(prof) in err


def test_plot_trajectory(tmp_path):
    import tomllib

    from navsofe.trajectory.generator import generate_plan
    from navsofe.trajectory.profile import plan_profile

    ds = generate_plan(plan_profile(tomllib.loads(PROFILE)), rate=1.0, imu_rate=10.0)
    files = plot_trajectory(ds, tmp_path / "plots")
    assert [f.name for f in files] == ["track.png", "altitude.png", "speed.png", "attitude.png"]
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 20000


def test_public_entry_points():
    import navsofe
    import navsofe.trajectory as tr
    from navsofe.trajectory.generator import generate_profile

    assert navsofe.generate_profile is generate_profile
    assert tr.static_trajectory.__name__ == "static_trajectory"
    assert tr.mechanize_trajectory.__name__ == "mechanize_trajectory"
