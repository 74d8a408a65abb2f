"""Odometry + GNSS without an IMU (navsofe.ins.dead_reckoning, mode "odometry") on a known path.

The truth: a level drive (speed 8-12 m/s, two turns) integrated at 500 Hz; the odometer reads
its speed 2 % high and its yaw rate with a 0.3 deg/s bias, with white noise, at 10 Hz; GNSS
fixes at 1 Hz with 0.3 m / 0.05 m/s noise, withheld for 30 s. The filter must recover the
scale factor and the bias, keep the error bounded in the outage (and inside its own sigma),
and its innovations must be consistent (normalised RMS about 1).
"""

import numpy as np
import pytest
import xarray as xr
from synthetic_runs import T0, settings

from navsofe import earth
from navsofe.errors import UserError
from navsofe.gpstime import gps_seconds_to_datetime64
from navsofe.ins.pipeline import ProcessInput, process
from navsofe.ins.settings import OdometrySettings, OutageSettings

K, B = 0.02, np.deg2rad(0.3)  # odometer scale error, yaw-rate bias [rad/s]
SV, SW = 0.02, 0.002  # odometer noise per 10-Hz sample: speed [m/s], yaw rate [rad/s]


def _truth(T: float = 150.0):
    dt = 2e-3
    t = np.arange(0.0, T + dt / 2, dt)
    v = 10.0 + 2.0 * np.sin(2 * np.pi * t / 60.0)
    w = np.where((t > 20) & (t < 35), 0.1, 0.0) + np.where((t > 70) & (t < 90), -0.08, 0.0)
    psi = np.deg2rad(30.0) + np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dt)])
    ds = np.concatenate([[0.0], 0.5 * (v[1:] + v[:-1]) * dt])
    pm = np.concatenate([[psi[0]], 0.5 * (psi[1:] + psi[:-1])])
    e, n = np.cumsum(ds * np.sin(pm)), np.cumsum(ds * np.cos(pm))
    lat, lon, alt = earth.llh_offset(np.deg2rad(45.0), np.deg2rad(2.0), 100.0, np.stack([e, n, 0 * e], axis=1))
    return t, v, w, psi, lat, lon, alt


@pytest.fixture(scope="module")
def run():
    t, v, w, psi, lat, lon, alt = _truth()
    rng = np.random.default_rng(11)
    io = np.arange(0, len(t), 50)  # 10 Hz
    odo = xr.Dataset({"t_gps": ("time", T0 + t[io]),
                      "speed": ("time", (1 + K) * v[io] + rng.normal(size=len(io)) * SV),
                      "yaw_rate": ("time", w[io] + B + rng.normal(size=len(io)) * SW)})
    ig = np.arange(0, len(t), 500)  # 1 Hz
    m = len(ig)
    noise = rng.normal(size=(m, 3)) * [0.3, 0.3, 0.5]
    la, lo, al = earth.llh_offset(lat[ig], lon[ig], alt[ig], noise)
    ve = v[ig] * np.sin(psi[ig]) + rng.normal(size=m) * 0.05
    vn = v[ig] * np.cos(psi[ig]) + rng.normal(size=m) * 0.05
    c = {k: ("time", np.full(m, s)) for k, s in (("sde", 0.3), ("sdn", 0.3), ("sdu", 0.5), ("sdve", 0.05),
                                                 ("sdvn", 0.05), ("sdvu", 0.05))}
    fixes = xr.Dataset({"lat": ("time", la), "lon": ("time", lo), "height": ("time", al), "ve": ("time", ve),
                        "vn": ("time", vn), "vu": ("time", rng.normal(size=m) * 0.05), **c,
                        "q": ("time", np.ones(m, dtype=int))}, coords={"time": gps_seconds_to_datetime64(T0 + t[ig])})
    return (t, lat, lon), ProcessInput(None, fixes, odometry=odo)


def _settings(**kw):
    odo = OdometrySettings(enabled=True, speed_noise=SV * np.sqrt(0.1), yaw_rate_noise=SW * np.sqrt(0.1),
                           yaw_rate_bias_rw=1e-6, height_rw=0.1)
    return settings(mode="odometry", odometry=odo, **kw)


def _errors(truth, sol):
    t, lat, lon = truth
    i = np.searchsorted(t, sol["t"].values - 1e-9)
    d = earth.enu_offset(sol["lat"].values, sol["lon"].values, 100.0 + 0 * sol["t"].values, lat[i], lon[i],
                         100.0 + 0 * sol["t"].values)
    return np.hypot(d[:, 0], d[:, 1])


