"""The seed's §5.2.1 filter tuning as one sweep, and the table of docs/gps-ins.md §6.

The filter of ``gps-ins-static-filter-tuning`` (its own dynamics, equal to the truth) is retuned
over the atmospheric correlation time (50-1000 s) and the pseudorange R (250, 500, 1026 ft^2)
and evaluated against the untuned 115-state truth; the table gives the true sigma and the
filter's sigma after 30 minutes. Run: ``python examples/tuning_sweep.py [--out tuning.nc]
[--workers N]`` (about 5 min on two idle cores: every point is a mistuned 115 + 115-state run).
"""

from __future__ import annotations

import argparse

import navsofe
from navsofe.units import convert

TAUS = "50,100,200,500,1000 s"
RS = "250,500,1026 ft^2"
OUTPUTS = ("lat_error", "lon_error", "vel_east_error", "vel_north_error")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="tuning.nc")
    ap.add_argument("--plots", default="tuning")
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    ds = navsofe.sweep("gps-ins-static-filter-tuning",
                       {"filter.models[1].options.atm_tau": TAUS, "filter.R.pseudorange": RS},
                       workers=args.workers, out=args.out)
    from navsofe.plotting.sweep import plot_sweep

    plot_sweep(ds, args.plots, list(OUTPUTS))
    tau, r = "filter_models_1_options_atm_tau", "filter_R_pseudorange"
    print(f"t = {float(ds['time'][-1]):g} s; true sigma / filter sigma")
    print("| filter τ_atm [s] | filter R_PR [ft²] | lat | lon | v_E | v_N |")
    print("|---|---|---|---|---|---|")
    for i, t in enumerate(ds[tau].values):
        for j, rv in enumerate(ds[r].values):
            p = ds.isel({tau: i, r: j, "time": -1})
            cells = [f"{float(p['sigma_' + o]):.3g} / {float(p['sigma_filter_' + o]):.3g}" for o in OUTPUTS]
            print(f"| {t:g} | {convert(float(rv), 'm^2', 'ft^2'):.0f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
