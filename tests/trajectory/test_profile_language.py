"""The profile language: parsing, planning, and one-line errors naming file, segment and key."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from navsofe.errors import ScenarioError
from navsofe.trajectory.generator import generate_plan, generate_profile
from navsofe.trajectory.profile import LIBRARY, load_profile, plan_profile

GOOD = """
name = "demo"
[initial]
lat = 45.0
lon = 2.0
alt = 100.0
heading = 0.0
[[segment]]
type = "hold"
duration = 10.0
[[segment]]
type = "takeoff"
[[segment]]
type = "climb"
to_alt = 2000.0
angle = 8.0
"""


def _write(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _bad(tmp_path, segment: str, initial: str = "lat = 45.0\nlon = 0.0\nalt = 100.0\n"):
    return _write(tmp_path, f"[initial]\n{initial}\n{segment}", "bad.toml")


def test_shipped_profiles_resolve_by_name():
    assert (LIBRARY / "fighter-45n.toml").exists()
    plan = load_profile("fighter-45n")
    assert plan.name == "fighter-45n"
    assert plan.duration == pytest.approx(7200.0, abs=1e-3)
    with pytest.raises(ScenarioError, match="no such profile"):
        load_profile("no-such-profile")


def test_good_profile_plans_and_generates(tmp_path):
    path = _write(tmp_path, GOOD)
    ds = generate_profile(path, rate=2.0, imu_rate=50.0)
    assert ds.attrs["profile"] == "demo"
    assert ds["time"].values[1] == 0.5 and len(ds["time_imu"]) == 25 * (len(ds["time"]) - 1)
    # the climb ends exactly level at the requested altitude
    assert float(ds["alt"][-1]) == pytest.approx(2000.0, abs=1e-6)
    assert abs(float(ds["pitch"][-1])) < 1e-12
    assert math.degrees(float(ds["lat"][0])) == pytest.approx(45.0)


def test_transitions_are_smooth(tmp_path):
    """Attitude rates and specific force are continuous: no jumps between samples at 100 Hz."""
    spec = {"initial": {"lat": 45.0, "lon": 0.0, "alt": 3000.0, "speed": 200.0},
            "segment": [{"type": "turn", "bank": 60.0, "heading_change": 90.0},
                        {"type": "accelerate", "to_speed": 250.0},
                        {"type": "roll"}, {"type": "pull-up", "angle": 20.0}]}
    plan = plan_profile(spec)
    a = generate_plan(plan, rate=100.0, imu_rate=100.0)
    b = generate_plan(plan, rate=200.0, imu_rate=200.0)
    for name in ("roll_rate", "pitch_rate", "yaw_rate", "f_b", "omega_ib_b"):
        # a continuous signal's largest sample-to-sample change halves with the step;
        # a jump would not shrink
        ja = np.max(np.abs(np.diff(a[name].values, axis=0)))
        jb = np.max(np.abs(np.diff(b[name].values, axis=0)))
        assert jb < 0.55 * ja, name
    # and the derivatives of the rates (angular acceleration) are bounded
    assert np.max(np.abs(np.diff(a["roll_rate"].values))) / 0.01 < np.radians(200.0)


@pytest.mark.parametrize(
    ("segment", "fragments"),
    [
        ('[[segment]]\ntype = "loop"\n', ["segment 1", "'type'", "unknown segment type 'loop'"]),
        ('[[segment]]\ntype = "hold"\nduration = 5\ncolour = "red"\n',
         ["segment 1 (hold)", "unknown key 'colour'"]),
        ('[[segment]]\ntype = "hold"\nduration = "long"\n',
         ["segment 1 (hold)", "key 'duration'", "expected a number"]),
        ('[[segment]]\ntype = "hold"\n', ["segment 1 (hold)", "key 'duration'", "missing"]),
        ('[[segment]]\ntype = "takeoff"\n[[segment]]\ntype = "turn"\nbank = 89.5\nheading_change = 90\n',
         ["segment 2 (turn)", "key 'bank'", "impossible turn"]),
        ('[[segment]]\ntype = "takeoff"\n[[segment]]\ntype = "turn"\nbank = 85\nheading_change = 90\n',
         ["segment 2 (turn)", "key 'bank'", "load factor"]),
        ('[[segment]]\ntype = "takeoff"\n[[segment]]\ntype = "turn"\nbank = 60\nduration = 1.0\n',
         ["segment 2 (turn)", "key 'duration'", "impossible turn"]),
        ('[[segment]]\ntype = "hold"\nduration = 5\n[[segment]]\ntype = "turn"\nbank = 30\nheading_change = 90\n',
         ["segment 2 (turn)", "key 'bank'", "impossible turn"]),
        ('[[segment]]\ntype = "takeoff"\n[[segment]]\ntype = "descend"\nto_alt = 50\nangle = 5\n',
         ["segment 2 (descend)", "key 'to_alt'", "below the ground"]),
        ('[[segment]]\ntype = "takeoff"\n[[segment]]\ntype = "pull-up"\nangle = -60\nhold = 60\npitch_rate = 3\n',
         ["segment 2 (pull-up)", "key 'angle'", "below the ground"]),
        ('[[segment]]\ntype = "takeoff"\n[[segment]]\ntype = "climb"\nto_alt = 900\nangle = 5\nrate = 3\n',
         ["segment 2 (climb)", "key 'rate'", "only one of"]),
        ('[[segment]]\ntype = "accelerate"\nto_speed = 50\n[[segment]]\ntype = "hold"\nduration = 3\n',
         ["segment 2 (hold)", "key 'duration'", "at rest"]),
    ],
)
def test_bad_profiles_name_file_segment_and_key(tmp_path, segment, fragments):
    path = _bad(tmp_path, segment)
    with pytest.raises(ScenarioError) as exc:
        load_profile(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert str(path) in msg
    for frag in fragments:
        assert frag in msg, (frag, msg)


def test_bad_initial_and_top_level(tmp_path):
    with pytest.raises(ScenarioError, match=r"\[initial\]: key 'alt': .*below the ground"):
        load_profile(_bad(tmp_path, '[[segment]]\ntype = "hold"\nduration = 1\n',
                          "lat = 45.0\nlon = 0.0\nalt = 10.0\nground_alt = 50.0\n"))
    with pytest.raises(ScenarioError, match=r"\[initial\]: key 'lat': missing"):
        load_profile(_bad(tmp_path, '[[segment]]\ntype = "hold"\nduration = 1\n', "lon = 0.0\n"))
    with pytest.raises(ScenarioError, match="unknown top-level key 'segments'"):
        load_profile(_write(tmp_path, "segments = 1\n[initial]\nlat = 1.0\nlon = 1.0\n"))
    with pytest.raises(ScenarioError, match="invalid TOML"):
        load_profile(_write(tmp_path, "[initial\n"))
    with pytest.raises(ScenarioError, match=r"\[defaults\]: unknown key 'speed_limit'"):
        load_profile(_write(tmp_path, GOOD.replace('name = "demo"',
                                                   'name = "demo"\n[defaults]\nspeed_limit = 3')))


def test_turn_to_heading_and_distance(tmp_path):
    spec = {"initial": {"lat": 10.0, "lon": 0.0, "alt": 1000.0, "speed": 100.0, "heading": 350.0},
            "segment": [{"type": "turn", "bank": 30.0, "to_heading": 20.0},
                        {"type": "turn", "rate": 3.0, "to_heading": 10.0, "direction": "right"},
                        {"type": "straight", "distance": 1000.0}]}
    plan = plan_profile(spec)
    ds = generate_plan(plan, rate=1.0, imu_rate=10.0)
    chi = np.unwrap(ds["heading"].values)
    # shortest way 350 -> 20 is +30 deg; then right the long way to 10 deg: +350 deg
    assert math.degrees(chi[-1] - chi[0]) == pytest.approx(30.0 + 350.0, abs=1e-6)
    assert plan.segments[-1].t_end - plan.segments[-1].t_start == pytest.approx(10.0)
