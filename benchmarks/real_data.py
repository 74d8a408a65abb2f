"""Benchmark: ``navsofe process drive_0708-lc`` end to end, beside peers on the same car data.

navsofe: the whole command ``navsofe process drive_0708-lc --out FILE.nc --pos FILE.pos
--summary FILE.json`` in-process -- reading the IMU log and the RTK fixes, alignment, the
forward filter over the GNSS epochs with the simulated outages, ZUPT/ZARU and NHC, the RTS
smoother, the evaluation against the RTK reference and the three output files -- best and
median of ``--repeat`` after one warm-up call (imports, numba's cached kernels), as IMU samples
per second of the log (54,859 samples). With ``--fresh`` also the shell command in a new
process (imports and cache loading included).

Peers, in the same run:

* pyins's feedback filter (``pyins.filters.run_feedback_filter``: github.com/nmayorov/pyins,
  not on PyPI: ``pip install "pyins @ git+https://github.com/nmayorov/pyins"``) on the same
  IMU samples (body axes, from navsofe's alignment epoch on), the same initial state, the RTK
  position and NED velocity fixes outside the outages and the same sensor model, covariance
  step 0.05 s: IMU samples per second of the filtered span. When pyins is not importable the
  benchmark says so and prints ``pyins=nan ratio=nan``;
* FilterPy (PyPI, ``KalmanFilter.predict``/``update``) and plain dense NumPy on the
  covariance work of this run alone: the 15-state prediction every 0.05 s and every vector
  update navsofe's filter made (the H and R it used), Joseph form, one BLAS thread -- the
  filter's covariance step without the strapdown, the measurement models, the smoother, the
  reading or the writing, as IMU samples per second.

* plain NumPy, the same filter: the same command with ``NAVSOFE_NO_NUMBA=1`` in a fresh process
  (navsofe's NumPy implementation of every compiled kernel: the per-epoch strapdown, error
  dynamics, discretisation and U-D updates as a NumPy program written without a compiler would
  do them; the same evaluation numbers to 1e-9 m), timed inside the process, imports excluded.

The line before the last reads ``plain-NumPy peer: numpy=<samples/s> ratio=<x>`` (wall clock,
side by side in this run); the last line ``navsofe=<samples/s> pyins=<samples/s> ratio=<x>``.

Run: ``.venv/bin/python benchmarks/real_data.py [--repeat N] [--fresh] [--no-numpy]``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

N_IMU = 54_859  # samples of imu_1934.csv (the first line is dropped, as the author's converter does)


def _navsofe(repeat: int, out: str) -> tuple[list[float], str]:
    from navsofe.cli.main import main as cli

    argv = ["process", "drive_0708-lc", "--out", f"{out}/car.nc", "--pos", f"{out}/car.pos", "--summary",
            f"{out}/car.json"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        cli(argv)  # warm-up
    times, cpu = [], []
    for _ in range(repeat):
        with contextlib.redirect_stdout(io.StringIO()):
            t, c = time.perf_counter(), time.process_time()
            cli(argv)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
    return times, cpu, buf.getvalue()


_NUMPY_PROBE = """
import contextlib, io, json, sys, time
from navsofe.cli.main import main
argv = json.loads(sys.argv[1])
t, c = time.perf_counter(), time.process_time()
with contextlib.redirect_stdout(io.StringIO()):
    main(argv)
print(json.dumps([time.perf_counter() - t, time.process_time() - c]))
"""


def _numpy_fallback(out: str) -> tuple[float, float]:
    """The same command with ``NAVSOFE_NO_NUMBA=1`` in a fresh process, timed inside it (imports
    excluded): navsofe's plain-NumPy implementation of the same filter. (wall, CPU) [s]."""
    import json

    argv = ["process", "drive_0708-lc", "--out", f"{out}/np.nc", "--pos", f"{out}/np.pos", "--summary",
            f"{out}/np.json"]
    env = dict(os.environ, NAVSOFE_NO_NUMBA="1")
    r = subprocess.run([sys.executable, "-c", _NUMPY_PROBE, json.dumps(argv)], env=env, check=True,
                       capture_output=True, text=True)
    wall, cpu = json.loads(r.stdout.strip().splitlines()[-1])
    return wall, cpu


def _recorded_run():
    """One navsofe run of the car data with every update's (H, R) recorded (the Python loop of
    IntegrationEngine.run, whose updates go through IntegrationEngine.update: the same numbers)."""
    from navsofe.ins import compiled_loop
    from navsofe.ins.integration import IntegrationEngine
    from navsofe.ins.pipeline import process
    from navsofe.scenarios.processing import load_config, process_settings, read_inputs

    updates = []
    orig = IntegrationEngine.update

    def update(self, kind, components, H, y, R, gate=None):
        updates.append((self.nav.t, np.atleast_2d(H).copy(), np.atleast_2d(R).copy(), np.asarray(y, float).copy()))
        return orig(self, kind, components, H, y, R, gate)

    cfg = load_config("drive_0708-lc")
    settings = process_settings(cfg)
    data = read_inputs(cfg, settings)
    codes = compiled_loop.source_codes
    IntegrationEngine.update = update
    compiled_loop.source_codes = lambda aiding: None
    try:
        res = process(data, settings)
    finally:
        IntegrationEngine.update = orig
        compiled_loop.source_codes = codes
    return res, data, settings, updates


