"""``navsofe plot FILE.nc``: PNG plots of a results file or a trajectory file."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="plot a results or trajectory file to PNG")
    p.add_argument("file", type=Path, help="a navsofe netCDF file (results or trajectory)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default: FILE's name without .nc)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from navsofe.io.results import read_results

    ds = read_results(args.file)
    out = args.out or args.file.with_suffix("")
    if ds.attrs.get("navsofe_kind") == "sweep":
        from navsofe.plotting.sweep import plot_sweep

        files = plot_sweep(ds, out)
    elif ds.attrs.get("navsofe_kind") == "solution":
        from navsofe.plotting.solution import plot_solution

        files = plot_solution(ds, out)
    elif "state" not in ds.coords and "lat" in ds:
        from navsofe.plotting.trajectory import plot_trajectory

        files = plot_trajectory(ds, out)
    elif "state" in ds.coords:
        from navsofe.plotting.results import plot_results

        files = plot_results(ds, out)
    else:
        from navsofe.errors import UserError

        raise UserError(f"{args.file}: neither a results, a trajectory nor a solution file")
    for f in files:
        print(f)
    return 0
