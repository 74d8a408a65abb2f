"""Benchmark: the strapdown mechanisation against pyins's integrator on the same increments.

The 2-hour ``fighter-45n`` flight (trajectory and ideal increments at 100 Hz, 720,000
intervals) is mechanised from its first state:

* navsofe, ``strapdown(..., vertical="reference")`` (altitude and vertical velocity from the
  truth: the closure configuration of tests/trajectory/test_strapdown.py) and ``"free"``;
  best of ``--repeat`` after a warm-up call (numba's cached kernel loaded); the closure error
  (horizontal, against the generated truth) is printed for the reference-aided run;
* pyins (github.com/nmayorov/pyins, not on PyPI: ``pip install
  "pyins @ git+https://github.com/nmayorov/pyins"``), when importable:
  ``strapdown.compute_increments_from_imu`` (coning/sculling of the same increments, as
  navsofe's mechanisation does internally) and ``strapdown.Integrator(...).integrate``, free
  vertical (pyins has no reference-aided mode), best of ``--repeat``;
* inu 2.5 (PyPI, the bench extra), ``inu.mech`` with the height overridden by the reference
  (its aided mode; rate samples, first-order integration, a Python loop), on the first
  ``--inu-samples`` intervals: an installable peer, printed on its own line and, as
  ``installable peer: inu=<samples/s> ratio=<x>``, in the line before the last.

The last line reads ``navsofe=<samples/s> pyins=<samples/s> ratio=<x>`` (navsofe's reference-
aided rate; ``pyins=nan ratio=nan`` when pyins is not installed: no number is made up).

Run: ``.venv/bin/python benchmarks/strapdown.py [--repeat N] [--inu-samples N]``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import numpy as np

_CPU: list[float] = []  # the process CPU time of each _best call's best run [s]


def _best(fn, repeat: int) -> float:
    times, cpu = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    _CPU.append(min(cpu))
    return min(times)


def _initial(ds):
    d0 = ds.isel(time=0)
    return {k: float(d0[k]) for k in ("lat", "lon", "alt", "wander_angle", "roll", "pitch", "yaw", "heading",
                                      "vel_east", "vel_north", "vel_up")} | {"vel_t": d0["vel_t"].values}


def _pyins_rate(ds, dt: float, repeat: int) -> float | None:
    """pyins's integrator on the same increments [samples/s], or None when pyins is absent."""
    try:
        import pandas as pd
        from pyins import strapdown as ps
    except ImportError:
        return None
    s = _initial(ds)
    deg = 180.0 / math.pi
    n = ds.sizes["time_imu"]
    t = dt * np.arange(n + 1)
    # increment-type sensor: one "before" sample (zeros), then the n intervals (body x, y, z)
    imu = pd.DataFrame(np.vstack([np.zeros((1, 6)), np.hstack([ds["dtheta"].values, ds["dv"].values])]), index=t,
                       columns=["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"])
    pva = pd.Series({"lat": s["lat"] * deg, "lon": s["lon"] * deg, "alt": s["alt"], "VN": s["vel_north"],
                     "VE": s["vel_east"], "VD": -s["vel_up"], "roll": s["roll"] * deg, "pitch": s["pitch"] * deg,
                     "heading": s["heading"] * deg}, name=0.0)

    def run():
        inc = ps.compute_increments_from_imu(imu, "increment")
        ps.Integrator(pva, with_altitude=True).integrate(inc)

    return n / _best(run, repeat)


