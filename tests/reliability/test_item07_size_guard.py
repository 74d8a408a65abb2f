"""Issue 13, item 7: a size guard on input files. A configuration file over
``MAX_CONFIG_BYTES`` (1 MiB; the shipped ones are under 5 kB) is refused before it is parsed
(a 50 MB TOML array once ran for minutes), and a data file over ``MAX_INPUT_BYTES`` before it
is read; both limits can be raised from the environment."""

import time

import pytest

from navsofe.cli.main import main
from navsofe.config import MAX_CONFIG_BYTES, read_toml
from navsofe.errors import DataFormatError, ScenarioError
from navsofe.io.sp3 import read_sp3
from navsofe.io.text import read_lines


def test_item07_oversized_toml_refused_at_once(tmp_path, capsys):
    path = tmp_path / "huge.toml"
    n = MAX_CONFIG_BYTES // 5 + 10
    path.write_text("a = [" + ", ".join(["1.5"] * n) + "]\n")
    t0 = time.perf_counter()
    assert main(["run", str(path), "--no-progress"]) == 2
    assert time.perf_counter() - t0 < 5.0  # refused, not parsed (parsing takes many seconds)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "larger than the 1048576 bytes" in err


def test_item07_limits_come_from_the_environment(tmp_path, monkeypatch):
    path = tmp_path / "small.toml"
    path.write_text("".join(f"a{k} = [1, 2, 3]\n" for k in range(10)))
    monkeypatch.setenv("NAVSOFE_MAX_CONFIG_BYTES", "100")
    with pytest.raises(ScenarioError, match="larger than the 100 bytes"):
        read_toml(path)
    monkeypatch.setenv("NAVSOFE_MAX_CONFIG_BYTES", "1000")
    assert read_toml(path)["a9"] == [1, 2, 3]


def test_item07_oversized_data_file_refused(tmp_path, monkeypatch):
    path = tmp_path / "big.sp3"
    path.write_text("#d\n" * 1000)
    monkeypatch.setenv("NAVSOFE_MAX_INPUT_BYTES", "1000")
    for reader in (read_sp3, read_lines):
        with pytest.raises(DataFormatError, match="larger than the 1000 bytes a data file may have"):
            reader(path)
