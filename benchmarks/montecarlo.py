"""Benchmark: Monte Carlo with MSOFE's full EKF against the linearised filter (issue 12 §1).

Times (wall clock, scenario loaded, one warm-up run excluded) of ``--runs`` Monte Carlo runs of
a scenario with ``linearization = "estimate"`` (the extended Kalman filter: per run, F, Phi and
Qd on the run's own trajectory, seed §4.4.1, and H at its estimate) and with ``"nominal"`` (one
gain sequence about the true trajectory), side by side in one process. The last line reads
``ekf=<s> nominal=<s> runs=<n> ratio=<ekf/nominal>``.

Run: ``.venv/bin/python benchmarks/montecarlo.py [--scenario gps-ins-static] [--runs 100]
[--workers 1] [--t-end SECONDS]`` (``ln93-fighter`` for the flight).
"""

from __future__ import annotations

import argparse
import os
import platform
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="gps-ins-static")
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--t-end", type=float, default=None, help="shorten the scenario [s]")
    ap.add_argument("--skip-nominal", action="store_true", help="time the EKF only (ratio: nan)")
    args = ap.parse_args()
    import navsofe

    sc = navsofe.load_scenario(args.scenario)
    if args.t_end is not None:
        sc.t_end = args.t_end
    batch = max(1, -(-args.runs // args.workers))
    times = {}
    for lin in ("estimate", "nominal"):
        if lin == "nominal" and args.skip_nominal:
            times[lin] = float("nan")
            continue
        sc.filter.linearization = lin
        navsofe.run(sc, mode="montecarlo", runs=2, batch=2, workers=1, progress=False)  # warm-up
        t = time.perf_counter()
        navsofe.run(sc, mode="montecarlo", runs=args.runs, batch=batch, workers=args.workers, progress=False)
        times[lin] = time.perf_counter() - t
        print(f"{args.scenario}: {args.runs} runs, linearization={lin}, workers={args.workers}: {times[lin]:.2f} s")
    print(f"machine: {platform.machine()} {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    ekf, nom = times["estimate"], times["nominal"]
    print(f"ekf={ekf:.2f} nominal={nom:.2f} runs={args.runs} ratio={ekf / nom:.2f}")


if __name__ == "__main__":
    main()
