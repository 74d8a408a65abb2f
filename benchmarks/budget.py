"""Benchmark: the error budget of gps-ins-static with the default groups (docs/benchmarks.md, "Error budget").

Times (wall clock, imports excluded, on a loaded scenario, best of --repeat after one warm-up
call each): ``navsofe.budget(sc)`` (every source in one batched pass, the Dataset built) and
``navsofe.run(sc, mode="covariance")`` (the nominal covariance analysis, the Dataset built),
measured alternately in the same process (also their CPU time, which other jobs on a shared
machine disturb less than the wall clock). The last line reads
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
    tb, tc, cb, cc = [], [], [], []
    for _ in range(args.repeat):
        t, c = time.perf_counter(), time.process_time()
        ds = navsofe.budget(sc)
        tb.append(time.perf_counter() - t)
        cb.append(time.process_time() - c)
        t, c = time.perf_counter(), time.process_time()
        navsofe.run(sc, mode="covariance", progress=False)
        tc.append(time.perf_counter() - t)
        cc.append(time.process_time() - c)
    n = ds.sizes["source"]
    print(f"machine: {platform.machine()} {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    print(f"{args.scenario}: {n} sources, {ds.sizes['time']} outputs, {ds.sizes['state']} states")
    print(f"budget: best {min(tb):.3f} s, median {sorted(tb)[len(tb) // 2]:.3f} s")
    print(f"covariance: best {min(tc):.3f} s, median {sorted(tc)[len(tc) // 2]:.3f} s")
    print(f"CPU time (this process; less disturbed by other jobs): budget {min(cb):.3f} s, "
          f"covariance {min(cc):.3f} s, ratio {min(cb) / min(cc):.2f}")
    print(f"budget={min(tb):.3f} covariance={min(tc):.3f} sources={n} ratio={min(tb) / min(tc):.2f}")


if __name__ == "__main__":
    main()
