"""Error-budget plots: figures that other code (``navsofe report``) can embed.

* :func:`sandpile_figure`: the variance contributions of the sources stacked over time
  (ODTBX's "sandpile"), the largest sources named, the rest summed as "other";
* :func:`bar_figure`: the sigma contribution of every source at one time, sorted;
* :func:`plot_budget`: both for every derived output of a budget file, as PNGs.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from navsofe.io.budget import budget_names, budget_table  # noqa: E402
from navsofe.plotting.results import _safe, time_axis  # noqa: E402


def sandpile_figure(ds: xr.Dataset, name: str, top: int = 8):
    """Stacked variance contributions to ``name`` over time (a matplotlib Figure).

    The ``top`` sources with the largest peak contribution are drawn on their own (largest
    at the last time at the bottom), the rest as one "other" band; the true sigma^2 (their
    sum) is the top edge.
    """
    var = ds[f"budget_{name}"]
    vals = np.asarray(var.values, dtype=float)  # (time, source)
    labels = [str(s) for s in ds["source"].values]
    peak = np.argsort(-vals.max(axis=0), kind="stable")[:top]
    keep = [i for i in np.argsort(-vals[-1], kind="stable") if i in set(peak.tolist()) and np.any(vals[:, i] > 0)]
    rest = [i for i in range(len(labels)) if i not in keep]
    layers = [vals[:, i] for i in keep]
    names = [labels[i] for i in keep]
    if rest and np.any(vals[:, rest] > 0):
        layers.append(vals[:, rest].sum(axis=1))
        names.append(f"other ({len(rest)})")
    t, tlabel = time_axis(ds["time"].values)
    fig, ax = plt.subplots(figsize=(8.0, 4.2))
    if layers:
        ax.stackplot(t, np.clip(np.array(layers), 0.0, None), labels=names, alpha=0.85)
    ax.set_xlabel(tlabel)
    ax.set_ylabel(f"variance [{var.attrs.get('units', '')}]")
    ax.set_title(f"{ds.attrs.get('scenario', '')}: error budget of {name}", fontsize=10)
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def bar_figure(ds: xr.Dataset, name: str, time: float | None = None):
    """Sigma contribution (sqrt of each variance contribution) of every source to ``name``
    at ``time`` [s] (None: the last output), sorted, as a horizontal bar chart."""
    rows = [r for r in budget_table(ds, name, time) if r[1] > 0]
    k = -1 if time is None else int(np.argmin(np.abs(ds["time"].values - time)))
    unit = ds[f"sigma_{name}"].attrs.get("units", "")
    fig, ax = plt.subplots(figsize=(8.0, 0.8 + 0.28 * max(len(rows), 1)))
    y = np.arange(len(rows))[::-1]
    ax.barh(y, [r[1] for r in rows], color="tab:blue")
    ax.set_yticks(y, [f"{r[0]} ({100 * r[2]:.1f} %)" for r in rows], fontsize=7)
    ax.set_xlabel(f"sigma contribution [{unit}]")
    total = float(ds[f"sigma_{name}"].values[k])
    ax.set_title(f"{name} at t = {float(ds['time'].values[k]):g} s: sigma = {total:.4g} {unit}", fontsize=10)
    ax.grid(True, axis="x", alpha=0.3)
    fig.tight_layout()
    return fig


def plot_budget(ds: xr.Dataset, outdir: str | Path, names: list[str] | None = None) -> list[Path]:
    """Write ``budget_sandpile_<name>.png`` and ``budget_bars_<name>.png`` for each derived
    output (or ``names``) into ``outdir``; returns the files."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    files = []
    for name in names if names is not None else budget_names(ds):
        for kind, make in (("sandpile", sandpile_figure), ("bars", bar_figure)):
            fig = make(ds, name)
            path = outdir / f"budget_{kind}_{_safe(name)}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            files.append(path)
    return files
