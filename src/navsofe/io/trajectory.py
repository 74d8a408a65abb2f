"""Trajectory files: netCDF (h5netcdf engine) and CSV, both readable back to the Dataset.

netCDF keeps the Dataset as generated (dimensions ``time``, ``axis``, ``time_imu``).
CSV writes one row per ``time`` with vectors split into ``<name>_x/_y/_z`` columns and the unit
in the header (``lat[rad]``); the IMU increments go to a companion file ``<stem>_imu.csv``
(one row per ``time_imu``). The first comment lines carry the attributes and long names as
JSON, so that :func:`read_trajectory_csv` restores the Dataset.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from navsofe.errors import DataFormatError

CSV_MAGIC = "# navsofe trajectory csv v1"
#: Variables a trajectory file must have.
REQUIRED = ("lat", "lon", "alt", "vel_east", "vel_north", "vel_up", "roll", "pitch", "yaw",
            "wander_angle")
AXES = ("x", "y", "z")


def _check(ds: xr.Dataset, path: Path) -> xr.Dataset:
    missing = [v for v in REQUIRED if v not in ds.variables]
    if missing:
        raise DataFormatError(f"{path}: not a navsofe trajectory: missing {', '.join(missing)}")
    if "time" not in ds.dims:
        raise DataFormatError(f"{path}: not a navsofe trajectory: no 'time' dimension")
    return ds


def write_trajectory(ds: xr.Dataset, path: str | Path) -> Path:
    """Write a trajectory Dataset to netCDF-4 (h5netcdf).

    Parameters
    ----------
    ds : xarray.Dataset
        A trajectory (e.g. :func:`navsofe.trajectory.generate_profile`).
    path : str or Path
        The file to write.

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ds.to_netcdf(path, engine="h5netcdf")
    return path


def read_trajectory(path: str | Path) -> xr.Dataset:
    """Read a trajectory written by :func:`write_trajectory` (loaded into memory).

    Parameters
    ----------
    path : str or Path
        A trajectory netCDF file.

    Returns
    -------
    xarray.Dataset
        The trajectory (SI: rad, m, m/s, s), with its ``imu_*`` increments when it has them.
    """
    path = Path(path)
    if not path.exists():
        raise DataFormatError(f"{path}: no such file")
    try:
        ds = xr.load_dataset(path, engine="h5netcdf")
    except (OSError, ValueError) as exc:
        raise DataFormatError(f"{path}: cannot read as netCDF: {exc}") from None
    if "axis" in ds.coords:
        ds = ds.assign_coords(axis=ds["axis"].values.astype(str))
    return _check(ds, path)


def imu_csv_path(path: str | Path) -> Path:
    path = Path(path)
    return path.with_name(f"{path.stem}_imu{path.suffix or '.csv'}")


def _frame(ds: xr.Dataset, dim: str) -> tuple[pd.DataFrame, dict]:
    cols: dict[str, np.ndarray] = {}
    long_names: dict[str, str] = {}
    units = ds[dim].attrs.get("units", "s")
    cols[f"{dim}[{units}]"] = ds[dim].values
    for name, var in ds.data_vars.items():
        if var.dims[:1] != (dim,):
            continue
        u = var.attrs.get("units", "")
        long_names[name] = var.attrs.get("long_name", name)
        if var.ndim == 1:
            cols[f"{name}[{u}]"] = var.values
        elif var.dims == (dim, "axis"):
            for j, ax in enumerate(ds["axis"].values):
                cols[f"{name}_{ax}[{u}]"] = var.values[:, j]
    return pd.DataFrame(cols), long_names


def _write_csv(df: pd.DataFrame, path: Path, attrs: dict, long_names: dict) -> None:
    with open(path, "w", newline="") as fh:
        fh.write(CSV_MAGIC + "\n")
        fh.write("# attrs: " + json.dumps(attrs, default=float) + "\n")
        fh.write("# long_names: " + json.dumps(long_names) + "\n")
        df.to_csv(fh, index=False, float_format="%.17g")


def write_trajectory_csv(ds: xr.Dataset, path: str | Path) -> list[Path]:
    """Write the trajectory (and, if present, the IMU increments) as CSV; returns the files."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in ds.attrs.items()}
    df, ln = _frame(ds, "time")
    _write_csv(df, path, attrs, ln)
    out = [path]
    if "time_imu" in ds.dims:
        dfi, lni = _frame(ds, "time_imu")
        _write_csv(dfi, imu_csv_path(path), {}, lni)
        out.append(imu_csv_path(path))
    return out


def _parse_csv(path: Path) -> tuple[pd.DataFrame, dict, dict]:
    with open(path) as fh:
        head = [fh.readline() for _ in range(3)]
    if not head[0].startswith(CSV_MAGIC):
        raise DataFormatError(f"{path}: not a navsofe trajectory CSV (first line must be "
                              f"{CSV_MAGIC!r})")
    try:
        attrs = json.loads(head[1].split(":", 1)[1])
        long_names = json.loads(head[2].split(":", 1)[1])
        df = pd.read_csv(path, skiprows=3)
    except (ValueError, IndexError, pd.errors.ParserError) as exc:
        raise DataFormatError(f"{path}: malformed trajectory CSV: {exc}") from None
    return df, attrs, long_names


def _to_vars(df: pd.DataFrame, dim: str, long_names: dict, path: Path) -> tuple[dict, np.ndarray]:
    cols = list(df.columns)
    parsed = []
    for c in cols:
        if not c.endswith("]") or "[" not in c:
            raise DataFormatError(f"{path}: column {c!r} has no [unit]")
        name, unit = c[:-1].split("[", 1)
        parsed.append((name, unit, c))
    if parsed[0][0] != dim:
        raise DataFormatError(f"{path}: first column must be {dim}, got {parsed[0][0]!r}")
    t = df[parsed[0][2]].to_numpy(dtype=float)
    variables: dict[str, tuple] = {}
    vectors: dict[str, dict] = {}
    for name, unit, col in parsed[1:]:
        base, _, ax = name.rpartition("_")
        if ax in AXES and base in long_names:
            vectors.setdefault(base, {"unit": unit})[ax] = df[col].to_numpy(dtype=float)
        else:
            variables[name] = ((dim,), df[col].to_numpy(dtype=float),
                               {"units": unit, "long_name": long_names.get(name, name)})
    for base, comp in vectors.items():
        if not all(ax in comp for ax in AXES):
            raise DataFormatError(f"{path}: vector {base!r} lacks a component")
        arr = np.stack([comp[ax] for ax in AXES], axis=-1)
        variables[base] = ((dim, "axis"), arr,
                           {"units": comp["unit"], "long_name": long_names.get(base, base)})
    return variables, t


def read_trajectory_csv(path: str | Path) -> xr.Dataset:
    """Read a CSV written by :func:`write_trajectory_csv` (with its ``_imu`` file if present)."""
    path = Path(path)
    if not path.exists():
        raise DataFormatError(f"{path}: no such file")
    df, attrs, ln = _parse_csv(path)
    variables, t = _to_vars(df, "time", ln, path)
    coords = {"time": ("time", t, {"units": "s", "long_name": "time from profile start"}),
              "axis": ("axis", np.array(AXES))}
    ipath = imu_csv_path(path)
    if ipath.exists():
        dfi, _, lni = _parse_csv(ipath)
        vi, ti = _to_vars(dfi, "time_imu", lni, ipath)
        variables.update(vi)
        coords["time_imu"] = ("time_imu", ti,
                              {"units": "s", "long_name": "end time of the IMU interval"})
    ds = xr.Dataset(variables, coords=coords, attrs=attrs)
    return _check(ds, path)
