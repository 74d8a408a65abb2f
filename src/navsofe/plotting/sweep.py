"""Plots of a sweep: end-time true and filter sigma of chosen outputs against each swept key.

``sweep_<dim>.png``: one panel per output; the swept key on the x axis, one colour per value
of the other keys (all combinations, up to 8 lines), the true sigma solid with dots and the
filter's sigma dashed. Where the dashed line lies below the solid one the filter is
over-confident: it believes it is better than it is.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from navsofe.io.sweep import derived_names, end_sigmas, sweep_dims  # noqa: E402

MAX_PANELS = 9
MAX_LINES = 8


def _label(ds: xr.Dataset, dim: str) -> str:
    c = ds[dim]
    unit = c.attrs.get("units", "")
    return f"{c.attrs.get('toml_key', dim)}" + (f" [{unit}]" if unit and unit != "1" else "")


def _values(ds: xr.Dataset, dim: str) -> tuple[np.ndarray, bool]:
    v = ds[dim].values
    numeric = v.dtype.kind in "fiu"
    return (v.astype(float) if numeric else np.arange(len(v))), numeric


def plot_sweep(ds: xr.Dataset, out_dir: str | Path, outputs: list[str] | None = None) -> list[Path]:
    """Write ``sweep_<dim>.png`` for every swept dimension; returns the files."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dims = sweep_dims(ds)
    outputs = outputs or derived_names(ds)[:MAX_PANELS]
    for o in outputs:
        end_sigmas(ds, o)  # a bad name fails before any figure
    mc = "error_std" in ds
    files = []
    for dim in dims:
        others = [d for d in dims if d != dim]
        combos = list(itertools.product(*[range(ds.sizes[d]) for d in others]))[:MAX_LINES]
        x, numeric = _values(ds, dim)
        n = len(outputs)
        cols = min(3, n)
        rows = int(np.ceil(n / cols))
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
        scen = ds.attrs.get("scenario", "")
        fig.suptitle(f"{scen}: end-time σ against {ds[dim].attrs.get('toml_key', dim)}"
                     + (" (Monte Carlo: ensemble std)" if mc else ""), fontsize=10)
        for ax, o in zip(axes.flat, outputs, strict=False):
            true, filt, unit = end_sigmas(ds, o)
            for j, combo in enumerate(combos):
                sel = dict(zip(others, combo, strict=True))
                t = true.isel(sel).transpose(dim).values
                f = filt.isel(sel).transpose(dim).values
                lab = ", ".join(f"{ds[d].attrs.get('toml_key', d).rsplit('.', 1)[-1]}={_fmt(ds[d].values[i])}"
                                for d, i in sel.items())
                color = f"C{j % 10}"
                ax.plot(x, t, "-o", ms=3, color=color, lw=1.3, label=(lab + ": " if lab else "") + "true σ")
                ax.plot(x, f, "--", color=color, lw=1.0, label=(lab + ": " if lab else "") + "filter σ")
            ax.set_title(o, fontsize=9)
            ax.set_ylabel(unit, fontsize=8)
            ax.set_xlabel(_label(ds, dim), fontsize=8)
            if numeric and np.all(x > 0) and x.max() / x.min() >= 10:
                ax.set_xscale("log")
            if not numeric:
                ax.set_xticks(x, [str(v) for v in ds[dim].values])
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        axes.flat[0].legend(fontsize=6)
        fig.tight_layout()
        path = out / f"sweep_{dim}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        files.append(path)
    return files


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float | np.floating) else str(v)
