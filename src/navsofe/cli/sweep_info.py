"""``navsofe info SWEEP.nc``: the swept keys and the end-time sigma of every point."""

from __future__ import annotations

import json

import xarray as xr


def print_sweep(ds: xr.Dataset) -> int:
    """Print the swept keys (values, SI unit) and a table of end-time true / filter sigma of the
    derived outputs at every point; returns 0."""
    from navsofe.io.sweep import end_sigma_table, sweep_dims

    dims = sweep_dims(ds)
    print(f"  {'sweep':<22} {ds.attrs.get('sweep_points', '')} points on "
          f"{ds.attrs.get('sweep_workers', '')} workers")
    for d in dims:
        c = ds[d]
        given = json.loads(c.attrs.get("values_given", "[]"))
        print(f"  {c.attrs.get('toml_key', d):<22} {', '.join(given)}  (dimension {d} [{c.attrs.get('units', '')}])")
    head, rows = end_sigma_table(ds)
    if len(head) == len(dims):
        return 0
    print("  end-time sigma (true / filter) at every point:")
    width = [max(len(h), 10) for h in head]
    print("  " + "  ".join(f"{h:>{w}}" for h, w in zip(head, width, strict=True)))
    for r in rows:
        cells = [f"{v:>{w}}" if isinstance(v, str) else f"{v:>{w}.4g}" for v, w in zip(r, width, strict=True)]
        print("  " + "  ".join(cells))
    return 0
