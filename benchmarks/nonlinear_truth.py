"""Study: the EKF and the linearised filter against the nonlinear Monte Carlo truth (issue 12 §1).

The LN-93 8-minute gyrocompass alignment (``ln93-alignment``, velocity updates every 2 s) with
large initial errors in position (``--pos-nmi`` per horizontal axis) and azimuth (``--az-deg``;
the shipped 0.5 deg tilts), the truth's errors propagating on each run's own trajectory
(``[truth] dynamics = "nonlinear"``, LN-93 option ``attitude_terms``), ``--runs`` runs, for the
EKF (``linearization = "estimate"``, with its second-order terms against the nonlinear truth,
``second_order = "auto"``, and without them, ``"off"``) and the linearised filter
(``"nominal"``); the linear truth beside them for reference and for the cost. Per case: the fraction of output times at
which the ensemble NEES lies inside its two-sided 95% band (chi-square with runs x dof degrees
of freedom, divided by runs), the same after 240 s, the NEES at the end and the band, the
fraction of scalar updates whose NIS lies inside its band, and the wall time. The last line
reads ``ekf_inside=<fraction> nominal_inside=<fraction> runs=<n> nonlinear_cost=<t_nl/t_lin>``
(the NEES fractions against the nonlinear truth, the EKF's with its second-order terms; the
cost ratio of the EKF's runs, second-order terms included).

Run: ``.venv/bin/python benchmarks/nonlinear_truth.py [--runs 100] [--pos-nmi 1] [--az-deg 1]``;
``--no-attitude`` for MSOFE's trajectory dependence alone (position and velocity);
``--scenario gps-ins-static --shipped-p0`` for another LN-93 scenario with its own P0
(``--t-end`` to shorten it).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from scipy.stats import chi2


def consistency(mc, runs: int, late: float) -> tuple[float, float, float, float, float, float, float]:
    """(NEES inside at all times, after ``late``, NEES at the end, band's low and high end,
    NIS inside, largest NEES) of a Monte Carlo result."""
    dof = (mc["sigma_filter"].values > 0).sum(axis=1)
    nees, live = mc["nees_mean"].values, dof > 0
    lo, hi = chi2.ppf(0.025, dof * runs) / runs, chi2.ppf(0.975, dof * runs) / runs
    inside = (nees > lo) & (nees < hi)
    after = live & (mc["time"].values >= late)
    nis = mc["nis_mean"].values
    lo1, hi1 = chi2.ppf([0.025, 0.975], runs) / runs
    return (float(np.mean(inside[live])), float(np.mean(inside[after])), float(nees[-1]), float(lo[-1]),
            float(hi[-1]), float(np.mean((nis > lo1) & (nis < hi1))), float(nees[live].max()))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--pos-nmi", type=float, default=1.0)
    ap.add_argument("--az-deg", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=9)
    ap.add_argument("--no-attitude", action="store_true", help="LN-93 attitude_terms off")
    ap.add_argument("--scenario", default="ln93-alignment")
    ap.add_argument("--shipped-p0", action="store_true", help="keep the scenario's P0")
    ap.add_argument("--t-end", type=float, default=None, help="shorten the scenario [s]")
    args = ap.parse_args()
    import navsofe

    out, cost = {}, {}
    cases = [("linear", "estimate", "auto"), ("linear", "nominal", "auto"), ("nonlinear", "estimate", "auto"),
             ("nonlinear", "estimate", "off"), ("nonlinear", "nominal", "auto")]
    for truth, lin, so in cases:
        sc = navsofe.load_scenario(args.scenario)
        if args.t_end is not None:
            sc.t_end = args.t_end
        sc.truth_dynamics = truth
        for dyn in getattr(sc.truth.dynamics, "parts", [sc.truth.dynamics]):  # the filter shares them
            if not hasattr(dyn, "attitude_terms"):
                continue
            dyn.attitude_terms = truth == "nonlinear" and not args.no_attitude
            if not args.shipped_p0:
                dyn._P0[0, 0] = dyn._P0[1, 1] = (args.pos_nmi * 1852.0 / 6.378137e6) ** 2
                dyn._P0[5, 5] = np.deg2rad(args.az_deg) ** 2
        sc.filter.linearization = lin
        sc.filter.second_order = so
        t = time.perf_counter()
        mc = navsofe.run(sc, mode="montecarlo", runs=args.runs, seed=args.seed, batch=min(args.runs, 50),
                         workers=1, progress=False)
        cost[truth, lin, so] = time.perf_counter() - t
        out[truth, lin, so] = r = consistency(mc, args.runs, 240.0)
        name = lin if lin == "nominal" else ("estimate" if so == "auto" else "estimate, first order")
        print(f"truth={truth:9s} filter={name:8s}: NEES inside {r[0]:.3f} (after 240 s {r[1]:.3f}), "
              f"end {r[2]:.1f} in [{r[3]:.1f}, {r[4]:.1f}], max {r[6]:.1f}; NIS inside {r[5]:.3f}; "
              f"{cost[truth, lin, so]:.1f} s", flush=True)
    case = "shipped P0" if args.shipped_p0 else f"{args.pos_nmi} nmi, {args.az_deg} deg azimuth"
    print(f"case: {args.scenario}, {case}, attitude_terms={not args.no_attitude}, {args.runs} runs, seed {args.seed}")
    print(f"machine: {platform.machine()} {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    ratio = cost["nonlinear", "estimate", "auto"] / cost["linear", "estimate", "auto"]
    print(f"ekf_inside={out['nonlinear', 'estimate', 'auto'][0]:.2f} "
          f"nominal_inside={out['nonlinear', 'nominal', 'auto'][0]:.2f} "
          f"runs={args.runs} nonlinear_cost={ratio:.2f}")


if __name__ == "__main__":
    main()
