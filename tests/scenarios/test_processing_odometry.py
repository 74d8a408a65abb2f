"""The [odometry] table and the in-motion [alignment] keys of a processing configuration."""

import numpy as np
import pytest

from navsofe.errors import UserError
from navsofe.io.odometry import odometry_table_spec, read_odometry_table
from navsofe.io.tables import table_source
from navsofe.scenarios.processing import config_table, load_config, process_settings

BASE = "[imu]\nfile = 'x.csv'\ngyro_noise = '0.1 deg/s/sqrt(Hz)'\naccel_noise = 0.08\n[gnss]\npos = 'x.pos'\n"


def _write(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(BASE + text)
    return p


def test_odometry_and_motion_alignment_keys_in_si(tmp_path):
    (tmp_path / "odo.csv").write_text("t,v\n1300000000.0,36\n1300000000.1,36.36\n")
    cfg = load_config(_write(tmp_path, "[alignment]\nmethod = 'motion'\nmotion_window = '8 s'\n"
                                       "motion_heading = 'matching'\n[odometry]\ntable = 'odo.csv'\n"
                                       "columns = {time = 't', speed = 'v'}\nspeed_units = 'km/h'\n"
                                       "sigma = '0.1 m/s'\nscale_sigma = 0.02\nlever_arm = [-1.2, 0, 0.3]\n"
                                       "yaw_rate_noise = '0.1 deg/s/sqrt(Hz)'\n"))
    s = process_settings(cfg)
    assert (s.alignment.method, s.alignment.motion_window, s.alignment.motion_heading) == ("motion", 8.0, "matching")
    o = s.odometry
    assert o.enabled and o.sigma == 0.1 and o.scale_sigma == 0.02 and np.allclose(o.lever_arm, [-1.2, 0, 0.3])
    assert o.yaw_rate_noise == pytest.approx(np.deg2rad(0.1))
    t = config_table(cfg, "odometry")
    ds = read_odometry_table(table_source(t), odometry_table_spec(t))
    assert np.allclose(ds["speed"].values, [10.0, 10.1])
    assert not process_settings(load_config(_write(tmp_path, ""))).odometry.enabled
    assert process_settings(load_config(_write(tmp_path, ""))).alignment.method == "auto"


@pytest.mark.parametrize(("extra", "fragments"), [
    ("[alignment]\nmethod = 'moving'\n", ["[alignment] method", "'auto', 'static' or 'motion'"]),
    ("[alignment]\nmotion_window = '-1 s'\n", ["[alignment] motion_window", "positive"]),
    ("[odometry]\nsigma = '0.1 m'\n", ["[odometry] sigma", "wrong unit"]),
    ("[odometry]\nlever_arm = [1, 2]\n", ["[odometry] lever_arm", "forward, right, down"]),
    ("[odometry]\nspeed = 1\n", ["[odometry]", "unknown key 'speed'"]),
])
def test_bad_odometry_and_alignment_keys_are_one_line(tmp_path, extra, fragments):
    p = _write(tmp_path, extra)
    with pytest.raises(UserError) as exc:
        process_settings(load_config(p))
    msg = str(exc.value)
    assert str(p) in msg and "\n" not in msg
    for f in fragments:
        assert f in msg, (f, msg)
