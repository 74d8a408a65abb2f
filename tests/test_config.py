"""The configuration reader (navsofe.config): one place for names, TOML, typed getters and errors."""

import math

import numpy as np
import pytest

from navsofe.config import (
    BRACKETS,
    NAMED,
    REQUIRED,
    TABLE_KEY,
    ConfigSource,
    read_toml,
    resolve_file,
)
from navsofe.errors import ScenarioError, UserError


def test_resolve_a_path_or_a_shipped_name(tmp_path):
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "one.toml").write_text("a = 1\n")
    assert resolve_file("one", lib, "scenario") == lib / "one.toml"
    mine = tmp_path / "mine.toml"
    mine.write_text("")
    assert resolve_file(mine, lib, "scenario") == mine
    with pytest.raises(ScenarioError, match=r"missing.toml: no such scenario file$"):
        resolve_file(tmp_path / "missing.toml", lib, "scenario")
    with pytest.raises(UserError, match=r"two: no such profile file, and not a shipped profile \(shipped: one\)"):
        resolve_file("two", lib, "profile", UserError)


def test_read_toml_names_the_file_and_the_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[a]\nx = \n")
    with pytest.raises(ScenarioError, match=r"bad.toml: invalid TOML: .*line 2"):
        read_toml(p)
    with pytest.raises(UserError, match="cannot read"):
        read_toml(tmp_path, UserError)


@pytest.mark.parametrize(("style", "table_msg", "key_msg"), [
    (BRACKETS, "f.toml [run]: m", "f.toml [run.seed]: m"),
    (NAMED, "f.toml: segment 2 (turn): m", "f.toml: segment 2 (turn): key 'seed': m"),
    (TABLE_KEY, "f.toml: [run]: m", "f.toml: [run] seed: m"),
])
def test_the_three_styles_of_place(style, table_msg, key_msg):
    src = ConfigSource("f.toml", style=style)
    name = "segment 2 (turn)" if style is NAMED else "run"
    t = src.table({}, name)
    assert str(t.error(None, "m")) == table_msg
    assert str(t.error("seed", "m")) == key_msg
    assert str(src.error("m")) == "f.toml: m"


def test_unknown_keys_are_named_with_the_allowed_ones():
    src = ConfigSource("f.toml")
    with pytest.raises(ScenarioError, match=r"^f.toml \[time\]: unknown key 'bogus' \(allowed: end, start\)$"):
        src.table({"start": 1, "bogus": 2}, "time", {"start", "end"})
    with pytest.raises(ScenarioError, match=r"unknown tables 'a', 'b' \(allowed: time\)"):
        src.table({"a": {}, "b": {}}, "", {"time"}, noun="table")
    assert len(src.table({"type": "x"}, "seg", {"rate"}, unlisted={"type"})) == 1
    with pytest.raises(ScenarioError, match=r"f.toml \[time\]: expected a table"):
        src.table(3, "time")


def test_quantities_numbers_and_defaults():
    src = ConfigSource("f.toml", style=TABLE_KEY, error=UserError)
    t = src.table({"dt": "10 ms", "lever": ["1 ft", 2], "n": 3, "x": 2.5, "on": True, "mode": "b"}, "filter")
    assert t.quantity("dt", "s") == pytest.approx(0.01)
    assert t.quantity("absent", "s", 4) == 4.0 and t.quantity("absent", "s", None) is None
    np.testing.assert_allclose(t.quantities("lever", "m"), [0.3048, 2.0])
    assert isinstance(t.quantities("absent", "m", [0.0, 0.0]), np.ndarray)
    assert t.integer("n", 1, minimum=1) == 3 and t.number("x") == 2.5 and t.boolean("on", False) is True
    assert t.choice("mode", ("a", "b"), "a") == "b"
    with pytest.raises(UserError, match=r"f.toml: \[filter\] dt: wrong unit"):
        t.quantity("dt", "m")
    with pytest.raises(UserError, match=r"\[filter\] missing: missing required key"):
        t.quantity("missing", "m", REQUIRED)
    with pytest.raises(UserError, match=r"\[filter\] x: expected a positive integer, got 2.5"):
        t.integer("x", 1, minimum=1)
    with pytest.raises(UserError, match=r"\[filter\] mode: expected true or false, got 'b'"):
        t.boolean("mode", False)
    with pytest.raises(UserError, match=r"\[filter\] mode: expected 'c', 'd' or 'e', got 'b'"):
        t.choice("mode", ("c", "d", "e"))
    with pytest.raises(UserError, match=r"\[filter\] mode: expected 'c' or 'd', got 'b'"):
        t.choice("mode", ("c", "d"))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "1e400 m", ["1 m", math.nan]])