def _transitions(res, settings):
    """(Phi, Qd) of each epoch's covariance sub-step (0.05 s), at the epoch's filtered state."""
    from navsofe.estimation.discretize import Structure, discretize
    from navsofe.ins.errorstate import error_dynamics

    eng = res.engine
    st = Structure.dense(eng.layout.n)
    out = []
    for prev, ep in zip(eng.epochs[:-1], eng.epochs[1:], strict=True):
        nav = prev.nav_plus
        c_bn = nav.c_bn
        F, Q = error_dynamics(eng.layout, eng.s.model, nav.lat, nav.alt, nav.vel_n, c_bn @ ep.f_b, c_bn,
                              ep.omega_b, ep.f_b)
        m = max(1, int(round((ep.t - prev.t) / settings.filter.cov_dt)))
        tr = discretize(F, Q, (ep.t - prev.t) / m, st)
        out.append((m, tr.phi(), tr.qd(), ep.t))
    return out


def _covariance_peers(res, settings, updates) -> dict:
    """FilterPy and dense NumPy on the run's covariance recursion [s]."""
    from threadpoolctl import threadpool_limits

    trans = _transitions(res, settings)
    by_t: dict[float, list] = {}
    for t, H, R, y in updates:
        by_t.setdefault(round(t, 6), []).append((H, R, y))
    n = res.engine.layout.n
    P0 = res.engine.epochs[0].P
    out = {"predictions": sum(m for m, *_ in trans), "updates": len(updates)}
    with threadpool_limits(1):
        try:
            from filterpy.kalman import KalmanFilter
        except ImportError:
            out["filterpy"] = None
        else:
            kf = KalmanFilter(dim_x=n, dim_z=3)
            kf.x = np.zeros(n)
            kf.P = P0.copy()
            t0 = time.perf_counter()
            for m, phi, qd, t in trans:
                for _ in range(m):
                    kf.predict(F=phi, Q=qd)
                for H, R, y in by_t.get(round(t, 6), ()):
                    kf.dim_z = len(y)
                    kf.update(y, R=R, H=H)
                kf.x[:] = 0.0  # feedback
            out["filterpy"] = time.perf_counter() - t0
        P = P0.copy()
        x = np.zeros(n)
        eye = np.eye(n)
        t0 = time.perf_counter()
        for m, phi, qd, t in trans:
            for _ in range(m):
                P = phi @ P @ phi.T + qd
            for H, R, y in by_t.get(round(t, 6), ()):
                S = H @ P @ H.T + R
                K = np.linalg.solve(S, H @ P).T
                x = x + K @ (y - H @ x)
                A = eye - K @ H
                P = A @ P @ A.T + K @ R @ K.T
            x[:] = 0.0
        out["dense"] = time.perf_counter() - t0
    return out


