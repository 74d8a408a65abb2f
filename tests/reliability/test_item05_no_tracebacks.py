"""Issue 13, item 5: inputs that gave tracebacks now exit 2 with one line: a binary (non-UTF-8)
TOML, deeply nested arrays and tables, ``duration = inf``, ``navsofe info`` on a corrupt HDF5
file or on a netCDF file of another layout."""

import numpy as np
import pytest
import xarray as xr

from navsofe.cli.main import main
from navsofe.scenarios.loader import library_dir

DEMO = (library_dir() / "demo.toml").read_text()


def _one_line_exit_2(capsys, argv, *needles):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("navsofe: error:") and err.count("\n") == 1, err
    for n in needles:
        assert n in err, err


@pytest.mark.parametrize("content, needle", [
    (b"\xff\xfe\x00[time]\n", "not a UTF-8 text file (byte 0xff at offset 0)"),
    (("a = " + "[" * 5000 + "]" * 5000 + "\n").encode(), "nested too deeply"),
    (("a = " + "{x = " * 3000 + "1" + "}" * 3000 + "\n").encode(), "nested too deeply"),
    (DEMO.replace('duration = "300 s"', "duration = inf").encode(), "[time.duration]: expected a finite number"),
    (DEMO.replace('duration = "300 s"', "duration = -inf").encode(), "[time.duration]"),
])
def test_item05_scenario_files_that_gave_tracebacks(tmp_path, capsys, content, needle):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    _one_line_exit_2(capsys, ["run", str(path), "--out", str(tmp_path / "x.nc"), "--no-progress"], needle)


@pytest.fixture(scope="module")
def results_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("res") / "demo.nc"
    assert main(["run", "demo", "--out", str(path), "--no-progress"]) == 0
    return path


@pytest.mark.parametrize("offset", [1000, 2000, 4000, 8000])
def test_item05_info_on_a_corrupt_hdf5_file(tmp_path, capsys, results_file, offset):
    raw = bytearray(results_file.read_bytes())
    for k in range(offset, offset + 200):  # scramble metadata (HDF5 checksums, object headers)
        raw[k] = (raw[k] * 7 + 13) % 256
    bad = tmp_path / "corrupt.nc"
    bad.write_bytes(bytes(raw))
    _one_line_exit_2(capsys, ["info", str(bad)], "corrupt.nc")


def test_item05_info_on_a_truncated_file_and_on_another_layout(tmp_path, capsys, results_file):
    cut = tmp_path / "cut.nc"
    cut.write_bytes(results_file.read_bytes()[:3000])
    _one_line_exit_2(capsys, ["info", str(cut)], "cut.nc: not a navsofe netCDF file")
    other = tmp_path / "other.nc"
    xr.Dataset({"a": (("time", "state"), np.ones((1, 1)))}, coords={"time": [0.0], "state": ["x"]}).to_netcdf(other)
    _one_line_exit_2(capsys, ["info", str(other)], "not a navsofe results file")


@pytest.mark.parametrize("old, new, needle", [
    ('beacons = [["3000 m", "0 m"],', 'beacons = [["3000 m"],', "beacons"),  # ragged
    ('velocity = ["20 m/s", "5 m/s"]', 'velocity = 0', "velocity"),
])
def test_item05_traceback_cases_the_fuzz_test_found(tmp_path, capsys, old, new, needle):
    assert old in DEMO
    path = tmp_path / "bad.toml"
    path.write_text(DEMO.replace(old, new, 1))
    _one_line_exit_2(capsys, ["run", str(path), "--out", str(tmp_path / "x.nc"), "--no-progress"], needle)


def test_item05_options_that_are_not_a_table(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    text = DEMO.replace("[truth]\nmodel = \"demo_vehicle\"\n", "[truth]\nmodel = \"demo_vehicle\"\noptions = 0\n", 1)
    path.write_text(text[:text.index("[truth.options]")] + text[text.index("[[measurements]]"):])
    _one_line_exit_2(capsys, ["run", str(path), "--out", str(tmp_path / "x.nc"), "--no-progress"],
                     "[truth.options]: expected a table")
