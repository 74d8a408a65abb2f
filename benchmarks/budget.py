"""Benchmark: the error budget of gps-ins-static with the default groups (docs/benchmarks.md, "Error budget").

Times (wall clock, imports excluded, on a loaded scenario, best of --repeat after one warm-up
call each): ``navsofe.budget(sc)`` (every source in one batched pass, the Dataset built) and
``navsofe.run(sc, mode="covariance")`` (the nominal covariance analysis, the Dataset built),
measured alternately in the same process. The last line reads
``budget=<s> covariance=<s> sources=<n> ratio=<budget/covariance>``.

Run: ``.venv/bin/python benchmarks/budget.py [--repeat N] [--scenario NAME]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--scenario", default="gps-ins-static")
    args = ap.parse_args()
    import navsofe

    sc = navsofe.load_scenario(args.scenario)
    ds = navsofe.budget(sc)  # warm-up: numba's on-disk kernel cache
    navsofe.run(sc, mode="covariance", progress=False)
    tb, tc = [], []
    for _ in range(args.repeat):
        t = time.perf_counter()
        ds = navsofe.budget(sc)
        tb.append(time.perf_counter() - t)
        t = time.perf_counter()
        navsofe.run(sc, mode="covariance", progress=False)
        tc.append(time.perf_counter() - t)
    n = ds.sizes["source"]
    print(f"machine: {platform.machine()} {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    print(f"{args.scenario}: {n} sources, {ds.sizes['time']} outputs, {ds.sizes['state']} states")
    print(f"budget: best {min(tb):.3f} s, median {sorted(tb)[len(tb) // 2]:.3f} s")
    print(f"covariance: best {min(tc):.3f} s, median {sorted(tc)[len(tc) // 2]:.3f} s")
    print(f"budget={min(tb):.3f} covariance={min(tc):.3f} sources={n} ratio={min(tb) / min(tc):.2f}")


if __name__ == "__main__":
    main()
