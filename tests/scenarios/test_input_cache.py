"""The scenario builds' input cache (used by sweeps): kept only inside the block, handed out
as copies, and the builds inside equal the builds outside."""

import numpy as np

from navsofe.config import read_toml
from navsofe.scenarios import loader
from navsofe.scenarios.input_cache import shared_inputs
from navsofe.scenarios.loader import build_scenario, resolve_scenario_path


def test_builds_share_the_trajectory_and_almanac_only_inside_the_block(monkeypatch):
    path = resolve_scenario_path("gps-ins-static")
    spec = read_toml(path)
    calls = {"trajectory": 0, "almanac": 0}
    load, alm = loader._load_trajectory, loader._read_almanac

    def counting_load(*a, **k):
        calls["trajectory"] += 1
        return load(*a, **k)

    def counting_alm(*a, **k):
        calls["almanac"] += 1
        return alm(*a, **k)

    monkeypatch.setattr(loader, "_load_trajectory", counting_load)
    monkeypatch.setattr(loader, "_read_almanac", counting_alm)
    ref = build_scenario(spec, source=str(path))
    with shared_inputs():
        a = build_scenario(spec, source=str(path))
        a.trajectory["lat"].values[:] = 0.0  # a model that changed its input in place
        b = build_scenario(spec, source=str(path))
    assert calls == {"trajectory": 2, "almanac": 2}  # one outside, one inside
    np.testing.assert_array_equal(b.trajectory["lat"].values, ref.trajectory["lat"].values)
    assert b.trajectory.equals(ref.trajectory)
    build_scenario(spec, source=str(path))
    assert calls == {"trajectory": 3, "almanac": 3}  # nothing kept after the block
