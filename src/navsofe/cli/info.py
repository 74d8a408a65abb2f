"""``navsofe info FILE.nc``: a summary table of a results file."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="print a summary of a results file")
    p.add_argument("file", type=Path)
    p.add_argument("--states", default="*", help="shell pattern of states to list (default: all)")
    p.add_argument("--at", type=float, action="append", metavar="T",
                   help="budget files: also tabulate at the output time nearest T [s] (repeatable)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from navsofe.errors import UserError
    from navsofe.io.results import read_results

    ds = read_results(args.file)
    try:
        return _summary(args, ds)
    except (KeyError, IndexError, ValueError, TypeError) as exc:  # a netCDF file of another layout
        raise UserError(f"{args.file}: not a navsofe results file ({type(exc).__name__}: {exc})") from None


def _summary(args: argparse.Namespace, ds) -> int:
    import fnmatch

    import numpy as np

    a = ds.attrs
    print(f"{args.file}: {a.get('title', '')}")
    for key in ("scenario", "mode", "runs", "seed", "filter_update", "filter_precision", "filter_linearization",
                "run_time_s", "created", "machine", "navsofe_version"):
        if key in a:
            print(f"  {key:<22} {a[key]}")
    if "time" in ds.coords:
        t = ds["time"].values
        print(f"  {'time':<22} {t[0]:g} .. {t[-1]:g} s, {len(t)} outputs")
    if a.get("mode") == "budget":
        from navsofe.cli.budget_info import print_budget

        return print_budget(ds, args.at or [])
    if a.get("navsofe_kind") == "sweep":
        from navsofe.cli.sweep_info import print_sweep

        return print_sweep(ds)
    if "state" not in ds.coords:
        for name, var in ds.data_vars.items():
            print(f"  {name:<22} {var.dims} [{var.attrs.get('units', '')}]")
        return 0
    mc = a.get("mode") == "montecarlo"
    names = [str(s) for s in ds["state"].values]
    units = [str(u) for u in ds["state_units"].values]
    cols = ("sigma_filter", "error_std", "error_mean") if mc else ("sigma_filter", "sigma_true")
    head = f"  {'state':<28} {'unit':<10}" + "".join(f"{c + ' (end)':>20}" for c in cols)
    print(head)
    for i, (n, u) in enumerate(zip(names, units, strict=True)):
        if not fnmatch.fnmatchcase(n, args.states):
            continue
        vals = "".join(f"{float(ds[c].values[-1, i]):>20.6g}" for c in cols)
        print(f"  {n:<28} {u:<10}{vals}")
    derived = sorted({k[len('sigma_filter_'):] for k in ds.data_vars if k.startswith("sigma_filter_")})
    if derived:
        print("  derived outputs (end of run):")
        for d in derived:
            unit = ds[f"sigma_filter_{d}"].attrs.get("units", "")
            if mc:
                print(f"    {d:<26} {unit:<10} sigma_filter={float(ds['sigma_filter_' + d][-1]):.6g}"
                      f"  std={float(ds['std_' + d][-1]):.6g}  mean={float(ds['mean_' + d][-1]):.6g}")
            else:
                print(f"    {d:<26} {unit:<10} sigma_true={float(ds['sigma_' + d][-1]):.6g}"
                      f"  sigma_filter={float(ds['sigma_filter_' + d][-1]):.6g}")
    if "update" in ds.dims and ds.sizes["update"]:
        types = ds["update_type"].values
        print("  measurements:")
        for ty in sorted(set(types.tolist())):
            sel = types == ty
            rej = int(np.sum(ds["rejected"].values[sel]))
            print(f"    {ty:<26} {int(sel.sum())} scalar updates, {rej} rejected")
    return 0