def test_dead_reckoning_follows_the_path_and_recovers_scale_and_bias(run):
    truth, data = run
    out = OutageSettings(enabled=True, start=100.0, duration=30.0, period=200.0, stop_before_end=5.0)
    res = process(data, _settings(outages=out))
    sol = res.solution
    assert sol.attrs["mode"] == "odometry" and res.outages == [(100.0, 130.0)]
    e = _errors(truth, sol)
    sig_h = np.hypot(sol["sigma_pos"].values[:, 0], sol["sigma_pos"].values[:, 1])
    gnss = sol["in_outage"].values == 0
    assert np.sqrt(np.mean(e[gnss] ** 2)) < 0.3  # fixes of 0.3 m per axis, smoothed by the dead reckoning
    # outage: 30 s of dead reckoning with the calibrated odometer: bounded and inside the filter's 3 sigma
    assert e[~gnss].max() < 3.0 and np.all(e[~gnss] < 3 * sig_h[~gnss] + 0.3), (e[~gnss].max(), sig_h[~gnss].max())
    k, sk = sol["odometer_scale"].values[-1], sol["sigma_odometer_scale"].values[-1]
    b, sb = sol["yaw_rate_bias"].values[-1], sol["sigma_yaw_rate_bias"].values[-1]
    assert abs(k - K) < 3 * sk and sk < 0.003, (k, sk)
    assert abs(b - B) < 3 * sb and sb < np.deg2rad(0.05), (np.rad2deg(b), np.rad2deg(sb))
    for kind in ("gnss_pos", "gnss_vel"):  # consistent innovations
        m = (sol["innov_kind"].values == kind) & (sol["innov_accepted"].values == 1)
        z = sol["innov_value"].values[m] / sol["innov_sigma"].values[m]
        assert 0.8 < np.sqrt(np.mean(z**2)) < 1.25, (kind, np.sqrt(np.mean(z**2)))


def test_dead_reckoning_user_errors(run):
    _, data = run
    with pytest.raises(UserError, match="needs an \\[odometry\\] table"):
        process(ProcessInput(None, data.fixes), _settings())
    no_yaw = data.odometry.assign(yaw_rate=data.odometry["yaw_rate"] * np.nan)
    with pytest.raises(UserError, match="yaw_rate"):
        process(ProcessInput(None, data.fixes, odometry=no_yaw), _settings())
    late = data.odometry.assign(t_gps=data.odometry["t_gps"] + 1e4)
    with pytest.raises(UserError, match="inside the odometry span"):
        process(ProcessInput(None, data.fixes, odometry=late), _settings())


def test_odometry_mode_from_tables_on_the_command_line(run, tmp_path, capsys):
    from navsofe.cli.main import main

    _, data = run
    f = data.fixes
    cols = {k: f[k].values for k in ("lat", "lon", "height", "sde", "sdn", "sdu", "ve", "vn", "vu", "sdve", "sdvn",
                                     "sdvu", "q")}
    tf = T0 + (f["time"].values - f["time"].values[0]) / np.timedelta64(1, "s")
    import pandas as pd

    pd.DataFrame({"time": tf, **cols}).iloc[:60].to_csv(tmp_path / "fixes.csv", index=False)
    o = data.odometry
    pd.DataFrame({"t": o["t_gps"].values, "kmh": o["speed"].values * 3.6,
                  "yaw": -np.rad2deg(o["yaw_rate"].values)}).iloc[:600].to_csv(tmp_path / "odo.csv", index=False)
    cfg = tmp_path / "dr.toml"
    base = ("[process]\nmode = 'odometry'\n[gnss]\ntable = 'fixes.csv'\nangle_units = 'rad'\n"
            "[odometry]\ntable = 'odo.csv'\ncolumns = {time = 't', speed = 'kmh', yaw_rate = 'yaw'}\n"
            "speed_units = 'km/h'\nyaw_rate_units = 'deg/s'\nyaw_rate_axis = 'up'\n")
    cfg.write_text(base)
    assert main(["process", str(cfg), "--out", str(tmp_path / "dr.nc")]) == 0
    out = capsys.readouterr().out
    assert "innovations gnss_pos" in out and "wrote" in out
    sol = xr.open_dataset(tmp_path / "dr.nc")
    assert sol.attrs["mode"] == "odometry" and abs(float(sol["odometer_scale"][-1]) - K) < 0.01
    sol.close()
    cfg.write_text(base.replace("[odometry]\n", "[odometry]\ntime_offset = '1e5 s'\n"))
    assert main(["process", str(cfg), "--out", str(tmp_path / "dr2.nc")]) == 2
    assert "inside the odometry span" in capsys.readouterr().err


