"""``navsofe budget SCENARIO``: the error budget of a scenario by source."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("budget", help="error budget by source (initial errors, process noise, measurement noise)",
                       description="Split the true error covariance of a scenario into the contributions of its "
                                   "error sources, with the nominal filter's gains held fixed.")
    p.add_argument("scenario", help="scenario TOML file or shipped scenario name (see 'navsofe scenarios')")
    p.add_argument("--out", type=Path, help="output netCDF file (default: <scenario>-budget.nc)")
    p.add_argument("--plots", type=Path, metavar="DIR", help="also write sandpile and bar-chart PNGs into DIR")
    p.add_argument("--groups", type=Path, metavar="FILE",
                   help="TOML file with a [budget.groups] table regrouping the truth states by name patterns")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    import sys

    from navsofe.analysis.budget import budget
    from navsofe.io.budget import budget_names, budget_table
    from navsofe.scenarios.loader import load_scenario

    sc = load_scenario(args.scenario)
    out = args.out or Path(f"{sc.name}-budget.nc")
    bar = None
    tick = None
    if not args.no_progress and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=round(sc.t_end - sc.t0), unit="s", desc=f"{sc.name} budget", leave=False)
        last = [sc.t0]

        def tick(t: float) -> None:
            step = round(t - last[0])
            if step >= 1:
                bar.update(step)
                last[0] = t
    ds = budget(sc, groups=args.groups, out=out, progress=tick)
    if bar is not None:
        bar.close()
    print(f"wrote {out} ({ds.sizes['source']} sources, {ds.sizes['time']} outputs, {ds.attrs['run_time_s']:.3f} s)")
    names = budget_names(ds)
    if names:
        print(f"largest source at t = {float(ds['time'].values[-1]):g} s:")
        for name in names:
            src, sig, share = budget_table(ds, name)[0]
            unit = ds[f"sigma_{name}"].attrs.get("units", "")
            print(f"  {name:<18} {src:<36} {sig:10.4g} {unit:<8} {100 * share:5.1f} % of {float(ds['sigma_' + name][-1]):.4g} {unit}")
    if args.plots:
        from navsofe.plotting.budget import plot_budget

        files = plot_budget(ds, args.plots)
        print(f"wrote {len(files)} plots to {args.plots}")
    return 0
