"""Wall-clock times of shipped scenarios through the public API (what a user waits for).

Run: ``python benchmarks/scenarios.py [names...]``. Each line: scenario, its trajectory
(static, or a flight: time-varying F at every step), mode, runs, the engine's run time (``run_time_s``, after loading) and the load time (model construction,
trajectory generation). The first Monte Carlo or covariance call in a fresh environment
also compiles the numba kernel (cached on disk afterwards); a warm-up run is made first.
Then, for each flight, a line with its time beside its static counterpart's (the same models
on a static trajectory, ``STATIC_OF`` where the name does not say it) and their ratio.
``--rule RULE`` runs every scenario under that rule in time (``[time] rule``, e.g.
``adaptive``) instead of its own.

Every covariance analysis is repeated, every scenario alike, and the best of ``REPEATS`` (3)
runs, each from a freshly loaded scenario, is printed (``best of 3``): a single 0.35 s run
varies by about ±10 % on a shared VM, which is the whole margin of the ratios the issues set,
and a ratio of a repeated run to a single one would lean one way; a Monte Carlo study, long,
is timed once.
"""

from __future__ import annotations

import os
import platform
import sys
import time

import navsofe

#: (scenario, mode, runs, trajectory): the static scenarios and the flights beside them
CASES = [
    ("demo", "covariance", 1, "static"),
    ("demo", "montecarlo", 1000, "static"),
    ("ln93-alignment", "covariance", 1, "static"),
    ("ln93-static-nav", "covariance", 1, "static"),
    ("ln93-fighter", "covariance", 1, "flight"),
    ("ln93-fighter", "montecarlo", 100, "flight"),
    ("gps-ins-static", "covariance", 1, "static"),
    ("gps-ins-static", "montecarlo", 100, "static"),
    ("gps-ins-fighter", "covariance", 1, "flight"),
    ("gps-ins-fighter", "montecarlo", 100, "flight"),
    # reduced-order filters against the 115-state truth (issue 11 §1): under 2x gps-ins-static / -fighter
    ("gps-ins-static-reduced-nocode", "covariance", 1, "static"),
    ("gps-ins-static-reduced-los", "covariance", 1, "static"),
    ("gps-ins-static-compact", "covariance", 1, "static"),
    ("gps-ins-fighter-reduced-nocode", "covariance", 1, "flight"),
    ("gps-ins-fighter-reduced-los", "covariance", 1, "flight"),
    ("gps-ins-fighter-compact", "covariance", 1, "flight"),
    # the two-filter cascade (issue 11 §2): under 2x gps-ins-static / -fighter, every variant
    *[(f"gps-ins-cascaded-{traj}{variant}", "covariance", 1, kind)
      for traj, kind in (("static", "static"), ("fighter", "flight"))
      for variant in ("", "-1s", "-60s", "-inflated", "-markov", "-outage")],
]


#: the static counterpart of a flight whose name does not say it by "fighter" -> "static"
STATIC_OF = {"ln93-fighter": "ln93-static-nav"}

#: every covariance analysis is run REPEATS times, and the best is reported
REPEATS = 3


def main() -> None:
    args = sys.argv[1:]
    rule = None
    if "--rule" in args:
        i = args.index("--rule")
        rule = args[i + 1]
        del args[i:i + 2]
    only = set(args)
    from navsofe.scenarios.loader import list_scenarios

    known = {n for n, _ in list_scenarios()}
    print(f"# {platform.machine()} {os.cpu_count()} CPUs, python {platform.python_version()}")
    navsofe.run("demo", mode="covariance", progress=False)  # warm-up (numba cache)
    if "gps-ins-static-reduced-los" in known:  # the mismatched filters' joint kernel too: 20 s of a reduced filter
        from navsofe.estimation.covariance import run_covariance

        short = navsofe.load_scenario("gps-ins-static-reduced-los").problem()
        short.t_end = short.t0 + 20.0
        run_covariance(short)
    times: dict[tuple[str, str], float] = {}
    for name, mode, runs, kind in CASES:
        if name not in known or (only and name not in only):
            continue
        t = time.perf_counter()
        sc = navsofe.load_scenario(name)
        if rule is not None:
            sc.time_rule = rule
        t_load = time.perf_counter() - t
        ds = navsofe.run(sc, mode=mode, runs=runs, progress=False)
        best = float(ds.attrs["run_time_s"])
        note = ""
        if mode == "covariance":  # the best of REPEATS, every scenario alike
            for _ in range(REPEATS - 1):  # each from a freshly loaded scenario (no model caches carried over)
                again = navsofe.load_scenario(name)
                if rule is not None:
                    again.time_rule = rule
                best = min(best, float(navsofe.run(again, mode=mode, runs=runs, progress=False).attrs["run_time_s"]))
            note = f" (best of {REPEATS})"
        times[name, mode] = best
        print(f"{name:<34} {kind:<7} {mode:<11} runs={runs:<5} run_time_s={times[name, mode]:8.3f} "
              f"load_s={t_load:6.2f}{note}")
    # each flight beside its static counterpart (the same models on a static trajectory)
    for (name, mode), t_flight in times.items():
        if "fighter" not in name:
            continue
        static = STATIC_OF.get(name, name.replace("fighter", "static"))
        if (static, mode) in times:
            t_static = times[static, mode]
            print(f"# {mode:<11} flight {name} {t_flight:.3f} s beside static {static} {t_static:.3f} s "
                  f"(x{t_flight / t_static:.1f})")


if __name__ == "__main__":
    main()
