"""Issue 13, item 6: NaN and time going backwards in the readers, decided per format.

* RTKLIB ``.pos``, SP3, YUMA, IMU CSV: refused, naming the line (these are single-pass files
  that never hold ``nan``: either means a corrupt or spliced file);
* RINEX observations: an epoch not after the previous one is dropped and a ``nan``/``inf``
  observation read as missing, each with one warning line and a count (receivers and
  concatenation tools do write repeated epochs); ``navsofe spp`` on such a file writes
  increasing times only.
"""

import warnings

import numpy as np
import pytest

from navsofe.cli.main import main
from navsofe.errors import DataFormatError, DataWarning
from navsofe.io.almanac import read_yuma
from navsofe.io.imu_log import read_imu_log
from navsofe.io.pos import read_pos
from navsofe.io.results import read_results
from navsofe.io.rinex import read_rinex_obs
from navsofe.io.sp3 import read_sp3

ARL1 = "GPSTk-ARL1-rinex-2015"
WALK = "rtklibexplorer-GNSS_IMU/walk_0827"


def _lines(path):
    return path.read_text().splitlines(keepends=True)


def test_item06_pos_nan_and_backwards_refused(shared_data, tmp_path):
    lines = _lines(shared_data / WALK / "gnss_1730_sf.pos")
    first = next(i for i, ln in enumerate(lines) if not ln.startswith("%"))
    nan = list(lines)
    fields = nan[first + 5].split()
    fields[4] = "nan"  # the height
    nan[first + 5] = " ".join(fields) + "\n"
    (tmp_path / "n.pos").write_text("".join(nan))
    with pytest.raises(DataFormatError, match=rf"n\.pos: line {first + 6}: 'nan' is not a finite number"):
        read_pos(tmp_path / "n.pos")
    back = list(lines)
    back[first + 8], back[first + 9] = back[first + 9], back[first + 8]
    (tmp_path / "b.pos").write_text("".join(back))
    with pytest.raises(DataFormatError, match=rf"b\.pos: line {first + 10}: time .* is not after .* backwards"):
        read_pos(tmp_path / "b.pos")


def test_item06_sp3_nan_and_backwards_refused(shared_data, tmp_path):
    lines = _lines(shared_data / ARL1 / "test_input_sp3_nav_2015_200.sp3")
    nan = list(lines)
    nan[23] = nan[23][:4] + "           nan" + nan[23][18:]  # line 24: P record of the first epoch
    (tmp_path / "n.sp3").write_text("".join(nan))
    with pytest.raises(DataFormatError, match=r"n\.sp3: line 24: P record .* not a finite number"):
        read_sp3(tmp_path / "n.sp3")
    back = list(lines)
    back[85] = back[22]  # the second epoch line (line 86) repeats the first epoch's time
    (tmp_path / "b.sp3").write_text("".join(back))
    with pytest.raises(DataFormatError, match=r"b\.sp3: line 86: epoch .* is not after the previous epoch"):
        read_sp3(tmp_path / "b.sp3")


def test_item06_yuma_nan_refused(shared_data, tmp_path):
    text = (shared_data / "MAAST-yuma-and-nav-2020-001" / "almyuma_01jan2020.txt").read_text()
    (tmp_path / "n.txt").write_text(text.replace("0.9785563052", "nan", 1))
    with pytest.raises(DataFormatError, match=r"n\.txt: line 6: Orbital Inclination\(rad\): 'nan' is not a finite"):
        read_yuma(tmp_path / "n.txt")


def test_item06_imu_csv_nan_refused_and_backwards_refused(shared_data, tmp_path):
    lines = _lines(shared_data / WALK / "imu_1730.csv")[:3000]
    tag = shared_data / WALK / "imu_1730.csv.tag"
    nan = list(lines)
    parts = nan[700].split(",")
    parts[4] = "nan"
    nan[700] = ",".join(parts)
    (tmp_path / "n.csv").write_text("".join(nan))
    with pytest.raises(DataFormatError, match=r"n\.csv: line 701: a value that is not a finite number"):
        read_imu_log(tmp_path / "n.csv", tag)
    back = list(lines)
    back[900], back[901] = back[901], back[900]
    (tmp_path / "b.csv").write_text("".join(back))
    with pytest.raises(DataFormatError, match=r"b\.csv: line 902: IMU tick .* does not increase"):
        read_imu_log(tmp_path / "b.csv", tag)


def _obs_variants(shared_data, tmp_path):
    lines = _lines(shared_data / ARL1 / "arlm200b.15o")
    # epoch records of 23 lines from line 16: 01:00:00 (16-38), 01:00:30 (39-61), 01:01:00 (62-84)
    back = lines[:38] + lines[61:84] + lines[38:61] + lines[84:]  # 01:01:00 before 01:00:30
    (tmp_path / "back.15o").write_text("".join(back))
    dup = lines[:61] + lines[38:61] + lines[61:]  # 01:00:30 twice
    (tmp_path / "dup.15o").write_text("".join(dup))
    nan = list(lines)
    nan[16] = nan[16][:16] + "           nan" + nan[16][30:]  # line 17: an observation of the first epoch
    (tmp_path / "nan.15o").write_text("".join(nan))
    return lines


def test_item06_rinex_obs_backwards_dropped_with_a_warning(shared_data, tmp_path):
    _obs_variants(shared_data, tmp_path)
    ref = read_rinex_obs(shared_data / ARL1 / "arlm200b.15o")
    for name, n_time in (("back.15o", ref.sizes["time"] - 1), ("dup.15o", ref.sizes["time"])):
        with pytest.warns(DataWarning, match=rf"{name}: dropped 1 epochs whose time is not after") as rec:
            ds = read_rinex_obs(tmp_path / name)
        assert len(rec) == 1 and "line 62" in str(rec[0].message)
        assert ds.sizes["time"] == n_time
        assert np.all(np.diff(ds["time"].values).astype(np.int64) > 0)
    # the repeated epoch dropped: the data are those of the original file, bit for bit
    assert ds["time"].equals(ref["time"])
    for v in ref.data_vars:
        assert np.array_equal(ds[v].values, ref[v].values, equal_nan=True), v


def test_item06_rinex_obs_nan_read_as_missing_with_a_warning(shared_data, tmp_path):
    _obs_variants(shared_data, tmp_path)
    ref = read_rinex_obs(shared_data / ARL1 / "arlm200b.15o")
    with pytest.warns(DataWarning, match=r"nan\.15o: read 1 observations that are not finite .* line 17"):
        ds = read_rinex_obs(tmp_path / "nan.15o")
    lost = sum(int(np.isfinite(ref[v].values).sum() - np.isfinite(ds[v].values).sum()) for v in ref.data_vars)
    assert lost == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean file warns of nothing
        read_rinex_obs(shared_data / ARL1 / "arlm200b.15o")


def test_item06_spp_on_a_backwards_obs_file_writes_increasing_times(shared_data, tmp_path, capsys):
    _obs_variants(shared_data, tmp_path)
    out = tmp_path / "spp.nc"
    code = main(["spp", str(tmp_path / "back.15o"), "--nav", str(shared_data / ARL1 / "arlm2000.15n"),
                 "--out", str(out)])
    assert code == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("navsofe: warning: back.15o: dropped 1 epochs")
    t = read_results(out)["time"].values
    assert np.all(np.diff(t.astype(np.int64) if t.dtype.kind == "M" else t) > 0)
