"""Issue 13, item 8: a measurement whose ``stop`` is before its ``start`` and a reversed
outage window (scenario and processing files) are refused: one line, exit 2."""

import pytest

from navsofe.cli.main import main
from navsofe.errors import UserError
from navsofe.scenarios.loader import library_dir
from navsofe.scenarios.processing import load_config, process_settings

DEMO = (library_dir() / "demo.toml").read_text()
PERIOD = 'period = "1 s"\n'


@pytest.mark.parametrize("extra, message", [
    ('start = "100 s"\nstop = "50 s"\n', "[measurements[0].stop]: 50 s is before 'start' (100 s)"),
    ('outages = [["120 s", "60 s"]]\n', "[measurements[0].outages[0]]: the outage must end after it starts"),
    ('outages = [["60 s", "60 s"]]\n', "the outage must end after it starts"),
])
def test_item08_reversed_measurement_windows_exit_2(tmp_path, capsys, extra, message):
    path = tmp_path / "bad.toml"
    assert PERIOD in DEMO
    path.write_text(DEMO.replace(PERIOD, PERIOD + extra, 1))
    assert main(["run", str(path), "--out", str(tmp_path / "x.nc"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "x.nc").exists()


@pytest.mark.parametrize("key", ["duration", "period"])
def test_item08_reversed_processing_outage_window_is_refused(key):
    cfg = load_config("drive_0708-lc")
    cfg.setdefault("outages", {})[key] = "-15 s"
    with pytest.raises(UserError, match=rf"\[outages\] {key}: the outage {key} must be positive"):
        process_settings(cfg)
