"""Plots of GNSS results: per-satellite pseudorange diagnostics (seed Figure 5.1) and SPP errors.

The functions return a :class:`matplotlib.figure.Figure` and never call ``show``; use a
non-interactive backend (``matplotlib.use("Agg")``) in scripts.
"""

from __future__ import annotations

import numpy as np
import xarray as xr


def _minutes(times: np.ndarray) -> np.ndarray:
    t = np.asarray(times, dtype="datetime64[ns]")
    return (t - t[0]).astype("timedelta64[ns]").astype(np.int64) * 1e-9 / 60.0


def plot_pseudorange_diagnostics(diag: xr.Dataset, svs: list[str] | None = None, *, detrended: bool = False,
                                 ncols: int = 3, title: str | None = None):
    """One panel per satellite: residual (pseudorange - range - common clock) against time.

    Shows the bias + drift fit (dashed), outliers (red x), cycle slips (grey vertical lines)
    and, in the panel title, bias [m], drift [mm/s] and the fit RMS [m].

    Parameters
    ----------
    diag : xarray.Dataset
        From :func:`navsofe.gnss.pseudorange_diagnostics`.
    svs : list of str, optional
        The satellites to draw (default all).
    detrended : bool
        Draw the residual with the bias and drift fit removed.
    ncols : int
        Panels per row.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    import matplotlib.pyplot as plt

    if svs is None:
        svs = [str(s) for s in diag["sv"].values if int(diag["n_obs"].sel(sv=s)) >= 3]
    n = max(len(svs), 1)
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.0 * ncols, 2.6 * nrows), sharex=True, squeeze=False)
    tmin = _minutes(diag["time"].values)
    for ax, sv in zip(axes.ravel(), svs, strict=False):
        d = diag.sel(sv=sv)
        y = (d["residual_detrended"] if detrended else d["residual"]).values
        ax.plot(tmin, y, ".", ms=2.5, color="C0")
        if not detrended:
            ax.plot(tmin, d["fit"].values, "--", color="C1", lw=1)
        out = d["outlier"].values.astype(bool)
        ax.plot(tmin[out], y[out], "x", color="red", ms=5)
        for ts in tmin[d["cycle_slip"].values.astype(bool)]:
            ax.axvline(ts, color="0.6", lw=0.6)
        ax.set_title(f"{sv}: bias {float(d['bias']):.2f} m, drift {1e3 * float(d['drift']):.2f} mm/s, "
                     f"rms {float(d['fit_rms']):.2f} m", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(svs):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time [min]")
    for ax in axes[:, 0]:
        ax.set_ylabel("residual [m]")
    dt = diag.attrs.get("time_tag_offset")
    sub = (f"time-tag offset {1e3 * dt:.2f} ± {1e3 * diag.attrs.get('time_tag_offset_sigma', np.nan):.2f} ms"
           if dt is not None and np.isfinite(dt) else "")
    fig.suptitle((title or "Pseudorange minus geometric range minus common clock") + (f"\n{sub}" if sub else ""),
                 fontsize=10)
    fig.tight_layout()
    return fig


def plot_spp_errors(sol: xr.Dataset, reference: np.ndarray, *, title: str | None = None):
    """East/north/up error of an SPP solution against a reference position.

    Parameters
    ----------
    sol : xarray.Dataset
        A solution of :func:`navsofe.gnss.solve_spp`.
    reference : numpy.ndarray
        Reference ECEF position (3,) or (nt, 3) [m].
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (errors [m] and satellites used against time).
    """
    import matplotlib.pyplot as plt

    from navsofe.earth import ecef_to_geodetic
    from navsofe.frames import dcm_nav_from_gps

    xyz = np.stack([sol["ecef_x"].values, sol["ecef_y"].values, sol["ecef_z"].values], axis=1)
    ref = np.broadcast_to(np.asarray(reference, dtype=float), xyz.shape)
    lat, lon, _ = ecef_to_geodetic(ref[0])
    enu = (xyz - ref) @ dcm_nav_from_gps(lat, lon).T
    tmin = _minutes(sol["time"].values)
    fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    for k, name in enumerate(("east", "north", "up")):
        e = enu[:, k]
        axes[k].plot(tmin, e, ".-", ms=3, lw=0.6)
        axes[k].set_ylabel(f"{name} [m]")
        axes[k].set_title(f"{name}: mean {np.nanmean(e):.2f} m, RMS {np.sqrt(np.nanmean(e**2)):.2f} m", fontsize=8)
        axes[k].grid(alpha=0.3)
    axes[3].plot(tmin, sol["pdop"].values, label="PDOP")
    axes[3].plot(tmin, sol["nsat"].values, label="satellites")
    axes[3].legend(fontsize=8)
    axes[3].set_xlabel("time [min]")
    axes[3].grid(alpha=0.3)
    fig.suptitle(title or "Single-point positioning error", fontsize=10)
    fig.tight_layout()
    return fig
