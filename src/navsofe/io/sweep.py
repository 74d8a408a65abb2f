"""The layout of sweep files (``navsofe sweep``): swept dimensions and end-time sigma tables.

A sweep Dataset holds every output of a single run with one leading dimension per swept key;
its attributes ``sweep_keys`` and ``sweep_dims`` (JSON lists) name the keys and their
dimensions, and each dimension's coordinate carries ``toml_key`` and ``units`` (SI).
"""

from __future__ import annotations

import itertools
import json

import xarray as xr

from navsofe.errors import UserError


def sweep_dims(ds: xr.Dataset) -> list[str]:
    """The swept dimensions of a sweep Dataset (its ``sweep_dims`` attribute)."""
    if "sweep_dims" not in ds.attrs:
        raise UserError("not a sweep file (no sweep_dims attribute)")
    v = ds.attrs["sweep_dims"]
    return list(json.loads(v) if isinstance(v, str) else v)


def derived_names(ds: xr.Dataset) -> list[str]:
    """The derived outputs (``sigma_filter_<name>``) of a results or sweep Dataset."""
    return sorted(k[len("sigma_filter_"):] for k in ds.data_vars if k.startswith("sigma_filter_"))


def end_sigmas(ds: xr.Dataset, output: str) -> tuple[xr.DataArray, xr.DataArray, str]:
    """(true sigma, filter sigma, unit) of ``output`` (a derived output or a state) at the last
    time, over the swept dimensions; Monte Carlo: the ensemble std stands for the true sigma."""
    mc = "error_std" in ds
    last = {"time": -1}
    if f"sigma_filter_{output}" in ds:
        true = ds[f"std_{output}" if mc else f"sigma_{output}"].isel(last)
        filt = ds[f"sigma_filter_{output}"].isel(last)
        return true, filt, str(ds[f"sigma_filter_{output}"].attrs.get("units", ""))
    if "state" in ds.coords and output in [str(s) for s in ds["state"].values]:
        true = ds["error_std" if mc else "sigma_true"].isel(last).sel(state=output)
        filt = ds["sigma_filter"].isel(last).sel(state=output)
        return true, filt, str(ds["state_units"].sel(state=output).values)
    raise UserError(f"no output {output!r} in the sweep (derived outputs: {', '.join(derived_names(ds))})")


def _fmt(c: xr.DataArray, i: int) -> str:
    v = c.values[i]
    return f"{float(v):.6g}" if c.dtype.kind in "fiu" else str(v)


def end_sigma_table(ds: xr.Dataset, outputs: list[str] | None = None) -> tuple[list[str], list[list]]:
    """(header, rows): one row per point (grid order) with the swept values (SI) and, per output,
    the end-time true sigma (Monte Carlo: ensemble std) and filter sigma."""
    dims = sweep_dims(ds)
    outputs = outputs if outputs is not None else derived_names(ds)
    mc = "error_std" in ds
    coords = [ds[d] for d in dims]
    head = [f"{c.attrs.get('toml_key', c.name)} [{c.attrs.get('units', '')}]" for c in coords]
    sig = {}
    for o in outputs:
        tr, fi, unit = end_sigmas(ds, o)
        sig[o] = (tr, fi)
        head += [f"{o} {'std' if mc else 'true'} [{unit}]", f"{o} filter [{unit}]"]
    rows = []
    for idx in itertools.product(*[range(ds.sizes[d]) for d in dims]):
        sel = dict(zip(dims, idx, strict=True))
        row: list = [_fmt(c, i) for c, i in zip(coords, idx, strict=True)]
        for o in outputs:
            tr, fi = sig[o]
            row += [float(tr.isel(sel)), float(fi.isel(sel))]
        rows.append(row)
    return head, rows
