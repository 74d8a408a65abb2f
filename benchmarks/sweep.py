"""Benchmark: a parameter sweep against the same number of single runs.

``gps-ins-static`` (115 states, 38 min, covariance mode) over a 4 x 4 grid: the pseudorange
R (truth and filter) and the baro R, 16 points on 2 local workers (``navsofe.sweep``: every
point loaded and validated, then run, the Dataset assembled; no file written). ``single`` is
one ``navsofe.run`` of the scenario by name (loading included), the best of ``--repeat``
runs, in this process after a first warm-up run. A sweep that only ran its points one after
the other would give per_point_ratio about 1; two workers ideally 0.5. The CPU time of the
sweep's processes against a single run's is printed too: on a machine busy with other jobs the
wall-clock ratio measures the scheduler's share, the CPU ratio the sweep's own overhead.

Run: ``python benchmarks/sweep.py [--workers N] [--repeat N]``. The last line reads
``points=<n> sweep=<s> single=<s> per_point_ratio=<sweep/(n*single)>``.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import time

import navsofe

GRID = {"measurements[pseudorange].R": ["250 ft^2", "500 ft^2", "1026 ft^2", "2000 ft^2"],
        "measurements[baro].R": ["1e-4 ft^2", "1e-2 ft^2", "1 ft^2", "100 ft^2"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    navsofe.run("gps-ins-static", mode="covariance", progress=False)  # warm-up (kernels, almanac)
    singles, cpus = [], []
    for _ in range(args.repeat):
        t, c = time.perf_counter(), time.process_time()
        navsofe.run("gps-ins-static", mode="covariance", progress=False)
        singles.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    single = min(singles)
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t, c = time.perf_counter(), time.process_time()
    ds = navsofe.sweep("gps-ins-static", GRID, mode="covariance", workers=args.workers, progress=False)
    elapsed = time.perf_counter() - t
    parent_cpu = time.process_time() - c
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    child_cpu = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
    n = int(ds.attrs["sweep_points"])
    pr = ds["sigma_horizontal_error"] if "sigma_horizontal_error" in ds else None
    print(f"machine: {platform.machine()} {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")
    print(f"single runs: {', '.join(f'{s:.3f}' for s in singles)} s; sweep points' own run times: "
          f"{float(ds['point_run_time_s'].min()):.3f}..{float(ds['point_run_time_s'].max()):.3f} s")
    # CPU seconds do not depend on how busy the machine is: the sweep's work per point against a
    # single run's; on idle cores the wall-clock ratio approaches cpu_ratio / workers.
    cpu_ratio = (child_cpu + parent_cpu) / (n * min(cpus))
    print(f"cpu: single={min(cpus):.3f} s, sweep={child_cpu:.3f} s in the workers + {parent_cpu:.3f} s here; "
          f"cpu per point / single = {cpu_ratio:.3f}")
    if pr is not None:
        print(f"end-time true horizontal sigma over the grid: {float(pr.isel(time=-1).min()):.3f}.."
              f"{float(pr.isel(time=-1).max()):.3f} m")
    print(f"points={n} sweep={elapsed:.3f} single={single:.3f} per_point_ratio={elapsed / (n * single):.3f}")


if __name__ == "__main__":
    main()
