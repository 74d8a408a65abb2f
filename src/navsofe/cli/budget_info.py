"""``navsofe info`` of a budget file: per derived output, the sources sorted by contribution."""

from __future__ import annotations

import numpy as np
import xarray as xr

from navsofe.errors import UserError


def print_budget(ds: xr.Dataset, at: list[float]) -> int:
    """Print, per derived output, a table at the last time and at each time of ``at`` [s]:
    source, sigma contribution (sqrt of its variance), share of the total variance."""
    from navsofe.io.budget import budget_names, budget_table

    t = ds["time"].values
    for x in at:
        if not np.isfinite(x) or x < t[0] - 1e-9 or x > t[-1] + 1e-9:
            raise UserError(f"--at {x:g}: outside the file's times {t[0]:g} .. {t[-1]:g} s")
    times = [None] + [float(x) for x in at]
    print(f"  {'sources':<22} {ds.sizes['source']}")
    for name in budget_names(ds):
        unit = ds[f"sigma_{name}"].attrs.get("units", "")
        for when in times:
            k = -1 if when is None else int(np.argmin(np.abs(t - when)))
            total = float(ds[f"sigma_{name}"].values[k])
            print(f"  {name} at t = {float(t[k]):g} s: sigma = {total:.6g} {unit} "
                  f"(filter {float(ds['sigma_filter_' + name].values[k]):.6g})")
            print(f"    {'source':<40} {'sigma [' + unit + ']':>16} {'share':>8}")
            for src, sig, share in budget_table(ds, name, None if when is None else float(t[k])):
                print(f"    {src:<40} {sig:>16.6g} {100 * share:>7.2f}%")
    return 0
