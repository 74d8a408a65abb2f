"""The architectures table of docs/architectures.md: every design against the same 115-state truth.

Run: ``python benchmarks/architectures.py [--static | --fighter] [names...]``. For each scenario of
:data:`SCENARIOS` that is shipped (others are skipped with a note), a covariance analysis; one
Markdown row: end-of-run true and filter sigma of latitude, longitude and altitude [ft],
horizontal velocity [ft/s] (root sum square of east and north) and azimuth [arcsec], the worst
ratio true/filter sigma of those five over the run after the alignment (t > 480 s), the filter's
state count (a cascade: receiver + INS filter) and the run time [s] (``run_time_s``; on a shared
machine give the load, ``uptime``, with the table). The last line is the time of each design
relative to the single filter of its trajectory: ``max cascade time ratio: static X, fighter Y``.
"""

from __future__ import annotations

import os
import platform
import sys

import numpy as np

import navsofe

#: (scenario, trajectory, design label). Add new designs here.
SCENARIOS = [
    ("gps-ins-static", "static", "single filter, 115 states"),
    ("gps-ins-static-1s", "static", "single filter, 115 states, GPS every 1 s"),
    ("gps-ins-static-reduced-nocode", "static", "single, code-loop states dropped"),
    ("gps-ins-static-reduced-los", "static", "single, LOS satellite states"),
    ("gps-ins-static-compact", "static", "single, compact"),
    ("gps-ins-cascaded-static", "static", "cascade, naive (R = receiver's P), 10 s"),
    ("gps-ins-cascaded-static-1s", "static", "cascade, naive, 1 s"),
    ("gps-ins-cascaded-static-60s", "static", "cascade, naive, 60 s"),
    ("gps-ins-cascaded-static-inflated", "static", "cascade, inflated R (x4), 10 s"),
    ("gps-ins-cascaded-static-markov", "static", "cascade, Markov receiver errors, 10 s"),
    ("gps-ins-cascaded-static-outage", "static", "cascade, Markov, 60 s GPS outage"),
    ("gps-ins-fighter", "fighter", "single filter, 115 states"),
    ("gps-ins-fighter-1s", "fighter", "single filter, 115 states, GPS every 1 s"),
    ("gps-ins-fighter-reduced-nocode", "fighter", "single, code-loop states dropped"),
    ("gps-ins-fighter-reduced-los", "fighter", "single, LOS satellite states"),
    ("gps-ins-fighter-compact", "fighter", "single, compact"),
    ("gps-ins-cascaded-fighter", "fighter", "cascade, naive (R = receiver's P), 10 s"),
    ("gps-ins-cascaded-fighter-1s", "fighter", "cascade, naive, 1 s"),
    ("gps-ins-cascaded-fighter-60s", "fighter", "cascade, naive, 60 s"),
    ("gps-ins-cascaded-fighter-inflated", "fighter", "cascade, inflated R (x4), 10 s"),
    ("gps-ins-cascaded-fighter-markov", "fighter", "cascade, Markov receiver errors, 10 s"),
    ("gps-ins-cascaded-fighter-outage", "fighter", "cascade, Markov, 60 s GPS outage"),
]

QUANTITIES = ("lat_error", "lon_error", "alt_error", "velocity", "azimuth_error")
ALIGNMENT_END = 480.0


def _series(ds, kind: str, q: str) -> np.ndarray:
    """True (kind "") or filter (kind "filter_") sigma of quantity q over time."""
    if q == "velocity":
        e = ds[f"sigma_{kind}vel_east_error"].values
        n = ds[f"sigma_{kind}vel_north_error"].values
        return np.hypot(e, n)
    return ds[f"sigma_{kind}{q}"].values


def row(name: str, label: str) -> tuple[str, float, float]:
    """(Markdown row, run time [s], worst ratio) of one design's covariance analysis."""
    ds = navsofe.run(name, mode="covariance", progress=False)
    cells = [f"`{name}`", label]
    worst = 0.0
    sel = ds.time.values > ALIGNMENT_END
    for q in QUANTITIES:
        s_true, s_filt = _series(ds, "", q), _series(ds, "filter_", q)
        cells.append(f"{s_true[-1]:.3g} / {s_filt[-1]:.3g}")
        ok = sel & (s_filt > 0)
        worst = max(worst, float(np.max(s_true[ok] / s_filt[ok])))
    if "state_count_ins" in ds.attrs:
        n = f"{ds.attrs['state_count_receiver']} + {ds.attrs['state_count_ins']}"
    else:
        n = str(ds.sizes["state"])
    t = float(ds.attrs["run_time_s"])
    cells += [f"{worst:.2f}", n, f"{t:.1f}"]
    return "| " + " | ".join(cells) + " |", t, worst


def main(argv: list[str]) -> None:
    from navsofe.scenarios.loader import list_scenarios

    kinds = {a[2:] for a in argv if a.startswith("--")}
    only = {a for a in argv if not a.startswith("--")}
    known = {n for n, _ in list_scenarios()}
    print(f"# {platform.machine()} {os.cpu_count()} CPUs, python {platform.python_version()}, "
          f"load {os.getloadavg()[0]:.1f}")
    navsofe.run("demo", mode="covariance", progress=False)  # warm-up (numba cache)
    print("| scenario | design | lat ft true / filter | lon ft | alt ft | vel ft/s | azimuth arcsec | "
          "worst true/filter | states | run s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    base: dict[str, float] = {}
    ratio: dict[str, float] = {}
    for name, traj, label in SCENARIOS:
        if (kinds and traj not in kinds) or (only and name not in only):
            continue
        if name not in known:
            print(f"| `{name}` | {label} | not shipped | | | | | | | |")
            continue
        line, t, _w = row(name, label)
        print(line, flush=True)
        if name in ("gps-ins-static", "gps-ins-fighter"):
            base[traj] = t
        elif "cascaded" in name and traj in base:
            ratio[traj] = max(ratio.get(traj, 0.0), t / base[traj])
    print("max cascade time ratio: " + ", ".join(f"{k} {v:.2f}" for k, v in ratio.items()))


if __name__ == "__main__":
    main(sys.argv[1:])