def _pyins(res, data, settings) -> tuple[float | None, str]:
    """pyins's feedback filter on the same data: (IMU samples/s, note), None when unavailable."""
    try:
        import pandas as pd
        from pyins import filters, inertial_sensor, measurements, strapdown
    except ImportError:
        return None, "not installed (github.com/nmayorov/pyins, not on PyPI; see docs/benchmarks.md)"
    try:
        from navsofe.analysis.evaluation import outage_mask
        from navsofe.gpstime import datetime64_to_gps_seconds

        eng = res.engine
        imu = eng.imu
        nav0, P0 = eng.epochs[0].nav_plus, eng.epochs[0].P
        t0 = nav0.t
        sel = imu.t >= t0
        deg = 180.0 / math.pi
        frame = pd.DataFrame(np.hstack([imu.gyro[sel], imu.accel[sel]]), index=imu.t[sel],
                             columns=["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"])
        roll, pitch, heading = nav0.euler()
        v = nav0.vel_n
        pva = pd.Series({"lat": nav0.lat * deg, "lon": nav0.lon * deg, "alt": nav0.alt, "VN": v[1], "VE": v[0],
                         "VD": -v[2], "roll": roll * deg, "pitch": pitch * deg, "heading": heading * deg},
                        name=float(frame.index[0]))
        fx = data.fixes
        t = datetime64_to_gps_seconds(fx["time"].values) - res.t_ref
        use = (t > t0) & (t <= imu.t[-1]) & (fx["q"].values <= settings.gnss.max_quality)
        if res.outages:
            use &= ~outage_mask(t, res.outages)
        pos = pd.DataFrame({"lat": np.rad2deg(fx["lat"].values[use]), "lon": np.rad2deg(fx["lon"].values[use]),
                            "alt": fx["height"].values[use]}, index=t[use])
        vel = pd.DataFrame({"VN": fx["vn"].values[use], "VE": fx["ve"].values[use], "VD": -fx["vu"].values[use]},
                           index=t[use])
        s = float(np.atleast_1d(settings.gnss.sigma_scale)[0])
        sd_p = s * float(np.median(np.sqrt(fx["sdn"].values[use] ** 2 + fx["sde"].values[use] ** 2 +
                                           fx["sdu"].values[use] ** 2) / math.sqrt(3)))
        sd_v = s * float(np.median(np.sqrt(fx["sdvn"].values[use] ** 2 + fx["sdve"].values[use] ** 2 +
                                           fx["sdvu"].values[use] ** 2) / math.sqrt(3)))
        lever = np.asarray(settings.gnss.lever_arm, dtype=float)
        m = eng.s.model
        gyro = inertial_sensor.EstimationModel(bias_sd=m.gyro.bias_sigma, noise=m.gyro.noise_density,
                                               bias_walk=m.gyro.bias_rw)
        accel = inertial_sensor.EstimationModel(bias_sd=m.accel.bias_sigma, noise=m.accel.noise_density,
                                                bias_walk=m.accel.bias_rw)
        sd = np.sqrt(np.diagonal(P0))
        meas = [measurements.Position(pos, sd_p, lever), measurements.NedVelocity(vel, sd_v, lever)]
        start = time.perf_counter()
        inc = strapdown.compute_increments_from_imu(frame, "rate")
        filters.run_feedback_filter(pva, float(np.max(sd[0:3])), float(np.max(sd[3:6])),
                                    float(np.max(sd[6:8])) * deg, float(sd[8]) * deg, inc, gyro, accel, meas,
                                    time_step=settings.filter.cov_dt)
        elapsed = time.perf_counter() - start
        return len(inc) / elapsed, f"{len(inc)} samples in {elapsed:.2f} s"
    except Exception as exc:  # noqa: BLE001 - report the peer's failure, never a made-up number
        return None, f"installed, but the run failed: {type(exc).__name__}: {exc}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--fresh", action="store_true", help="also time the shell command in a fresh process")
    ap.add_argument("--no-numpy", dest="numpy", action="store_false",
                    help="skip the plain-NumPy run of the same filter (about 30 s)")
    args = ap.parse_args()
    out = tempfile.mkdtemp()
    times, cpu, text = _navsofe(args.repeat, out)
    best, med = min(times), sorted(times)[len(times) // 2]
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(text.strip())
    print(f"navsofe process drive_0708-lc (in-process, end to end): best {best:.3f} s, median {med:.3f} s "
          f"= {N_IMU / best:,.0f} IMU samples/s (median {N_IMU / med:,.0f}); CPU time of the process best "
          f"{min(cpu):.3f} s = {N_IMU / min(cpu):,.0f} samples/s (the wall clock of an idle machine)")
    if args.fresh:
        exe = os.path.join(os.path.dirname(sys.executable), "navsofe")
        t = time.perf_counter()
        subprocess.run([exe, "process", "drive_0708-lc", "--out", f"{out}/f.nc", "--pos", f"{out}/f.pos"],
                       check=True, capture_output=True)
        print(f"shell command in a fresh process (imports, numba cache load): {time.perf_counter() - t:.2f} s")
    res, data, settings, updates = _recorded_run()
    cov = _covariance_peers(res, settings, updates)
    what = f"{cov['predictions']} predictions and {cov['updates']} vector updates"
    if cov["filterpy"] is None:
        print("FilterPy: not installed (pip install -e '.[bench]')")
    else:
        print(f"FilterPy KalmanFilter, covariance step alone ({what}): {cov['filterpy']:.2f} s "
              f"= {N_IMU / cov['filterpy']:,.0f} IMU samples/s")
    print(f"dense NumPy (Joseph), covariance step alone ({what}): {cov['dense']:.2f} s "
          f"= {N_IMU / cov['dense']:,.0f} IMU samples/s")
    py, note = _pyins(res, data, settings)
    nav = N_IMU / best
    if cov["filterpy"] is not None:
        fp = N_IMU / cov["filterpy"]
        print(f"FilterPy on the covariance step alone: filterpy={fp:.0f} ratio={nav / fp:.2f}")
    if args.numpy:
        wall, cpu_np = _numpy_fallback(out)
        print(f"plain NumPy, the same filter (NAVSOFE_NO_NUMBA=1, fresh process, imports excluded): {wall:.2f} s = "
              f"{N_IMU / wall:,.0f} samples/s; CPU {cpu_np:.2f} s = {N_IMU / cpu_np:,.0f} samples/s "
              f"(CPU ratio {cpu_np / min(cpu):.1f})")
        print(f"plain-NumPy peer: numpy={N_IMU / wall:.0f} ratio={nav * wall / N_IMU:.2f}")
    if py is None:
        print(f"pyins: {note}: no peer number")
        print(f"navsofe={nav:.0f} pyins=nan ratio=nan")
    else:
        print(f"pyins feedback filter (forward only, GNSS position + velocity): {note} = {py:,.0f} samples/s")
        print(f"navsofe={nav:.0f} pyins={py:.0f} ratio={nav / py:.2f}")


if __name__ == "__main__":
    main()