def _inu_rate(ds, dt: float, k: int) -> tuple[float, float] | None:
    """inu.mech on the first k intervals, height from the reference: (samples/s, horizontal
    error at the end [m]), or None when inu is absent."""
    try:
        import inu
    except ImportError:
        return None
    from navsofe import earth

    s = _initial(ds)
    w = ds["dtheta"].values[:k] / dt
    f = ds["dv"].values[:k] / dt
    llh0 = np.array([s["lat"], s["lon"], s["alt"]])
    vne0 = np.array([s["vel_north"], s["vel_east"], -s["vel_up"]])
    rpy0 = np.array([s["roll"], s["pitch"], s["heading"]])
    hae = ds["alt"].values[1:k + 1]
    t = time.perf_counter()
    llh, _, _ = inu.mech(f, w, llh0, vne0, rpy0, dt, hae_t=hae, show_progress=False)
    el = time.perf_counter() - t
    lat, lon = ds["lat"].values[k - 1], ds["lon"].values[k - 1]
    rm, rt = earth.meridian_radius(lat), earth.transverse_radius(lat)
    err = math.hypot((llh[-1, 0] - lat) * rm, (llh[-1, 1] - lon) * rt * math.cos(lat))
    return k / el, err


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--inu-samples", type=int, default=60_000, help="intervals given to inu.mech (0: skip)")
    args = ap.parse_args()

    from navsofe import earth
    from navsofe._numba import HAVE_NUMBA
    from navsofe.trajectory.generator import generate_profile
    from navsofe.trajectory.strapdown import mechanize_trajectory

    ds = generate_profile("fighter-45n", rate=100.0, imu_rate=100.0)
    n = ds.sizes["time_imu"]
    dt = float(ds["time_imu"].values[1] - ds["time_imu"].values[0])
    mechanize_trajectory(ds.isel(time=slice(0, 101), time_imu=slice(0, 100)), vertical="reference")  # warm-up
    res = {}
    t_ref = _best(lambda: res.setdefault("ref", mechanize_trajectory(ds, vertical="reference")), args.repeat)
    c_ref = _CPU[-1]
    t_free = _best(lambda: mechanize_trajectory(ds, vertical="free"), args.repeat)
    r = res["ref"]
    lat = ds["lat"].values
    herr = np.hypot((r.lat - lat) * (earth.meridian_radius(lat) + ds["alt"].values),
                    (r.lon - ds["lon"].values) * (earth.transverse_radius(lat) + ds["alt"].values) * np.cos(lat))
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f}; numba {'on' if HAVE_NUMBA else 'off (NAVSOFE_NO_NUMBA)'}")
    print(f"fighter-45n: {n} increments at {1 / dt:g} Hz ({n * dt / 3600:.1f} h)")
    print(f"navsofe reference vertical: {t_ref:.3f} s = {n / t_ref:,.0f} samples/s; closure: horizontal error "
          f"max {herr.max():.3f} m, at the end {herr[-1]:.3f} m (limit 0.25 m); CPU time {c_ref:.3f} s = "
          f"{n / c_ref:,.0f} samples/s")
    print(f"navsofe free vertical:      {t_free:.3f} s = {n / t_free:,.0f} samples/s")
    if args.inu_samples:
        inu_r = _inu_rate(ds, dt, min(args.inu_samples, n))
        if inu_r is None:
            print("inu (PyPI peer): not installed (pip install -e '.[bench]')")
        else:
            print(f"inu {_version('inu')} mech (PyPI peer, height from the reference, first {min(args.inu_samples, n)} "
                  f"samples): {inu_r[0]:,.0f} samples/s; horizontal error there {inu_r[1]:.3f} m")
            print(f"installable peer: inu={inu_r[0]:.0f} ratio={n / t_ref / inu_r[0]:.1f}")
    py = _pyins_rate(ds, dt, args.repeat)
    nav = n / t_ref
    if py is None:
        print("pyins: not installed (github.com/nmayorov/pyins, not on PyPI; see docs/benchmarks.md): "
              "no peer number")
        print(f"navsofe={nav:.0f} pyins=nan ratio=nan")
    else:
        print(f"pyins {_version('pyins')} Integrator (free vertical): {py:,.0f} samples/s")
        print(f"navsofe={nav:.0f} pyins={py:.0f} ratio={nav / py:.2f}")


def _version(name: str) -> str:
    try:
        from importlib.metadata import version

        return version(name)
    except Exception:  # noqa: BLE001 - a version string is decoration only
        return "?"


if __name__ == "__main__":
    main()
