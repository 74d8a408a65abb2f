"""Report-quality PNG plots of covariance and Monte Carlo results.

* ``sigma_<group>.png``: sigma against time per state group (true solid, filter dashed);
* ``mc_<group>.png``: Monte Carlo ensemble mean error with +-1 ensemble std, and the
  filter's +-sigma bounds;
* ``derived.png``: derived outputs (for example position errors in feet);
* ``residuals_<type>.png``: residuals per measurement type with their +-1 sigma.

A Monte Carlo file of one run (the seed's single-run mode, e.g. ``seed-4.4.3-static``) is
drawn as that run's errors and residuals against the filter's +-sigma, as the seed's figures.
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

MAX_PANELS = 9


def time_axis(t: np.ndarray) -> tuple[np.ndarray, str]:
    """Scale seconds to s, min or h for the axis label."""
    span = float(t[-1] - t[0]) if len(t) else 0.0
    if span > 3 * 3600:
        return t / 3600.0, "time [h]"
    if span > 20 * 60:
        return t / 60.0, "time [min]"
    return t, "time [s]"


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _grid(n: int) -> tuple[int, int]:
    cols = 1 if n == 1 else 2 if n <= 4 else 3
    return int(np.ceil(n / cols)), cols


def _groups(ds: xr.Dataset) -> dict[str, list[int]]:
    groups: dict[str, list[int]] = {}
    src = ds["state_group"].values if "state_group" in ds.coords else [
        str(n).rsplit(".", 1)[0] for n in ds["state"].values]
    for i, g in enumerate(src):
        groups.setdefault(str(g) or "states", []).append(i)
    return groups


def _figure(n: int, title: str):
    rows, cols = _grid(n)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.6 * rows + 0.6), squeeze=False, sharex=True)
    fig.suptitle(title, fontsize=11)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat)[:n]


def _decorate(axes, tlabel: str, tscale: float, stages: list, sigma: bool) -> None:
    """Time label on the bottom row, stage boundaries, log scale for sigmas spanning decades."""
    n = len(axes)
    cols = _grid(n)[1]
    for i, ax in enumerate(axes):
        if i >= n - cols:
            ax.set_xlabel(tlabel)
            ax.tick_params(labelbottom=True)
        for _name, start, _end in stages[1:]:
            ax.axvline(start / tscale, color="0.5", lw=0.8, ls="-.")
        if sigma:
            lines = [ln.get_ydata() for ln in ax.get_lines() if len(np.atleast_1d(ln.get_ydata())) > 2]
            vals = np.concatenate([np.asarray(v, float) for v in lines]) if lines else np.zeros(0)
            vals = vals[np.isfinite(vals)]
            if vals.size and vals.min() > 0 and vals.max() / vals.min() > 100:
                ax.set_yscale("log")


def _stages(ds: xr.Dataset) -> list:
    import json

    try:
        return [tuple(s) for s in json.loads(ds.attrs.get("stages", "[]"))]
    except (TypeError, ValueError):
        return []


def _finish(fig, path: Path, files: list[Path]) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    files.append(path)


def plot_results(ds: xr.Dataset, out_dir: str | Path) -> list[Path]:
    """Write all plots of a results Dataset.

    Parameters
    ----------
    ds : xarray.Dataset
        Covariance or Monte Carlo results (:mod:`navsofe.io.results`).
    out_dir : str or Path
        Folder for the PNG files (created).

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    mc = ds.attrs.get("mode") == "montecarlo" or "error_std" in ds
    one = mc and int(ds.attrs.get("runs", 0) or 0) == 1  # a single run (the seed's mode): its errors, no ensemble
    t, tlabel = time_axis(ds["time"].values)
    tscale = float(ds["time"].values[-1] / t[-1]) if len(t) and t[-1] else 1.0
    stages = _stages(ds)
    names = [str(s) for s in ds["state"].values]
    units = [str(u) for u in ds["state_units"].values]
    scen = ds.attrs.get("scenario", "")
    for group, idx in _groups(ds).items():
        for part, chunk in enumerate(idx[i:i + MAX_PANELS] for i in range(0, len(idx), MAX_PANELS)):
            suffix = f"_{part + 1}" if len(idx) > MAX_PANELS else ""
            if mc:
                fig, axes = _figure(len(chunk), f"{scen}: Monte Carlo errors, {group} ({ds.attrs.get('runs', '')} runs)")
                for ax, i in zip(axes, chunk, strict=False):
                    m = ds["error_mean"].values[:, i]
                    s = ds["error_std"].values[:, i]
                    f = ds["sigma_filter"].values[:, i]
                    ax.plot(t, m, color="C0", lw=1.2, label="error (one run)" if one else "mean error")
                    if not one:
                        ax.plot(t, m + s, color="C0", lw=0.8, ls=":", label="mean ± ensemble std")
                        ax.plot(t, m - s, color="C0", lw=0.8, ls=":")
                    ax.plot(t, f, color="C3", lw=1.0, ls="--", label="± filter σ")
                    ax.plot(t, -f, color="C3", lw=1.0, ls="--")
                    ax.set_title(names[i], fontsize=9)
                    ax.set_ylabel(units[i], fontsize=8)
                    ax.grid(alpha=0.3)
                axes[0].legend(fontsize=7)
                _decorate(axes, tlabel, tscale, stages, sigma=False)
                _finish(fig, out / f"mc_{_safe(group)}{suffix}.png", files)
            else:
                fig, axes = _figure(len(chunk), f"{scen}: 1σ, {group}")
                for ax, i in zip(axes, chunk, strict=False):
                    ax.plot(t, ds["sigma_true"].values[:, i], color="C0", lw=1.3, label="true σ")
                    ax.plot(t, ds["sigma_filter"].values[:, i], color="C3", lw=1.0, ls="--", label="filter σ")
                    ax.set_title(names[i], fontsize=9)
                    ax.set_ylabel(units[i], fontsize=8)
                    ax.grid(alpha=0.3)
                axes[0].legend(fontsize=7)
                _decorate(axes, tlabel, tscale, stages, sigma=True)
                _finish(fig, out / f"sigma_{_safe(group)}{suffix}.png", files)
    derived = sorted(k[len("sigma_filter_"):] for k in ds.data_vars if k.startswith("sigma_filter_"))
    if derived:
        for part in range(0, len(derived), MAX_PANELS):
            chunk = derived[part:part + MAX_PANELS]
            fig, axes = _figure(len(chunk), f"{scen}: navigation-frame errors")
            for ax, d in zip(axes, chunk, strict=False):
                unit = ds[f"sigma_filter_{d}"].attrs.get("units", "")
                if mc:
                    m = ds[f"mean_{d}"].values
                    s = ds[f"std_{d}"].values
                    ax.plot(t, m, color="C0", lw=1.2, label="error (one run)" if one else "mean error")
                    if not one:
                        ax.fill_between(t, m - s, m + s, color="C0", alpha=0.2, label="± ensemble std")
                    f = ds[f"sigma_filter_{d}"].values
                    ax.plot(t, f, color="C3", ls="--", lw=1.0, label="± filter σ")
                    ax.plot(t, -f, color="C3", ls="--", lw=1.0)
                else:
                    ax.plot(t, ds[f"sigma_{d}"].values, color="C0", lw=1.3, label="true σ")
                    ax.plot(t, ds[f"sigma_filter_{d}"].values, color="C3", ls="--", lw=1.0, label="filter σ")
                ax.set_title(d, fontsize=9)
                ax.set_ylabel(unit, fontsize=8)
                ax.grid(alpha=0.3)
            axes[0].legend(fontsize=7)
            _decorate(axes, tlabel, tscale, stages, sigma=not mc)
            _finish(fig, out / f"derived{'_' + str(part // MAX_PANELS + 1) if len(derived) > MAX_PANELS else ''}.png", files)
    if "update" in ds.dims and ds.sizes["update"]:
        types = ds["update_type"].values.astype(str)
        comps = ds["update_component"].values.astype(str)
        ut = ds["update_time"].values
        for ty in sorted(set(types.tolist())):
            sel = types == ty
            cl = sorted(set(comps[sel].tolist()))
            shown = cl[:MAX_PANELS]
            fig, axes = _figure(len(shown), f"{scen}: {ty} residuals")
            for ax, c in zip(axes, shown, strict=False):
                s2 = sel & (comps == c)
                tt = time_axis(ut)[0][s2] if len(ut) else ut
                sig = ds["residual_sigma"].values[s2]
                if mc:
                    m = ds["residual_mean"].values[s2]
                    sd = ds["residual_std"].values[s2]
                    if one:  # the seed's residual plots (Figures 4.2-4.3): the residuals and ± filter σ
                        ax.plot(tt, m, "-", lw=0.8, color="C0", label="residual (one run)")
                    else:
                        ax.plot(tt, m, ".", ms=2, color="C0", label="mean residual")
                        ax.plot(tt, sd, color="C0", lw=0.8, ls=":", label="ensemble std")
                        ax.plot(tt, -sd, color="C0", lw=0.8, ls=":")
                elif "residual_sigma_true" in ds:
                    ax.plot(tt, ds["residual_sigma_true"].values[s2], color="C0", lw=1.2, label="true σ")
                ax.plot(tt, sig, color="C3", lw=1.0, ls="--", label="± filter σ")
                ax.plot(tt, -sig, color="C3", lw=1.0, ls="--")
                finite = np.abs(sig[np.isfinite(sig)])
                if finite.size > 4:
                    typical = float(np.percentile(finite, 90))
                    if typical > 0 and finite.max() > 20 * typical:  # a huge first residual (P0)
                        ax.set_ylim(-3 * typical, 3 * typical)
                        ax.text(0.99, 0.97, "first epochs clipped", transform=ax.transAxes,
                                ha="right", va="top", fontsize=7, color="0.4")
                ax.set_title(c, fontsize=9)
                ax.grid(alpha=0.3)
            axes[0].legend(fontsize=7)
            _decorate(axes, time_axis(ut)[1], tscale, stages, sigma=False)
            _finish(fig, out / f"residuals_{_safe(ty)}.png", files)
    return files
