"""TOML-path overrides of scenario files (the keys and values of ``navsofe sweep --set``)."""

import pytest

from navsofe.scenarios.overrides import (
    OverrideError,
    coordinate,
    dimension_name,
    parse_assignment,
    parse_key,
    parse_values,
    set_value,
)

SPEC = {
    "time": {"step": "2 s"},
    "measurements": [{"name": "vel_x", "R": "0.02 ft^2/s^2"}, {"name": "pseudorange", "R": "1026 ft^2"}],
    "filter": {"models": [{"model": "ln93"}, {"model": "gps", "options": {"atm_tau": "100 s"}}]},
}


def test_paths_reach_tables_arrays_by_index_and_by_name():
    out = set_value(SPEC, "filter.models[1].options.atm_tau", "50 s")
    assert out["filter"]["models"][1]["options"]["atm_tau"] == "50 s"
    assert SPEC["filter"]["models"][1]["options"]["atm_tau"] == "100 s"  # the input is not changed
    out = set_value(SPEC, "measurements[pseudorange].R", "250 ft^2")
    assert out["measurements"][1]["R"] == "250 ft^2"
    out = set_value(SPEC, "filter.R.pseudorange", "250 ft^2")  # a new key: tables on the way are created
    assert out["filter"]["R"] == {"pseudorange": "250 ft^2"}
    out = set_value(SPEC, 'filter.sigma0."gps.clock_bias"', "10 m")
    assert out["filter"]["sigma0"] == {"gps.clock_bias": "10 m"}
    assert [str(s) for s in parse_key("a.b[2][x].c")] == [".a", ".b", "[2]", "[x]", ".c"]


@pytest.mark.parametrize("key, words", [
    ("filter.models[5].options.atm_tau", "out of range"),
    ("measurements[nope].R", "no single entry named 'nope'"),
    ("time.step.x", "not a table"),
    ("filter.models", "names a table"),
    ("filter.models[1]", "not a scalar"),
    ("time..step", "not a TOML path"),
    ("truth.models[0].model", "no array of tables"),
])
def test_bad_keys_name_the_key(key, words):
    with pytest.raises(OverrideError, match=None) as exc:
        set_value(SPEC, key, 1)
    assert words in str(exc.value) and str(exc.value).startswith(key.split("[")[0].split(".")[0])


def test_values_carry_units_like_the_file():
    assert parse_values("k", "50,100,200 s") == ["50 s", "100 s", "200 s"]
    assert parse_values("k", "250 ft^2, 1026 ft^2") == ["250 ft^2", "1026 ft^2"]
    assert parse_values("k", "1,2.5,true,joseph,'a b'") == [1, 2.5, True, "joseph", "a b"]
    assert parse_assignment("run.seed=1,2") == ("run.seed", [1, 2])
    with pytest.raises(OverrideError, match="given twice"):
        parse_values("k", "1,1")
    with pytest.raises(OverrideError, match="expected KEY="):
        parse_assignment("run.seed")
    with pytest.raises(OverrideError, match="comma-separated"):
        parse_values("k", "1,,2")


def test_coordinates_are_si_with_units():
    v, unit = coordinate("k", ["250 ft^2", "1026 ft^2"])
    assert unit == "m^2" and v == pytest.approx([250 * 0.3048**2, 1026 * 0.3048**2])
    assert coordinate("k", ["50 s", "2 min"]) == ([50.0, 120.0], "s")
    assert coordinate("k", ["ud", "joseph"]) == (["ud", "joseph"], "")
    assert coordinate("k", ["1 m/s", "1 m"][:1]) == ([1.0], "m/s")
    with pytest.raises(OverrideError, match="different dimensions"):
        coordinate("k", ["1 m", "1 s"])
    assert dimension_name("filter.models[1].options.atm_tau") == "filter_models_1_options_atm_tau"
