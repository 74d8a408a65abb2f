"""Benchmark: generate the 2-hour fighter-45n profile with 100 Hz ideal IMU increments.

Run: ``.venv/bin/python benchmarks/profile_generation.py [--rate HZ] [--repeat N]``.
Prints the wall-clock time of ``generate_profile`` (imports excluded; the first call is timed
separately since it pays one-off import costs) and of the strapdown closure run.
"""

from __future__ import annotations

import argparse
import os
import platform
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rate", type=float, default=1.0, help="trajectory output rate [Hz]")
    ap.add_argument("--imu-rate", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--strapdown", action="store_true", help="also time the closure run")
    args = ap.parse_args()

    t0 = time.perf_counter()
    import xarray  # noqa: F401

    from navsofe.trajectory.generator import generate_profile
    from navsofe.trajectory.strapdown import mechanize_trajectory

    t_import = time.perf_counter() - t0
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        ds = generate_profile("fighter-45n", rate=args.rate, imu_rate=args.imu_rate)
        times.append(time.perf_counter() - t0)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}")
    print(f"imports: {t_import:.2f} s")
    print(f"fighter-45n, {ds.attrs['duration_s']:.0f} s, trajectory {args.rate:g} Hz "
          f"({ds.sizes['time']} samples), IMU {args.imu_rate:g} Hz ({ds.sizes['time_imu']} "
          f"increments)")
    print("generate_profile: " + ", ".join(f"{t:.2f} s" for t in times)
          + f"  (best {min(times):.2f} s)")
    if args.strapdown:
        t0 = time.perf_counter()
        res = mechanize_trajectory(ds, vertical="reference")
        print(f"strapdown closure ({len(res.time) - 1} steps): {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
