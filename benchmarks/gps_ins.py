"""Benchmark: the 115-state GPS/INS scenario gps-ins-static (docs/benchmarks.md, "GPS/INS").

Times (wall clock, imports excluded): the whole command ``navsofe run gps-ins-static --mode
covariance --out FILE.nc`` run in-process (scenario loading, the analysis, the netCDF file;
best and median of --repeat after one warm-up call that loads numba's cached kernels), loading
the scenario alone (trajectory, LN-93 terms, channel selection), the covariance analysis on a
loaded scenario, 100 Monte Carlo runs with the shipped linearised filter on 1 and 2 workers
and, with --ekf, with the per-run EKF. The last line reads
``cli=<s> covariance=<s> mc100_nominal=<s> [mc100_ekf=<s>]``.

Run: ``.venv/bin/python benchmarks/gps_ins.py [--repeat N] [--ekf]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--ekf", action="store_true", help="also time 100 runs of the per-run EKF")
    args = ap.parse_args()
    t = time.perf_counter()
    import navsofe

    t_imp = time.perf_counter() - t
    import tempfile

    from navsofe.cli.main import main as cli

    out = os.path.join(tempfile.mkdtemp(), "cov.nc")
    argv = ["run", "gps-ins-static", "--mode", "covariance", "--out", out, "--no-progress"]
    cli(argv)  # warm-up: numba's on-disk kernel cache, matplotlib-free imports
    t_cli = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        cli(argv)
        t_cli.append(time.perf_counter() - t)
    t = time.perf_counter()
    sc = navsofe.load_scenario("gps-ins-static")
    t_load = time.perf_counter() - t
    navsofe.run(sc, mode="covariance", progress=False)  # warm-up (numba kernel, caches)
    cov = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        navsofe.run(sc, mode="covariance", progress=False)
        cov.append(time.perf_counter() - t)
    print(f"machine: {platform.machine()} {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    print(f"import navsofe: {t_imp:.2f} s; load scenario: {t_load:.2f} s")
    print(f"navsofe run gps-ins-static --mode covariance --out FILE.nc (in-process): best {min(t_cli):.3f} s, "
          f"median {sorted(t_cli)[len(t_cli) // 2]:.3f} s")
    print(f"covariance (115 states, 2280 s, 1140 events): best {min(cov):.3f} s, median {sorted(cov)[len(cov) // 2]:.3f} s")
    res = {}
    for lin, workers in (("nominal", 1), ("nominal", 2)) + ((("estimate", 1), ("estimate", 2)) if args.ekf else ()):
        sc.filter.linearization = lin
        t = time.perf_counter()
        navsofe.run(sc, mode="montecarlo", runs=100, batch=100 // workers, workers=workers, progress=False)
        dt = time.perf_counter() - t
        res.setdefault(lin, dt)
        res[lin] = min(res[lin], dt)
        print(f"montecarlo 100 runs, linearization={lin}, workers={workers}: {dt:.2f} s")
    line = f"cli={min(t_cli):.3f} covariance={min(cov):.3f} mc100_nominal={res['nominal']:.2f}"
    if "estimate" in res:
        line += f" mc100_ekf={res['estimate']:.2f}"
    print(line)


if __name__ == "__main__":
    main()
