"""RTKLIB .pos and raw IMU CSV + time-tag readers on the rtklibexplorer data and corrupted copies."""

from __future__ import annotations

import numpy as np
import pytest

from navsofe.errors import DataFormatError
from navsofe.io.imu_log import read_imu_log, read_time_tag
from navsofe.io.pos import read_pos

RX = "rtklibexplorer-GNSS_IMU"


def test_pos_drive(shared_data):
    p = read_pos(shared_data / RX / "drive_0708" / "gnss_1934_sf.pos", height_reference="msl")
    assert p.sizes["time"] == 2197
    assert int((p["q"] == 1).sum()) == 2189 and int((p["q"] == 2).sum()) == 8
    assert str(p.time.values[0]) == "2025-07-08T19:34:18.499000000" and p.attrs["time_system"] == "GPS"
    assert p["lat"].attrs["units"] == "rad"
    assert np.rad2deg(p["lat"].values[0]) == pytest.approx(40.0966268, abs=1e-9)
    assert p["height"].values[0] == pytest.approx(1601.474)
    assert p["height"].attrs["height_reference"] == "msl"
    assert p["vn"].attrs["units"] == "m/s" and p["sdn"].attrs["units"] == "m"
    assert np.all(np.diff(p.time.values).astype(np.int64) > 0)


def test_pos_msl_to_ellipsoidal(shared_data):
    # walk set: NAV-PVT ellipsoidal height is 21.39 m below hMSL at this site (SOURCE.md)
    p = read_pos(shared_data / RX / "walk_0827" / "gnss_1730_sf.pos", height_reference="msl", geoid_undulation=-21.39)
    assert p.sizes["time"] == 536
    assert p["height"].attrs["height_reference"] == "ellipsoidal"
    np.testing.assert_allclose(p["height_msl"].values - p["height"].values, 21.39)


def test_pos_corrupted(shared_data, tmp_path):
    lines = (shared_data / RX / "walk_0827" / "gnss_1730_sf.pos").read_text().splitlines(keepends=True)
    (tmp_path / "t.pos").write_text("".join(lines[:100]) + lines[100][:50])
    with pytest.raises(DataFormatError, match=r"t\.pos: line 101: .*truncated"):
        read_pos(tmp_path / "t.pos")
    bad = list(lines)
    bad[10] = bad[10].replace("40.09", "4O.09", 1)
    (tmp_path / "b.pos").write_text("".join(bad))
    with pytest.raises(DataFormatError, match=r"b\.pos: line 11: cannot parse"):
        read_pos(tmp_path / "b.pos")
    (tmp_path / "h.pos").write_text("".join(lines[1:]))
    with pytest.raises(DataFormatError, match=r"h\.pos: line 1: no RTKLIB column header"):
        read_pos(tmp_path / "h.pos")


def test_time_tag(shared_data):
    tt = read_time_tag(shared_data / RX / "drive_0708" / "imu_1934.csv.tag")
    assert tt.header == "TIMETAG RTKLIB demo5"
    # 2025-07-08 19:34:21.854 GPST (SOURCE.md)
    t = np.datetime64("1980-01-06", "ns") + np.timedelta64(tt.start_ns, "ns")
    assert str(t) == "2025-07-08T19:34:21.854000000"
    assert tt.records.shape == (37632, 2) and tt.records[-1, 0] == 548731


def test_imu_drive_units_and_time(shared_data):
    imu = read_imu_log(shared_data / RX / "drive_0708" / "imu_1934.csv")
    assert imu.sizes["time"] == 54859  # first line dropped, the last is complete
    assert imu["accel"].attrs["units"] == "m/s^2" and imu["gyro"].attrs["units"] == "rad/s"
    # static start: |f| ~ 1.013 g; gyro bias ~ (0.001, -0.078, 0.175) deg/s (SOURCE.md)
    f = np.linalg.norm(imu["accel"].values[:500], axis=1).mean() / 9.80665
    assert f == pytest.approx(1.013, abs=0.003)
    np.testing.assert_allclose(np.rad2deg(imu["gyro"].values[:500].mean(axis=0)), [0.001, -0.078, 0.175], atol=0.01)
    assert str(imu.time.values[0]) == "2025-07-08T19:34:21.854000000"
    dt = np.diff(imu["t_gps"].values)
    assert np.median(dt) == pytest.approx(0.01, abs=2e-4)  # 100 Hz
    duration = imu["t_gps"].values[-1] - imu["t_gps"].values[0]
    assert duration == pytest.approx(548.731, abs=1e-6)  # the last tag record's tick
    off = read_imu_log(shared_data / RX / "drive_0708" / "imu_1934.csv", time_offset=-0.125)
    np.testing.assert_allclose(off["t_gps"].values - imu["t_gps"].values, -0.125, atol=1e-6)


