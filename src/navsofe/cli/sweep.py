"""``navsofe sweep SCENARIO --set KEY=V1,V2,...``: a scenario run over a grid of parameter values."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a scenario over a grid of parameter values",
                       description="Run a scenario at every combination of the --set values. KEY is a TOML path "
                                   "into the scenario file: time.step, measurements[pseudorange].R, "
                                   "filter.models[1].options.atm_tau (arrays of tables indexed from 0 or by "
                                   "name); values as in the file: --set 'filter.R.pseudorange=250,500,1026 ft^2'.")
    p.add_argument("scenario", help="scenario TOML file or shipped scenario name")
    p.add_argument("--set", dest="sets", action="append", required=True, metavar="KEY=V1,V2,...",
                   help="a swept key and its values (repeat for more keys; the grid is their product)")
    p.add_argument("--mode", choices=["covariance", "montecarlo"], help="analysis mode (default: the scenario's)")
    p.add_argument("--runs", type=int, help="Monte Carlo runs per point")
    p.add_argument("--seed", type=int, help="random seed (the same at every point)")
    p.add_argument("--batch", type=int, help="Monte Carlo runs per block")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, help="local worker processes (default: CPUs)")
    g.add_argument("--scheduler", help="Dask distributed scheduler address, e.g. tcp://host:8786")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep (the finished points)")
    p.add_argument("--out", type=Path, required=True, help="output netCDF file")
    p.add_argument("--plots", type=Path, metavar="DIR", help="also write the sweep plots into DIR")
    p.add_argument("--outputs", help="comma-separated outputs to plot (default: the derived outputs)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    import json

    from navsofe.errors import UserError
    from navsofe.runner.sweep import sweep
    from navsofe.scenarios.overrides import parse_assignment

    params: dict = {}
    for text in args.sets:
        key, values = parse_assignment(text)
        if key in params:
            raise UserError(f"--set {key}: given twice")
        params[key] = values
    ds = sweep(args.scenario, params, mode=args.mode, runs=args.runs, seed=args.seed, batch=args.batch,
               workers=args.workers, scheduler=args.scheduler, out=args.out, resume=args.resume,
               progress=False if args.no_progress else None)
    dims = ", ".join(f"{d}={ds.sizes[d]}" for d in json.loads(ds.attrs["sweep_dims"]))
    print(f"wrote {args.out} ({ds.attrs['sweep_points']} points: {dims}; {ds.attrs['run_time_s']:.2f} s)")
    if args.plots:
        from navsofe.plotting.sweep import plot_sweep

        outputs = [s.strip() for s in args.outputs.split(",")] if args.outputs else None
        files = plot_sweep(ds, args.plots, outputs)
        print(f"wrote {len(files)} plots to {args.plots}")
    return 0