class _Sats:
    """Satellites fixed in ECEF (their own clocks 1 us), the ``state(sv, t)`` interface."""

    def __init__(self, pos: dict):
        self.pos = pos

    def state(self, svs, t):
        from navsofe.gnss.ephemeris import SatState

        n = len(svs)
        return SatState(np.array([self.pos[s] for s in svs]), np.zeros((n, 3)), np.full(n, 1e-6), np.zeros(n),
                        np.zeros(n), np.ones(n, bool), np.full(n, -1))


def _pseudoranges(run):
    """Seven satellites fixed in ECEF around the start, pseudoranges (0.8 m noise, receiver clock
    150 m + 0.4 m/s t, Sagnac, troposphere) and range rates at the 1-Hz epochs of ``run``."""
    from navsofe.earth import C_LIGHT
    from navsofe.gnss.atmosphere import tropo_delay
    from navsofe.gnss.geometry import line_of_sight, sagnac_rotate
    from navsofe.gpstime import day_of_year

    (t, lat, lon), data = run
    r0 = earth.geodetic_to_ecef(lat[0], lon[0], 100.0)
    up = r0 / np.linalg.norm(r0)
    east = np.cross([0, 0, 1.0], up)
    east /= np.linalg.norm(east)
    north = np.cross(up, east)
    sats = {}
    for j, (az, el) in enumerate([(0, 70), (60, 35), (130, 50), (200, 25), (250, 60), (310, 30), (20, 15)]):
        a, e = np.deg2rad(az), np.deg2rad(el)
        d = np.cos(e) * (np.sin(a) * east + np.cos(a) * north) + np.sin(e) * up
        rho = -r0 @ d + np.sqrt((r0 @ d) ** 2 - r0 @ r0 + 26.56e6**2)  # to a 26,560-km orbit radius
        sats[f"G{j + 1:02d}"] = r0 + rho * d
    rng = np.random.default_rng(5)
    ig = np.arange(0, len(t), 500)
    svs = np.array(sorted(sats))
    pos = np.array([sats[s] for s in svs])
    epochs, rates = [], []
    for k in ig:
        r = earth.geodetic_to_ecef(lat[k], lon[k], 100.0)
        k1 = min(k + 1, len(t) - 1)
        k0 = k1 - 1
        v_rx = (earth.geodetic_to_ecef(lat[k1], lon[k1], 100.0) - earth.geodetic_to_ecef(lat[k0], lon[k0], 100.0)) / (
            t[k1] - t[k0])  # the receiver velocity (2-ms difference)
        tau = np.full(len(svs), 0.07)
        for _ in range(3):
            u, rr = line_of_sight(r, sagnac_rotate(pos, tau))
            tau = rr / C_LIGHT
        n_g = np.array([np.cos(lat[k]) * np.cos(lon[k]), np.cos(lat[k]) * np.sin(lon[k]), np.sin(lat[k])])
        el_g = np.arcsin(np.clip(u @ n_g, -1, 1))
        pr = rr + 150.0 + 0.4 * t[k] - C_LIGHT * 1e-6 + tropo_delay(el_g, lat[k], 100.0, day_of_year(T0 + t[k])) + \
            rng.normal(size=len(svs)) * 0.8
        epochs.append((svs, pr, np.full(len(svs), 0.8)))
        rates.append(-u @ v_rx + 0.4 + rng.normal(size=len(svs)) * 0.05)
    return ig, sats, epochs, rates