def test_imu_walk_against_authors_conversion(shared_data):
    """The data author's converted file (GPST, gyro rad/s) is an independent check of time mapping and units."""
    imu = read_imu_log(shared_data / RX / "walk_0827" / "imu_1730.csv")
    ref = np.loadtxt(shared_data / RX / "walk_0827" / "imu_1730_sf.csv", delimiter=",")
    assert imu.sizes["time"] == ref.shape[0] == 20455  # partial first and last lines dropped
    t_ref = ref[:, 0] - 315964800.0  # seconds since 1970 on the GPS scale -> GPS seconds
    assert np.max(np.abs(imu["t_gps"].values - t_ref)) < 1e-3
    # the author's file is low-pass filtered: compare means over 1-s blocks
    n = 167 * (ref.shape[0] // 167)
    ours = imu["gyro"].values[:n].reshape(-1, 167, 3).mean(axis=1)
    theirs = ref[:n, 4:7].reshape(-1, 167, 3).mean(axis=1)
    assert np.max(np.abs(ours - theirs)) < 2e-3  # rad/s
    acc_ours = imu["accel"].values[:n].reshape(-1, 167, 3).mean(axis=1) / 9.80665
    acc_theirs = ref[:n, 1:4].reshape(-1, 167, 3).mean(axis=1)
    assert np.max(np.abs(acc_ours - acc_theirs)) < 5e-3  # g


def test_imu_corrupted(shared_data, tmp_path):
    src = shared_data / RX / "walk_0827"
    lines = (src / "imu_1730.csv").read_text().splitlines(keepends=True)
    bad = list(lines)
    bad[500] = "0.011,-0.042,1.0x7,0.061,-0.153,0.160,3329339\n"
    (tmp_path / "b.csv").write_text("".join(bad))
    with pytest.raises(DataFormatError, match=r"b\.csv: line 501: expected 7"):
        read_imu_log(tmp_path / "b.csv", src / "imu_1730.csv.tag")
    back = list(lines)
    back[800], back[801] = back[801], back[800]
    (tmp_path / "o.csv").write_text("".join(back))
    with pytest.raises(DataFormatError, match=r"o\.csv: line 802: IMU tick .* does not increase"):
        read_imu_log(tmp_path / "o.csv", src / "imu_1730.csv.tag")
    tag = (src / "imu_1730.csv.tag").read_bytes()
    (tmp_path / "t.tag").write_bytes(tag[:-3])
    with pytest.raises(DataFormatError, match=r"t\.tag: record 9560: truncated"):
        read_time_tag(tmp_path / "t.tag")
    (tmp_path / "h.tag").write_bytes(b"NOTATAG" + tag[7:])
    with pytest.raises(DataFormatError, match=r"h\.tag: record 0: header"):
        read_time_tag(tmp_path / "h.tag")


def test_pos_week_tow_and_xyz(tmp_path):
    from navsofe.earth import geodetic_to_ecef

    r = geodetic_to_ecef(np.deg2rad(40.0966268), np.deg2rad(-105.1474483), 1580.0)
    (tmp_path / "w.pos").write_text(
        "% program   : RTKPOST ver.demo5\n"
        "%  GPST                  x-ecef(m)      y-ecef(m)      z-ecef(m)   Q  ns   sdx(m)   sdy(m)   sdz(m)"
        "  sdxy(m)  sdyz(m)  sdzx(m) age(s)  ratio\n"
        f"2374 243258.499 {r[0]:14.4f} {r[1]:14.4f} {r[2]:14.4f}   1  21   0.0050   0.0040   0.0080   0.0010"
        "   0.0020   0.0030   0.00    0.0\n")
    p = read_pos(tmp_path / "w.pos")
    assert p.attrs["coordinates"] == "ecef"
    assert str(p.time.values[0]) == "2025-07-08T19:34:18.499000000"
    np.testing.assert_allclose([p["ecef_x"][0], p["ecef_y"][0], p["ecef_z"][0]], r, atol=1e-4)
    assert p["sdx"].attrs["units"] == "m" and int(p["q"][0]) == 1
