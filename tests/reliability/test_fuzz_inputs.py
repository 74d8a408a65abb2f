"""Issue 13, property-based fuzz test (hypothesis) over the scenario schema and the file readers.

Any mutation of a valid input either works or fails with a one-line
:class:`~navsofe.errors.UserError` (the command line's exit 2): never another exception (a
traceback), never a NaN in a written result, never a time line that goes backwards. The example
counts are bounded and the examples derandomised (the same ones on every run), so that the
default suite spends a few seconds here; raise ``NAVSOFE_FUZZ_EXAMPLES`` to search longer.
"""

from __future__ import annotations

import copy
import os
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import navsofe
from navsofe.errors import UserError
from navsofe.io.almanac import read_yuma
from navsofe.io.imu_log import read_imu_log, read_time_tag
from navsofe.io.pos import read_pos
from navsofe.io.results import read_results
from navsofe.io.rinex import read_rinex_obs
from navsofe.io.sp3 import read_sp3
from navsofe.scenarios.loader import build_scenario, library_dir

SCALE = max(1, int(os.environ.get("NAVSOFE_FUZZ_EXAMPLES", "1")))
FUZZ = dict(deadline=None, derandomize=True, database=None, print_blob=True,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

with open(library_dir() / "demo.toml", "rb") as _fh:
    DEMO = tomllib.load(_fh)
DEMO["time"]["duration"] = "40 s"  # a short time line: each example runs in milliseconds
DEMO["time"]["output_interval"] = "10 s"


def _paths(node, prefix=()):
    """Every (path to a value) in a parsed TOML tree: tables by key, arrays by index."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield (*prefix, i)
            yield from _paths(v, (*prefix, i))


PATHS = sorted(_paths(DEMO), key=repr)

VALUES = st.one_of(
    st.sampled_from([float("nan"), float("inf"), -float("inf"), 0, 0.0, -1, -1.0, 1e308, -1e308, 1e-308,
                     2**62, -(2**62), True, False, "", "nan", "inf s", "-1 s", "1e400 m", "5", "five",
                     "1 m", "1 s", "1 m^2", "1 rad", "1 deg/s", "0.5 m/s", "10 ft", "300 s", "1e6 s",
                     [], {}, [[]], [1, 2], ["1 m"], {"x": 1}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.text(max_size=12),
    st.builds(lambda x, u: f"{x!r} {u}", st.floats(-1e6, 1e6), st.sampled_from(["s", "m", "m^2", "m/s", "deg",
                                                                                 "ft^2", "kg", "1", "xyz"])),
)


def _set(tree, path, value):
    node = tree
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value


def _get(tree, path):
    node = tree
    for k in path:
        node = node[k]
    return node


def _delete(tree, path):
    node = tree
    for k in path[:-1]:
        node = node[k]
    del node[path[-1]]


MUTATION = st.one_of(
    st.tuples(st.just("set"), st.sampled_from(PATHS), VALUES),
    st.tuples(st.just("delete"), st.sampled_from(PATHS), st.none()),
    st.tuples(st.just("add"), st.sampled_from([p for p in PATHS if isinstance(p[-1], str)]),
              st.tuples(st.sampled_from(["extra", "R", "period", "start", "stop", "seed", "outages"]), VALUES)),
)


def _no_nan_written(path: Path) -> None:
    ds = read_results(path)
    for name, var in ds.data_vars.items():
        if var.dtype.kind == "f":
            assert not np.isnan(var.values).any(), f"NaN in written {name}"
    t = ds["time"].values
    assert np.all(np.diff(t) > 0)


@settings(max_examples=25 * SCALE, **FUZZ)
@given(mutations=st.lists(MUTATION, min_size=1, max_size=3))
def test_fuzz_scenario_schema_runs_or_one_line_error(mutations):
    spec = copy.deepcopy(DEMO)
    for kind, path, value in mutations:
        try:
            if kind == "set":
                _set(spec, path, value)
            elif kind == "delete":
                _delete(spec, path)
            else:
                node = _get(spec, path)
                if isinstance(node, dict):
                    node[value[0]] = value[1]
        except (KeyError, IndexError, TypeError):
            pass  # an earlier mutation removed or replaced the place: nothing to do
    try:
        sc = build_scenario(spec, source="fuzz.toml")
        if (sc.t_end - sc.t0) / sc.dt > 2000:
            return  # valid but long: building it was the test
        with tempfile.TemporaryDirectory() as d:
            out = Path(d) / "f.nc"
            navsofe.run(sc, mode="covariance", out=out, progress=False)
            _no_nan_written(out)
    except UserError as exc:
        assert str(exc) and "\n" not in str(exc), repr(str(exc))


# ---------------------------------------------------------------- file readers

ARL1 = "GPSTk-ARL1-rinex-2015"
WALK = "rtklibexplorer-GNSS_IMU/walk_0827"
TOKENS = st.sampled_from(["nan", "NaN", "inf", "-inf", "1e400", "-1", "0", "", "x", "9999999999", "*", ">",
                          "%", "EOF", "  ", "1.5e", "\t", "\x00", "é"])
LINE_OPS = st.tuples(st.sampled_from(["token", "delete", "duplicate", "swap", "truncate", "text"]),
                     st.floats(0, 1, exclude_max=True), st.floats(0, 1, exclude_max=True), TOKENS)


def _mutate(lines: list[str], ops, body_from: int = 0) -> str:
    lines = list(lines)
    for op, a, b, tok in ops:
        n = len(lines)
        if n <= body_from + 1:
            break
        i = body_from + int(a * (n - body_from))
        j = body_from + int(b * (n - body_from))
        if op == "token":
            parts = lines[i].split(" ")
            k = int(b * len(parts))
            parts[k] = tok if len(parts[k]) == 0 else tok.rjust(len(parts[k]))
            lines[i] = " ".join(parts)
        elif op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(j, lines[i])
        elif op == "swap":
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "truncate":
            lines = lines[:i] + [lines[i][: int(b * len(lines[i]))]]
        else:
            lines[i] = lines[i][: int(b * len(lines[i]))] + tok + lines[i][int(b * len(lines[i])):]
    return "\n".join(lines) + "\n"


def _read_or_one_line_error(reader, text: str, name: str, check=None) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / name
        path.write_text(text, encoding="latin-1", errors="replace")
        try:
            ds = reader(path)
        except UserError as exc:
            assert str(exc) and "\n" not in str(exc), repr(str(exc))
            return
    t = ds["time"].values if "time" in ds.coords else None
    if t is not None and t.size > 1:
        assert np.all(np.diff(t.astype(np.int64)) > 0), "time goes backwards"
    if check is not None:
        check(ds)


def _finite(ds) -> None:
    for name, var in ds.data_vars.items():
        if var.dtype.kind == "f":
            assert np.isfinite(var.values).all(), f"non-finite {name}"


@pytest.fixture(scope="module")
def sources(shared_data):
    def lines(rel, n=None):
        return (shared_data / rel).read_text().splitlines()[:n]

    return {
        "pos": lines(f"{WALK}/gnss_1730_sf.pos", 120),
        "sp3": lines(f"{ARL1}/test_input_sp3_nav_2015_200.sp3"),
        "yuma": lines("MAAST-yuma-and-nav-2020-001/almyuma_01jan2020.txt"),
        "obs": lines(f"{ARL1}/arlm200b.15o", 15 + 23 * 12),
        "imu": lines(f"{WALK}/imu_1730.csv", 400),
        "tag": read_time_tag(shared_data / WALK / "imu_1730.csv.tag"),
    }


@settings(max_examples=30 * SCALE, **FUZZ)
@given(kind=st.sampled_from(["pos", "sp3", "yuma", "imu"]), ops=st.lists(LINE_OPS, min_size=1, max_size=4))
def test_fuzz_text_readers_read_or_one_line_error(sources, kind, ops):
    src = sources[kind]
    if kind == "pos":
        _read_or_one_line_error(read_pos, _mutate(src, ops, 1), "f.pos", _finite)
    elif kind == "sp3":
        _read_or_one_line_error(read_sp3, _mutate(src, ops, 22), "f.sp3")
    elif kind == "yuma":
        _read_or_one_line_error(read_yuma, _mutate(src, ops), "f.txt", _finite)
    else:
        _read_or_one_line_error(lambda p: read_imu_log(p, sources["tag"]), _mutate(src, ops), "f.csv", _finite)


@settings(max_examples=12 * SCALE, **FUZZ)
@given(ops=st.lists(LINE_OPS, min_size=1, max_size=3))
def test_fuzz_rinex_obs_reads_or_one_line_error(sources, ops):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # dropped epochs warn; the property is about the result
        _read_or_one_line_error(read_rinex_obs, _mutate(sources["obs"], ops, 15), "f.15o")
