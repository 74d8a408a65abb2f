"""Time-varying models: the compiled many-step discretisation against the step-by-step reference.

Run: ``python benchmarks/time_varying.py [--mc]``. On ``ln93-fighter`` (the
93-state LN-93 along the 2-hour fighter-45n flight, F new at every 1 s step) it runs the
covariance analysis with ``discretization = "series"`` and with ``"expm"`` (the Van Loan
exponential per step) side by side, prints both run times and the largest relative difference
over every output (filter sigmas, derived outputs, residual sigmas), then the series run with
the step halved (0.5 s) against the 1 s run, then the same halving under the fourth- and
sixth-order Magnus rules (``time_rule``, docs/engine.md). ``--mc`` adds the 100-run Monte
Carlo. Last line (the default midpoint rule):
``series=<s> expm=<s> ratio=<expm/series> max_rel=<x> halved_rel=<x>``.
"""

from __future__ import annotations

import os
import platform
import sys
import time

import numpy as np

import navsofe
from navsofe.estimation.covariance import run_covariance


def _outputs(res) -> dict[str, np.ndarray]:
    out = {"sigma_filter": res.sigma_filter, "residual_sigma": res.residual_sigma}
    for name, (_unit, sig, _true) in res.derived.items():
        out[name] = sig
    return out


def max_rel(a, b) -> float:
    """Largest |a - b| / |b| over every output (entries where b = 0 must be 0 in a too)."""
    worst = 0.0
    for k, y in _outputs(b).items():
        x = _outputs(a)[k]
        d = np.abs(x - y)
        nz = y != 0
        if np.any(d[~nz] != 0):
            return float("inf")
        if nz.any():
            worst = max(worst, float(np.max(d[nz] / np.abs(y[nz]))))
    return worst


def covariance(sc, method: str, dt: float | None = None, rule: str = "midpoint"):
    p = sc.problem()
    p.discretization = method
    p.time_rule = rule
    if dt is not None:
        p.dt = dt
    t = time.perf_counter()
    res = run_covariance(p)
    return res, time.perf_counter() - t


def main() -> None:
    print(f"# {platform.machine()} {os.cpu_count()} CPUs, python {platform.python_version()}, "
          f"load {os.getloadavg()[0]:.1f}")
    navsofe.run("demo", mode="covariance", progress=False)  # numba cache
    sc = navsofe.load_scenario("ln93-fighter")
    covariance(sc, "series")  # loads the series kernel
    fast, t_fast = covariance(sc, "series")
    ref, t_ref = covariance(sc, "expm")
    rel = max_rel(fast, ref)
    print(f"ln93-fighter covariance  series {t_fast:7.2f} s  expm {t_ref:7.2f} s  max relative difference {rel:.2e}")
    half, t_half = covariance(sc, "series", dt=0.5)
    # the outputs at the same times: the 0.5 s run has every 1 s output time
    rel_half = max_rel(half, fast) if half.sigma_filter.shape == fast.sigma_filter.shape else float("nan")
    print(f"ln93-fighter step 0.5 s  series {t_half:7.2f} s  max relative difference to 1 s {rel_half:.2e}")
    for rule in ("magnus4", "magnus6"):
        one, t_one = covariance(sc, "series", rule=rule)
        two, t_two = covariance(sc, "series", dt=0.5, rule=rule)
        print(f"ln93-fighter {rule}: 1 s {t_one:7.2f} s, 0.5 s {t_two:7.2f} s, max relative difference "
              f"0.5 s / 1 s {max_rel(two, one):.2e}, 1 s to the midpoint rule {max_rel(one, fast):.2e}")
    if "--mc" in sys.argv:
        t = time.perf_counter()
        ds = navsofe.run(sc.copy(), mode="montecarlo", runs=100, progress=False)
        print(f"ln93-fighter Monte Carlo 100 runs (series) {time.perf_counter() - t:7.2f} s "
              f"(run_time_s {float(ds.attrs['run_time_s']):.2f})")
    print(f"series={t_fast:.3f} expm={t_ref:.3f} ratio={t_ref / t_fast:.1f} max_rel={rel:.1e} halved_rel={rel_half:.1e}")


if __name__ == "__main__":
    main()
