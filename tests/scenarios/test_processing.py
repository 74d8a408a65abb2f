"""Processing configurations (navsofe.scenarios.processing): from a TOML file to pipeline settings.

The settings of the shipped configurations are checked value by value against their files (in
SI), and every mistake gives one line naming the file, the table and the key.
"""

import numpy as np
import pytest

from navsofe.errors import UserError
from navsofe.scenarios.processing import (
    config_table,
    load_config,
    process_settings,
    read_inputs,
    resolve_config,
)


def test_shipped_car_configuration_in_si():
    s = process_settings(load_config("drive_0708-lc"))
    assert s.mode == "loose" and s.name == "drive_0708-lc" and s.source.endswith("drive_0708-lc.toml")
    np.testing.assert_allclose(s.imu_model.gyro.noise_density, np.deg2rad([0.1717, 0.4515, 0.05874]))
    assert s.gnss.sigma_scale == (0.7441, 0.7441) and s.gnss.vel_latency == pytest.approx(0.1275)
    np.testing.assert_array_equal(s.gnss.lever_arm, [0.0, -0.05, 0.0])
    assert s.alignment.heading_sigma_extra == pytest.approx(np.deg2rad(2.0))
    assert s.constraints.nhc and s.constraints.zupt and s.constraints.zaru_sigma == pytest.approx(np.deg2rad(0.05))
    assert s.filter.imu_dt == pytest.approx(0.01) and s.filter.scale_factors is False
    assert s.outages.enabled and (s.outages.start, s.outages.period) == (40.0, 45.0)
    # the mounting: the author's rotation then the measured misalignment (a proper rotation)
    assert np.allclose(s.mounting @ s.mounting.T, np.eye(3)) and np.linalg.det(s.mounting) == pytest.approx(1.0)


def test_shipped_walk_configuration_is_tight():
    s = process_settings(load_config("walk-tc"))
    assert s.mode == "tight" and s.gnss.code == "iono-free" and s.gnss.code_sigma == (0.5, 0.5)
    assert s.gnss.elevation_mask == pytest.approx(np.deg2rad(10.0)) and s.gnss.clock_psd is None
    assert s.filter.imu_dt == pytest.approx(0.006) and s.gnss.systems == "G"
    assert process_settings(load_config("walk-tc-gec")).gnss.systems == "GEC"


def _write(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text("[imu]\nfile = 'x.csv'\ngyro_noise = '0.1 deg/s/sqrt(Hz)'\naccel_noise = 0.08\n[gnss]\npos = 'x.pos'\n"
                 + text)
    return p


@pytest.mark.parametrize(("extra", "fragments"), [
    ("[gnss.x]\n", ["[gnss]", "unknown key 'x'"]),
    ("[alignment]\ntilt_sigma = '0.2 m'\n", ["[alignment] tilt_sigma", "wrong unit"]),
    ("[alignment]\ntilt_sigma = nan\n", ["[alignment] tilt_sigma", "finite"]),
    ("[filter]\nsmoother = 'yes'\n", ["[filter] smoother", "expected true or false"]),
    ("[process]\nmode = 'tightly'\n", ["[process] mode", "expected 'loose', 'tight' or 'odometry'"]),
    ("[constraints]\nnhc_sigma = '0.1 m/s'\n", ["[constraints] nhc_sigma", "two values"]),
    ("[outages]\nstart = '1e400 s'\n", ["[outages] start", "finite"]),
    ("use_position = true\n", ["[gnss] use_position", "no longer taken", "count them twice"]),
    ("constellations = 'GX'\n", ["[gnss] constellations", "G, R, E, C"]),
    ("constellations = 'GG'\n", ["[gnss] constellations", "each once"]),
])
def test_bad_settings_name_file_table_and_key(tmp_path, extra, fragments):
    p = _write(tmp_path, extra)
    with pytest.raises(UserError) as exc:
        process_settings(load_config(p))
    msg = str(exc.value)
    assert str(p) in msg and "\n" not in msg
    for f in fragments:
        assert f in msg, (f, msg)


def test_bad_mounting_and_the_documented_code_key(tmp_path):
    cfg = load_config(_write(tmp_path, ""))
    cfg["imu"]["mounting"] = [[1, 2]]
    with pytest.raises(UserError, match=r"\[imu\] mounting: expected \[roll, pitch, yaw\]"):
        process_settings(cfg)
    assert process_settings(load_config(_write(tmp_path, ""))).gnss.code == "iono-free"
    # [gnss] code is documented (docs/real-data.md): the key check accepts it
    assert process_settings(load_config(_write(tmp_path, "code = 'L1'\n"))).gnss.code == "L1"


def test_missing_files_are_named(tmp_path):
    cfg = load_config(_write(tmp_path, ""))
    with pytest.raises(UserError, match=r"\[imu\] file: file 'x.csv' not found \(tried relative to the configuration's"):
        read_inputs(cfg)
    with pytest.raises(UserError, match=r"no-such: no such processing configuration file, and not a shipped "
                                        r"processing configuration \(shipped: drive_0708-lc, walk-tc, walk-tc-gec\)"):
        resolve_config("no-such")


def test_observation_table_section_declarations(tmp_path):
    """[observations] (the table that replaces [gnss] ubx in mode 'tight') takes the table and
    time keys and its own; a bad declaration names the table and key."""
    from navsofe.io.observation_table import observation_table_spec

    p = _write(tmp_path, "[process]\nmode = 'tight'\n[observations]\ntable = 'obs.csv'\nsat_clock_units = 'm'\n"
                         "time_scale = 'utc'\ncolumns = {prn = 'svid'}\n")
    spec = observation_table_spec(config_table(load_config(p), "observations"))
    assert (spec.sat_clock_units, spec.time.scale, dict(spec.rename)) == ("m", "utc", {"prn": "svid"})
    for extra, frag in (("sat_frame = 'inertial'\n", "[observations] sat_frame"),
                        ("columns = {satx = 'x'}\n", "unknown column 'satx'"), ("bogus = 1\n", "bogus")):
        with pytest.raises(UserError) as exc:
            cfg = load_config(_write(tmp_path, "[observations]\ntable = 'obs.csv'\n" + extra))
            observation_table_spec(config_table(cfg, "observations"))
        assert frag in str(exc.value) and "\n" not in str(exc.value)
