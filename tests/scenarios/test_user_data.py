"""Bring your own data (navsofe.scenarios.user_data): ``navsofe.process`` from DataFrames gives
the numbers of ``navsofe process`` on the same data written as CSV tables; a bad table is one
line, exit 2, naming the file and the column; and the evaluation against a separate reference
with a known lever arm and time offset recovers zero error.

The synthetic record is a PROFGEN ground profile (rest, accelerate, drive straight) turned into
ideal IMU rates plus white noise and GNSS fixes, as in tests/ins/test_pipeline.py, written the
way a user's logger might: IMU on UTC POSIX milliseconds, deg/s and g in FLU axes; fixes in
ECEF metres on GPST date-times.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import navsofe
from navsofe import earth
from navsofe.analysis.evaluation import solution_point
from navsofe.cli.main import main
from navsofe.errors import UserError
from navsofe.gpstime import GPS_EPOCH
from navsofe.ins.pipeline import ProcessResult
from navsofe.scenarios.user_data import config_from_mapping, evaluate_run
from navsofe.trajectory.generator import generate_plan
from navsofe.trajectory.profile import plan_profile

T0 = 1_300_000_000.0  # GPS seconds of the profile's t = 0 (2021: GPS - UTC = 18 s)
FLU = np.diag([1.0, -1.0, -1.0])
CONFIG = {
    "process": {"name": "byod"},
    "imu": {"gyro_noise": 2e-4, "accel_noise": 2e-3, "gyro_bias_sigma": "0.01 deg/s", "accel_bias_sigma": 0.02,
            "gyro_bias_rw": 1e-7, "accel_bias_rw": 1e-6, "time_scale": "utc", "time_units": "ms",
            "gyro_units": "deg/s", "accel_units": "g", "axes": "FLU", "columns": {"time": "posix_ms"}},
    "gnss": {"position": "ecef", "position_sigma": 0.02, "velocity_sigma": 0.02},
}


@pytest.fixture(scope="module")
def record():
    plan = plan_profile({"initial": {"lat": 45.0, "lon": 2.0, "alt": 100.0, "heading": 30.0},
                         "segment": [{"type": "hold", "duration": 12.0},
                                     {"type": "accelerate", "to_speed": 8.0, "rate": 1.0},
                                     {"type": "straight", "duration": 10.0}]})
    ds = generate_plan(plan, rate=1.0, imu_rate=100.0)
    ti = ds["time_imu"].values
    dt = float(ti[1] - ti[0])
    rng = np.random.default_rng(4)
    gyro = ds["dtheta"].values / dt + rng.normal(size=ds["dtheta"].shape) * 2e-4 / np.sqrt(dt)
    accel = ds["dv"].values / dt + rng.normal(size=ds["dv"].shape) * 2e-3 / np.sqrt(dt)
    posix_ms = np.round((T0 + ti - dt / 2 - 18.0 + 315964800.0) * 1e3).astype(np.int64)
    g, a = np.rad2deg(gyro @ FLU), accel @ FLU / 9.80665
    imu = pd.DataFrame({"posix_ms": posix_ms, **{f"gyro_{c}": g[:, j] for j, c in enumerate("xyz")},
                        **{f"accel_{c}": a[:, j] for j, c in enumerate("xyz")}})
    t = ds["time"].values
    r = earth.geodetic_to_ecef(ds["lat"].values, ds["lon"].values, ds["alt"].values)
    iso = [str(x) for x in GPS_EPOCH + np.round((T0 + t) * 1e9).astype(np.int64).astype("timedelta64[ns]")]
    gnss = pd.DataFrame({"time": iso, "ecef_x": r[:, 0], "ecef_y": r[:, 1], "ecef_z": r[:, 2],
                         "ve": ds["vel_east"].values, "vn": ds["vel_north"].values, "vu": ds["vel_up"].values})
    return imu, gnss


def _toml(cfg: dict) -> str:
    def val(v):
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + "}"
        return repr(v) if isinstance(v, str) else str(v)
    return "\n".join(f"[{name}]\n" + "\n".join(f"{k} = {val(v)}" for k, v in t.items()) for name, t in cfg.items())


def _files(tmp_path, record, imu_change=None) -> str:
    imu, gnss = record
    (imu_change(imu) if imu_change else imu).to_csv(tmp_path / "imu.csv", index=False, float_format="%.17g")
    gnss.to_csv(tmp_path / "gnss.csv", index=False, float_format="%.17g")
    cfg = {k: dict(v) for k, v in CONFIG.items()}
    cfg["imu"]["table"], cfg["gnss"]["table"] = "imu.csv", "gnss.csv"
    gnss[["time", "ecef_x", "ecef_y", "ecef_z"]].to_csv(tmp_path / "ref.csv", index=False, float_format="%.17g")
    cfg["reference"] = {"table": "ref.csv", "position": "ecef"}  # the error-free fixes as a separate file
    path = tmp_path / "byod.toml"
    path.write_text(_toml(cfg) + "\n")
    return str(path)


def test_process_from_dataframes_equals_the_file_based_run(tmp_path, record, capsys):
    cfg = _files(tmp_path, record)
    assert main(["process", cfg, "--out", str(tmp_path / "f.nc"), "--no-outages"]) == 0
    out = capsys.readouterr().out
    assert "over 17 epochs of ref.csv (of its 32: 15 outside the solution, 0 above max_quality)" in out, out
    run = navsofe.process({**CONFIG, "reference": {"position": "ecef"}}, imu=record[0], gnss=record[1], outages=False,
                          reference=pd.read_csv(tmp_path / "ref.csv"))
    with xr.open_dataset(tmp_path / "f.nc", engine="h5netcdf") as f:
        for k in ("lat_smoothed", "lon_smoothed", "alt_smoothed", "heading", "vel_east_smoothed", "accel_bias_smoothed", "t"):
            assert np.array_equal(f[k].values, run.solution[k].values), k
        assert f.attrs["eval_smoothed_horizontal_rms_m"] == run.summary["smoothed"]["horizontal_rms_m"]
    assert run.summary["smoothed"]["n_epochs"] == 17 and run.summary["smoothed"]["horizontal_rms_m"] < 0.05
    # the built-in evaluation against the fixes' RTK-fixed epochs: the same epochs, the same errors
    fixes = navsofe.process(CONFIG, imu=record[0], gnss=record[1], outages=False).summary["smoothed"]
    assert fixes["n_epochs"] == 17
    assert fixes["horizontal_rms_m"] == pytest.approx(run.summary["smoothed"]["horizontal_rms_m"], abs=1e-6)


@pytest.mark.parametrize(("change", "column"), [
    (lambda df: df.drop(columns=["gyro_z"]), "no column 'gyro_z'"),
    (lambda df: df.assign(posix_ms=df["posix_ms"].values[::-1]), "column 'posix_ms': row 2: time does not increase"),
])
def test_a_bad_table_exits_2_with_one_line_naming_file_and_column(tmp_path, record, capsys, change, column):
    cfg = _files(tmp_path, record, change)
    assert main(["process", cfg, "--out", str(tmp_path / "f.nc")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == err.splitlines()[0] and err.startswith(f"navsofe: error: imu.csv: {column}"), err


def test_a_bad_declaration_names_the_configuration_key(tmp_path, record):
    cfg = {k: dict(v) for k, v in CONFIG.items()}
    cfg["imu"]["gyro_units"] = "m/s"
    with pytest.raises(UserError, match=r"\[imu\] gyro_units: wrong unit"):
        navsofe.process(cfg, imu=record[0], gnss=record[1])
    cfg["imu"]["gyro_units"], cfg["imu"]["time_scale"] = "deg/s", "boot"
    with pytest.raises(UserError, match=r"\[imu\] boot_offset: needed"):
        navsofe.process(cfg, imu=record[0], gnss=record[1])
    cfg["imu"]["time_scale"] = "utc"
    del cfg["imu"]["accel_bias_sigma"], cfg["imu"]["accel_bias_rw"]  # a singular smoother, not a LinAlgError
    with pytest.raises(UserError, match=r"\[imu\] accel_bias_sigma: the accel bias has neither"):
        navsofe.process(cfg, imu=record[0], gnss=record[1])


def _solution(n: int = 61) -> xr.Dataset:
    """A turning track at 1 Hz: 10 m/s, heading 30 deg + 2 deg/s, pitched and rolled."""
    t = np.arange(n, dtype=float)
    hdg = np.deg2rad(30.0 + 2.0 * t)
    d = np.cumsum(np.stack([10 * np.sin(hdg), 10 * np.cos(hdg), 0.02 * t], axis=1), axis=0)
    lat, lon, alt = earth.llh_offset(np.full(n, np.deg2rad(45.0)), np.full(n, np.deg2rad(2.0)), np.full(n, 100.0), d)
    sol = xr.Dataset({"lat": ("time", lat), "lon": ("time", lon), "alt": ("time", alt),
                      "roll": ("time", np.full(n, 0.05)), "pitch": ("time", np.full(n, -0.03)),
                      "heading": ("time", np.angle(np.exp(1j * hdg)))}, coords={"t": ("time", t)})
    sol.attrs["lever_arm_b"] = [0.0, 0.0, 0.0]
    return sol


def _write_reference(path, utc, lat, lon, alt) -> None:
    if path.suffix == ".pos":  # an RTKLIB solution on UTC, Q = 1
        head = "%  UTC                   latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)\n"
        rows = [f"{str(u)[:10].replace('-', '/')} {str(u)[11:23]} {np.rad2deg(a):.11f} {np.rad2deg(b):.11f} "
                f"{h:.5f} 1 9 0.01 0.01 0.02" for u, a, b, h in zip(utc, lat, lon, alt, strict=True)]
        path.write_text("% program : test\n" + head + "\n".join(rows) + "\n")
    elif path.suffix == ".nc":  # a navsofe solution of another run: rad, "alt", datetime64 time
        xr.Dataset({"lat": ("time", lat), "lon": ("time", lon), "alt": ("time", alt)},
                   coords={"time": utc}).to_netcdf(path, engine="h5netcdf")
    else:
        pd.DataFrame({"time": [str(x) + "Z" for x in utc], "lat": np.rad2deg(lat), "lon": np.rad2deg(lon),
                      "height": alt}).to_parquet(path)


@pytest.mark.parametrize(("name", "key", "tol"), [("ref.parquet", "table", 1e-6), ("ref.pos", "pos", 1e-4),
                                                  ("ref.nc", "table", 1e-6)])
def test_separate_reference_with_lever_arm_and_time_offset_has_zero_error(tmp_path, name, key, tol):
    sol, t_ref = _solution(), T0 + 100.0
    lever, offset = np.array([1.2, -0.4, -0.9]), -0.35  # IMU -> reference point [m]; its clock lags
    lat, lon, alt, _ = solution_point(sol, sol["t"].values[::2], lever)
    # the reference's own (late) time stamps, exact in ns: GPST - 18 s = UTC
    ns = np.round((t_ref + sol["t"].values[::2] - 18.0) * 1e9).astype(np.int64) - round(offset * 1e9)
    utc = GPS_EPOCH + ns.astype("timedelta64[ns]")
    _write_reference(tmp_path / name, utc, lat, lon, alt)
    res = ProcessResult(sol, None, [], t_ref, {}, None)
    table = {key: str(tmp_path / name), "time_offset": f"{offset} s", "lever_arm": [f"{x} m" for x in lever]}
    if key == "table":
        table["time_scale"] = "utc"  # a .pos says its time scale in its header
    if name.endswith(".nc"):
        table.update(angle_units="rad", columns={"height": "alt"})
    cfg = config_from_mapping({"imu": {}, "reference": table})
    run = evaluate_run(cfg, res)
    s = run.summary["forward"]
    assert s["n_epochs"] == 31 and s["n_reference"] == 31 and s["n_outside_solution"] == 0
    assert s["horizontal_rms_m"] < tol and s["vertical_rms_m"] < tol
    assert run.solution.attrs["eval_forward_n_epochs"] == 31 and run.reference == name
    # undeclared, the offset and the lever arm show: errors of metres
    del cfg["reference"]["time_offset"], cfg["reference"]["lever_arm"]
    assert evaluate_run(cfg, res).summary["forward"]["horizontal_rms_m"] > 1.0