def test_every_number_read_from_a_file_is_finite(bad):
    t = ConfigSource("f.toml").table({"v": bad}, "trajectory")
    with pytest.raises(ScenarioError, match=r"^f.toml \[trajectory.v\]: expected a finite number, got "):
        t.quantities("v", "m")
    if not isinstance(bad, str | list):
        with pytest.raises(ScenarioError, match=r"\[trajectory.v\]: expected a finite number"):
            t.number("v")
    # a default is the caller's, not the file's: an infinite default stays allowed
    assert t.quantity("stop", "s", math.inf) == math.inf


def test_default_tables_are_looked_up_in_order():
    src = ConfigSource("p.toml", style=NAMED)
    spec = {"rate": 3.0, "jerk": 2.0, "to": None}
    t = src.table({"to": 5}, "segment 1 (accelerate)", spec, defaults=[{"rate": 1.5}, spec])
    assert (t.number("rate"), t.number("jerk"), t.number("to")) == (1.5, 2.0, 5.0)
    t = src.table({}, "segment 1 (accelerate)", spec, defaults=[spec])
    assert t.number("to", None) is None
    with pytest.raises(ScenarioError, match=r"segment 1 \(accelerate\): key 'to': missing required key"):
        t.number("to")
    with pytest.raises(ScenarioError, match=r"key 'rate': must be > 0, got -1"):
        src.table({"rate": -1}, "segment 1 (accelerate)", spec).positive("rate")


def test_files_relative_to_the_configuration_and_its_parents(tmp_path, monkeypatch):
    data = tmp_path / "data"
    data.mkdir()
    (data / "x.csv").write_text("")
    deep = tmp_path / "a" / "b"
    deep.mkdir(parents=True)
    src = ConfigSource(deep / "c.toml", style=TABLE_KEY, error=UserError)
    t = src.table({"file": "data/x.csv", "gone": "nowhere.csv"}, "imu")
    assert t.file("file", search_parents=True) == data / "x.csv"
    with pytest.raises(UserError, match=r"\[imu\] file: file 'data/x.csv' not found \(tried relative to the "
                                        r"configuration's folder\)"):
        t.file("file")
    with pytest.raises(UserError, match=r"\[imu\] gone: file 'nowhere.csv' not found \(tried relative"):
        t.file("gone", search_parents=True)
    assert t.file("tag", required=False) is None
    assert src.relative("y.nc") == deep / "y.nc"


def test_options_of_a_model_factory_called_from_python():
    """A plain mapping of options (a factory called from Python) is read the same way; its
    messages name the model, and errors of the reader say they name their place."""
    from navsofe.config import options_table

    t = options_table({"tau": "100 s"}, "gps", {"tau", "q"})
    assert t.quantity("tau", "s") == 100.0 and t.quantity("q", "m^2/s", 0.5) == 0.5
    with pytest.raises(ScenarioError, match=r"^gps \[options\]: unknown option 'x' \(allowed: q, tau\)$"):
        options_table({"x": 1}, "gps", {"tau", "q"})
    with pytest.raises(ScenarioError, match=r"^gps \[options\]: option 'tau': wrong unit") as exc:
        t.quantity("tau", "m")
    assert exc.value.located
