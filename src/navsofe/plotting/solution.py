"""PNG plots of an INS/GNSS solution written by ``navsofe process`` (``navsofe_kind = "solution"``).

* ``solution_track.png``: track north vs east [m] from the first epoch, simulated outages in red;
* ``solution_errors.png``: horizontal and vertical error against the reference carried in the
  file (``ref_*``, the RTK fixes) for the forward filter and the smoother, outages shaded,
  with the filter's 1-sigma;
* ``solution_innovations.png``: innovations normalised by their predicted sigma, per kind,
  with the +-3 lines and the normalised RMS;
* ``solution_attitude.png``: roll, pitch, heading and their 1-sigma;
* ``solution_sensors.png``: gyro and accelerometer bias estimates.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from navsofe import earth  # noqa: E402

__all__ = ["plot_solution"]


def _shade(ax, t: np.ndarray, mask: np.ndarray) -> None:
    if mask is None or not np.any(mask):
        return
    m = np.asarray(mask).astype(bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], m.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t[a], t[b - 1], color="0.85", lw=0, zorder=0)


def _enu(lat, lon, alt, lat0, lon0, alt0):
    """East, north, up arrays [m] from the origin (:func:`navsofe.earth.enu_offset`)."""
    return np.moveaxis(earth.enu_offset(lat, lon, alt, lat0, lon0, alt0), -1, 0)


def plot_solution(ds: xr.Dataset, out_dir: str | Path) -> list[Path]:
    """Draw the plots of the module docstring for a recorded-data solution.

    Parameters
    ----------
    ds : xarray.Dataset
        A solution of :func:`navsofe.ins.process`.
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
    t = ds["t"].values
    ino = ds["in_outage"].values.astype(bool) if "in_outage" in ds else np.zeros(len(t), bool)
    best = ds.attrs.get("best", "")
    lat0, lon0, alt0 = (float(ds[k].values[0]) for k in ("lat", "lon", "alt"))

    # track
    fig, ax = plt.subplots(figsize=(7, 7))
    e, n, _ = _enu(ds["lat" + best].values, ds["lon" + best].values, ds["alt" + best].values, lat0, lon0, alt0)
    ax.plot(e, n, "-", color="C0", lw=1, label="smoothed" if best else "forward")
    if best:
        ef, nf, _ = _enu(ds["lat"].values, ds["lon"].values, ds["alt"].values, lat0, lon0, alt0)
        ax.plot(np.where(ino, ef, np.nan), np.where(ino, nf, np.nan), "-", color="C3", lw=1.2,
                label="forward filter in outages")
    if "ref_lat" in ds:
        re, rn, _ = _enu(ds["ref_lat"].values, ds["ref_lon"].values, ds["ref_alt"].values, lat0, lon0, alt0)
        ax.plot(re, rn, ".", color="k", ms=1, label="reference (RTK)")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(ds.attrs.get("title", "solution"))
    f = out / "solution_track.png"
    fig.tight_layout()
    fig.savefig(f, dpi=130)
    plt.close(fig)
    files.append(f)

    # errors against the reference
    if "ref_lat" in ds:
        from navsofe.analysis.evaluation import evaluate

        # a separate reference ([reference]) has its own lever arm and quality limit
        lever = np.asarray(ds.attrs.get("ref_lever_arm_b", ds.attrs.get("lever_arm_b", [0, 0, 0])), dtype=float)
        fig, axs = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
        q = ds["ref_q"].values <= ds.attrs.get("ref_max_quality", 1) if "ref_q" in ds else None
        for suf, col in (("", "C3"), ("_smoothed", "C0")):
            if "lat" + suf not in ds:
                continue
            ev = evaluate(ds, ds["ref_t"].values, ds["ref_lat"].values, ds["ref_lon"].values, ds["ref_alt"].values,
                          lever, None, suf, q)
            lab = "smoothed" if suf else "forward filter"
            axs[0].semilogy(ev.t, np.maximum(ev.horizontal, 1e-4), "-", color=col, lw=0.8, label=lab)
            axs[1].plot(ev.t, ev.error_enu[:, 2], "-", color=col, lw=0.8, label=lab)
            sp = ds["sigma_pos" + suf].values
            axs[0].semilogy(t, np.hypot(sp[:, 0], sp[:, 1]), ":", color=col, lw=0.8, label=f"{lab} 1-sigma")
        for ax in axs:
            _shade(ax, t, ino)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, ncol=2)
        axs[0].set_ylabel("horizontal error [m]")
        axs[1].set_ylabel("vertical error [m]")
        axs[1].set_xlabel("time [s] (grey: GNSS withheld)")
        f = out / "solution_errors.png"
        fig.tight_layout()
        fig.savefig(f, dpi=130)
        plt.close(fig)
        files.append(f)

    # innovations
    if "innov_kind" in ds and ds.sizes.get("innovation", 0):
        kinds = [str(k) for k in np.unique(ds["innov_kind"].values)]
        fig, axs = plt.subplots(len(kinds), 1, figsize=(10, 2.0 * len(kinds) + 0.8), sharex=True, squeeze=False)
        for ax, k in zip(axs[:, 0], kinds, strict=True):
            m = ds["innov_kind"].values == k
            comps = np.unique(ds["innov_component"].values[m])
            for j, c in enumerate(comps):
                mm = m & (ds["innov_component"].values == c)
                z = ds["innov_value"].values[mm] / ds["innov_sigma"].values[mm]
                ax.plot(ds["innov_t"].values[mm], z, ".", ms=1.5, color=f"C{j}",
                        label=f"{c}: RMS {np.sqrt(np.mean(z**2)):.2f}")
            ax.axhline(3, color="k", lw=0.5, ls="--")
            ax.axhline(-3, color="k", lw=0.5, ls="--")
            ax.set_ylabel(f"{k} / sigma")
            ax.set_ylim(-8, 8)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, ncol=len(comps), loc="upper right")
        axs[-1, 0].set_xlabel("time [s]")
        f = out / "solution_innovations.png"
        fig.tight_layout()
        fig.savefig(f, dpi=130)
        plt.close(fig)
        files.append(f)

    # attitude
    fig, axs = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for ax, k in zip(axs, ("roll", "pitch", "heading"), strict=True):
        v = np.rad2deg(ds[k + best].values)
        ax.plot(t, v, "-", lw=0.8, color="C0")
        ax2 = ax.twinx()
        ax2.plot(t, np.rad2deg(ds["sigma_" + k].values), ":", color="C3", lw=0.8)
        if best:
            ax2.plot(t, np.rad2deg(ds["sigma_" + k + best].values), ":", color="C2", lw=0.8)
        ax2.set_ylabel("1-sigma [deg]", color="C3")
        ax.set_ylabel(f"{k} [deg]")
        _shade(ax, t, ino)
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("time [s]")
    f = out / "solution_attitude.png"
    fig.tight_layout()
    fig.savefig(f, dpi=130)
    plt.close(fig)
    files.append(f)

    # sensor errors
    fig, axs = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    gb = np.rad2deg(ds["gyro_bias" + best].values)
    ab = ds["accel_bias" + best].values
    for j, c in enumerate("xyz"):
        axs[0].plot(t, gb[:, j], lw=0.8, label=c)
        axs[1].plot(t, ab[:, j], lw=0.8, label=c)
    axs[0].set_ylabel("gyro bias [deg/s]")
    axs[1].set_ylabel("accel bias [m/s^2]")
    axs[1].set_xlabel("time [s]")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        _shade(ax, t, ino)
    f = out / "solution_sensors.png"
    fig.tight_layout()
    fig.savefig(f, dpi=130)
    plt.close(fig)
    files.append(f)
    return files
