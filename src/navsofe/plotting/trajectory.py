"""Report-quality PNG plots of a trajectory: ground track, altitude, speed, attitude.

* ``track.png``: ground track, north vs east distance from the start [km], segments marked;
* ``altitude.png``: altitude [m] and vertical velocity [m/s];
* ``speed.png``: speed [m/s] and load factor |f_b,z|/g;
* ``attitude.png``: roll, pitch, heading [deg] and body rates [deg/s].
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from navsofe import earth  # noqa: E402


def _time(t: np.ndarray) -> tuple[np.ndarray, str]:
    from navsofe.plotting.results import time_axis

    return time_axis(t)


def _thin(ds: xr.Dataset, max_points: int = 20000) -> xr.Dataset:
    step = max(1, ds.sizes["time"] // max_points)
    return ds.isel(time=slice(None, None, step))


def _segments(ds: xr.Dataset) -> list[dict]:
    try:
        return json.loads(ds.attrs.get("segments", "[]"))
    except (TypeError, ValueError):
        return []


def plot_trajectory(ds: xr.Dataset, out_dir: str | Path) -> list[Path]:
    """Draw the trajectory plots (ground track, altitude, speed, attitude).

    Parameters
    ----------
    ds : xarray.Dataset
        A trajectory (:func:`navsofe.trajectory.generate_profile`).
    out_dir : str or Path
        Folder for the PNG files (created).

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = _thin(ds)
    t, tlabel = _time(d["time"].values)
    name = ds.attrs.get("profile", "trajectory")
    lat, lon, alt = d["lat"].values, d["lon"].values, d["alt"].values
    lat0, lon0 = lat[0], lon[0]
    # equirectangular about the start: meridians vertical, parallels horizontal
    east, north, _ = np.moveaxis(earth.enu_offset(lat, lon, alt, lat0, lon0, alt[0]), -1, 0) / 1e3
    files = []

    fig, ax = plt.subplots(figsize=(7.5, 7.0))
    ax.plot(east, north, lw=1.2, color="C0")
    ax.plot(east[0], north[0], "o", color="C2", label="start")
    ax.plot(east[-1], north[-1], "s", color="C3", label="end")
    tt = d["time"].values
    for s in _segments(ds):
        if s["type"] in ("turn", "roll", "pull-up", "takeoff", "land"):
            i = int(np.searchsorted(tt, s["t_start"]))
            if i < len(tt):
                ax.annotate(str(s["index"]), (east[i], north[i]), fontsize=7, color="0.35")
    ax.set_xlabel("east [km]")
    ax.set_ylabel("north [km]")
    ax.set_title(f"{name}: ground track from {np.degrees(lat0):.3f}°, {np.degrees(lon0):.3f}° "
                 "(numbers: segments)", fontsize=10)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    files.append(_save(fig, out / "track.png"))

    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    axs[0].plot(t, alt, lw=1.0)
    axs[0].set_ylabel("altitude [m]")
    axs[1].plot(t, d["vel_up"].values, lw=1.0, color="C1")
    axs[1].set_ylabel("vertical velocity [m/s]")
    axs[1].set_xlabel(tlabel)
    axs[0].set_title(f"{name}: altitude above the WGS-84 ellipsoid", fontsize=10)
    for a in axs:
        a.grid(alpha=0.3)
    files.append(_save(fig, out / "altitude.png"))

    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    speed = d["speed"].values if "speed" in d else np.sqrt(
        d["vel_east"].values ** 2 + d["vel_north"].values ** 2 + d["vel_up"].values ** 2)
    axs[0].plot(t, speed, lw=1.0)
    axs[0].set_ylabel("speed [m/s]")
    if "f_b" in d and "gravity" in d:
        axs[1].plot(t, -d["f_b"].sel(axis="z").values / d["gravity"].values, lw=1.0, color="C3")
        axs[1].set_ylabel("load factor -f_z/g")
    axs[1].set_xlabel(tlabel)
    axs[0].set_title(f"{name}: speed and load factor", fontsize=10)
    for a in axs:
        a.grid(alpha=0.3)
    files.append(_save(fig, out / "speed.png"))

    fig, axs = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    heading = d["heading"].values if "heading" in d else np.mod(
        d["yaw"].values - d["wander_angle"].values, 2 * np.pi)
    for a, (values, label) in zip(axs[:3], ((d["roll"].values, "roll [deg]"),
                                            (d["pitch"].values, "pitch [deg]"),
                                            (heading, "heading [deg]")), strict=True):
        a.plot(t, _break_wraps(np.degrees(values)), lw=0.9)
        a.set_ylabel(label)
    if "omega_ib_b" in d:
        for j, ax_name in enumerate("xyz"):
            axs[3].plot(t, np.degrees(d["omega_ib_b"].values[:, j]), lw=0.8,
                        label=f"ω_ib,{ax_name}")
        axs[3].set_ylabel("body rate [deg/s]")
        axs[3].legend(fontsize=8, ncol=3, loc="upper right")
    axs[3].set_xlabel(tlabel)
    axs[0].set_title(f"{name}: attitude (seed eq 2.10) and body rates", fontsize=10)
    for a in axs:
        a.grid(alpha=0.3)
    files.append(_save(fig, out / "attitude.png"))
    return files


def _break_wraps(deg: np.ndarray) -> np.ndarray:
    """NaN where a wrapped angle jumps by more than 180 deg, so no vertical lines are drawn."""
    out = deg.astype(float).copy()
    jumps = np.nonzero(np.abs(np.diff(out)) > 180.0)[0]
    out[jumps + 1] = np.nan
    return out


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