def test_dead_reckoning_with_pseudoranges_only(run):
    """Odometry + pseudoranges with given satellite positions, no fix at all: the clock states
    come in, the path, scale factor and bias are recovered and the code innovations are N(0, 1)."""
    from navsofe.ins.dead_reckoning import DeadReckoning, DrState

    (t, lat, lon), data = run
    o = data.odometry
    ig, sats, epochs, _ = _pseudoranges(run)
    dr = DeadReckoning(o["t_gps"].values - T0, o["speed"].values, o["yaw_rate"].values, SV * np.sqrt(0.1),
                       SW * np.sqrt(0.1), 0.1, 1e-6, clock_systems="G", clock_psd=(0.1, 0.01),
                       elevation_mask=np.deg2rad(5.0))
    s0 = DrState(0.0, *earth.llh_offset(lat[0], lon[0], 100.0, np.array([3.0, -2.0, 1.0])), np.deg2rad(32.0),
                 clk=np.array([0.0, 0.0]))
    P0 = np.diag([5.0, 5.0, 5.0, np.deg2rad(3.0), 0.05, np.deg2rad(0.5), 1e3, 10.0]) ** 2
    dr.run(s0, P0, t[ig], None, np.ones(len(ig), bool), pseudoranges=epochs, sats=_Sats(sats), t_ref=T0)
    st = [e[0] for e in dr.epochs]
    P = np.array([e[1] for e in dr.epochs])
    d = earth.enu_offset(np.array([x.lat for x in st]), np.array([x.lon for x in st]), 100.0, lat[ig], lon[ig],
                         100.0)
    eh = np.hypot(d[:, 0], d[:, 1])
    assert np.sqrt(np.mean(eh[20:] ** 2)) < 1.0 and eh[20:].max() < 2.5, (np.sqrt(np.mean(eh[20:] ** 2)), eh.max())
    k, sk = st[-1].scale, np.sqrt(P[-1, 4, 4])
    b, sb = st[-1].bias, np.sqrt(P[-1, 5, 5])
    assert abs(k - K) < 3 * sk and abs(b - B) < 3 * sb, (k, sk, np.rad2deg(b), np.rad2deg(sb))
    assert abs(st[-1].clk[0] - (150.0 + 0.4 * t[ig][-1])) < 3 * np.sqrt(P[-1, 6, 6]) + 1.0
    z = np.array([i.value / i.sigma for i in dr.innovations if i.kind == "pr" and i.accepted])
    assert len(z) > 1000 and 0.8 < np.sqrt(np.mean(z[70:] ** 2)) < 1.25, np.sqrt(np.mean(z**2))


def test_odometry_mode_with_an_observation_table(run, tmp_path):
    """The pipeline's mode "odometry" on an observation table (pseudoranges and range rates with
    the satellite positions given, navsofe.io.observation_table) and no fix."""
    import pandas as pd

    from navsofe.io.observation_table import read_observation_table
    from navsofe.scenarios.processing import run_process

    (t, lat, lon), data = run
    ig, sats, epochs, rates = _pseudoranges(run)
    rows = []
    for k, (svs, pr, sig), rr in zip(ig, epochs, rates, strict=True):
        for sv, p, q, r in zip(svs, pr, sig, rr, strict=True):
            x = sats[sv]
            rows.append({"time": T0 + t[k], "system": "G", "prn": int(sv[1:]), "pseudorange": p, "range_rate": r,
                         "sat_x": x[0], "sat_y": x[1], "sat_z": x[2], "sat_vx": 0.0, "sat_vy": 0.0, "sat_vz": 0.0,
                         "sat_clock": 1e-6, "sigma": q})
    obs = read_observation_table(pd.DataFrame(rows))
    res = process(ProcessInput(None, observations=obs, odometry=data.odometry), _settings())
    sol = res.solution
    # the same from a configuration: [observations] and [odometry] tables, no [imu], no fix
    pd.DataFrame(rows).to_csv(tmp_path / "obs.csv", index=False)
    o = data.odometry
    pd.DataFrame({"time": o["t_gps"].values, "speed": o["speed"].values,
                  "yaw_rate": o["yaw_rate"].values}).to_csv(tmp_path / "odo.csv", index=False)
    cfg = tmp_path / "pr.toml"
    cfg.write_text("[process]\nmode = 'odometry'\n[gnss]\n[observations]\ntable = 'obs.csv'\n[odometry]\n"
                   f"table = 'odo.csv'\nspeed_noise = {SV * np.sqrt(0.1)}\nyaw_rate_noise = {SW * np.sqrt(0.1)}\n"
                   "yaw_rate_bias_rw = 1e-6\nheight_rw = 0.1\n")
    again = run_process(cfg).solution
    assert np.allclose(again["lat"].values, sol["lat"].values, rtol=0, atol=1e-12)
    assert sol.attrs["gnss_input"] == "pseudoranges" and "clock_bias_G" in sol
    i = np.searchsorted(t, sol["t"].values - 1e-9)
    d = earth.enu_offset(sol["lat"].values, sol["lon"].values, 100.0, lat[i], lon[i], 100.0)
    eh = np.hypot(d[:, 0], d[:, 1])
    assert np.sqrt(np.mean(eh[20:] ** 2)) < 1.0, np.sqrt(np.mean(eh[20:] ** 2))
    assert abs(sol["odometer_scale"].values[-1] - K) < 3 * sol["sigma_odometer_scale"].values[-1]
    m = sol["innov_kind"].values == "pr"
    z = sol["innov_value"].values[m] / sol["innov_sigma"].values[m]
    assert 0.8 < np.sqrt(np.mean(z[70:] ** 2)) < 1.25
