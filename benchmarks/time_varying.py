"""Time-varying models: the compiled many-step discretisation against the step-by-step reference,
and what halving the step changes under each rule in time.

Run: ``python benchmarks/time_varying.py [--mc]``. On ``ln93-fighter`` (the 93-state LN-93
along the 2-hour fighter-45n flight, F new at every 1 s step) it runs the covariance analysis
with ``discretization = "series"`` and with ``"expm"`` (the Van Loan exponential per step)
side by side, prints both run times and the largest relative difference over every output
(filter sigmas, derived outputs, residual sigmas); then, for each rule in time (``time_rule``,
docs/engine.md: the midpoint default, the fourth- and sixth-order Magnus steps and the
sixth-order step on three sub-steps, and the adaptive rule: the midpoint rule on still steps,
three sixth-order sub-steps where F moves), the run at 1 s and at 0.5 s, their times and the
largest relative difference 0.5 s / 1 s with the output and time where it falls; for the
adaptive rule also its kernel against its ``"expm"`` reference and its share of moving steps.
``--mc`` adds the 100-run Monte Carlo (the midpoint rule, and the adaptive one: the scenario's). Last line:
the midpoint rule's numbers, then the accurate rule's, then the adaptive rule's:
``series=<s> expm=<s> ratio=<expm/series> max_rel=<x> halved_rel=<x> accurate=magnus6x3
accurate_s=<s> accurate_halved_rel=<x> adaptive_s=<s> adaptive_halved_rel=<x>
adaptive_expm_rel=<x> adaptive_ratio=<adaptive/series>``.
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


def worst_rel(a, b) -> tuple[float, str]:
    """Largest |a - b| / |b| over every output and where it falls ("output at t s"; entries
    where b = 0 must be 0 in a too)."""
    worst, where = 0.0, ""
    xa = _outputs(a)
    for k, y in _outputs(b).items():
        x = xa[k]
        if x.shape != y.shape:
            return float("nan"), f"{k}: shapes differ"
        d = np.abs(x - y)
        nz = y != 0
        if np.any(d[~nz] != 0):
            return float("inf"), k
        if nz.any():
            r = np.where(nz, d / np.where(nz, np.abs(y), 1.0), 0.0)
            i = np.unravel_index(int(np.argmax(r)), r.shape)
            if r[i] > worst:
                name = k
                if k == "sigma_filter" and getattr(b, "state_names", None) is not None:
                    name = str(b.state_names[i[1]])
                t = b.times[i[0]] if k != "residual_sigma" else float("nan")
                worst, where = float(r[i]), f"{name} at {t:.0f} s"
    return worst, where


def max_rel(a, b) -> float:
    """Largest |a - b| / |b| over every output (entries where b = 0 must be 0 in a too)."""
    return worst_rel(a, b)[0]


def moving_share(sc) -> float:
    """Share of the 1 s steps the adaptive rule takes as moving (three Magnus sub-steps)."""
    from navsofe.estimation import adaptive_rule
    from navsofe.estimation.problem import Prepared

    p = sc.problem()
    prep = Prepared(p)
    plan = np.array(prep.step_plan())
    dyn = p.truth.dynamics
    move, _mid = adaptive_rule.moving_mask(dyn, prep.st, plan, adaptive_rule.motion_scales(dyn, prep.st, plan))
    return float(move.mean())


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
    rel_half, at_half = worst_rel(half, fast)  # the 0.5 s run has every 1 s output time
    print(f"ln93-fighter midpoint: 1 s {t_fast:7.2f} s, 0.5 s {t_half:7.2f} s, halving changes "
          f"{rel_half:.1e} ({at_half})")
    acc = {}
    for rule in ("magnus4", "magnus6", "magnus6x3"):
        one, t_one = covariance(sc, "series", rule=rule)
        two, t_two = covariance(sc, "series", dt=0.5, rule=rule)
        rel_rule, at = worst_rel(two, one)
        acc[rule] = (t_one, rel_rule, one)
        print(f"ln93-fighter {rule}: 1 s {t_one:7.2f} s, 0.5 s {t_two:7.2f} s, halving changes {rel_rule:.1e} "
              f"({at}); 1 s to the midpoint rule {max_rel(one, fast):.1e}")
    ad, t_ad = covariance(sc, "series", rule="adaptive")
    ad2, t_ad2 = covariance(sc, "series", dt=0.5, rule="adaptive")
    ad_ref, t_ad_ref = covariance(sc, "expm", rule="adaptive")
    rel_ad, at_ad = worst_rel(ad2, ad)
    rel_ad_ref = max_rel(ad, ad_ref)
    print(f"ln93-fighter adaptive: 1 s {t_ad:7.2f} s, 0.5 s {t_ad2:7.2f} s, halving changes {rel_ad:.1e} ({at_ad}); "
          f"expm {t_ad_ref:7.2f} s, series/expm {rel_ad_ref:.1e}; to magnus6x3 {max_rel(ad, acc['magnus6x3'][2]):.1e}; "
          f"moving steps {moving_share(sc):.1%}")
    if "--mc" in sys.argv:
        for rule in ("midpoint", "adaptive"):
            s2 = sc.copy()
            s2.time_rule = rule
            t = time.perf_counter()
            ds = navsofe.run(s2, mode="montecarlo", runs=100, progress=False)
            print(f"ln93-fighter Monte Carlo 100 runs ({s2.time_rule}) {time.perf_counter() - t:7.2f} s "
                  f"(run_time_s {float(ds.attrs['run_time_s']):.2f})")
    t_acc, rel_acc = acc["magnus6x3"][:2]
    print(f"series={t_fast:.3f} expm={t_ref:.3f} ratio={t_ref / t_fast:.1f} max_rel={rel:.1e} halved_rel={rel_half:.1e} "
          f"accurate=magnus6x3 accurate_s={t_acc:.3f} accurate_halved_rel={rel_acc:.1e} adaptive_s={t_ad:.3f} "
          f"adaptive_halved_rel={rel_ad:.1e} adaptive_expm_rel={rel_ad_ref:.1e} adaptive_ratio={t_ad / t_fast:.2f}")


if __name__ == "__main__":
    main()
