"""The reduced-order GPS/INS scenarios (issue 11 §1): ``[filter] satellite_position`` and
``los_q`` errors are one line naming the key; the shipped designs have the state counts they
announce."""

from __future__ import annotations

from pathlib import Path

import pytest

import navsofe
from navsofe.errors import ScenarioError
from navsofe.scenarios.loader import load_scenario

LIBRARY = Path(navsofe.__file__).parent / "scenarios" / "library"


def _edited(tmp_path, old: str, new: str) -> Path:
    text = (LIBRARY / "gps-ins-static-reduced-los.toml").read_text()
    assert old in text
    p = tmp_path / "los.toml"
    p.write_text(text.replace(old, new))
    return p


@pytest.mark.parametrize("old, new, match", [
    ('satellite_position = "los"', 'satellite_position = "radial"', r"satellite_position\]: expected 'xyz', 'los' or 'los\+atm'"),
    ('los_q = "1e-6 m^2/s"', 'los_q = "-1e-6 m^2/s"', r"los_q.*non-negative"),
    ('los_q = "1e-6 m^2/s"', 'los_q = "1e-6 m"', r"los_q"),
])
def test_line_of_sight_filter_keys_are_checked(tmp_path, old, new, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(_edited(tmp_path, old, new))


def test_shipped_reduced_designs_state_counts():
    counts = {"gps-ins-static-reduced-nocode": 111, "gps-ins-static-reduced-los": 107, "gps-ins-static-compact": 26}
    for name, n in counts.items():
        sc = load_scenario(name)
        fs = sc.problem().filter.system.states
        assert len(fs) == n, name
        assert len(sc.problem().truth.states) == 115
    names = load_scenario("gps-ins-static-compact").problem().filter.system.states.names
    assert [n for n in names if n.endswith("atm_sat")] == [f"gps.ch{k}.atm_sat" for k in range(1, 5)]
