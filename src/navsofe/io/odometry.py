"""Odometry (wheel speed) tables: the generic-table schema of :mod:`navsofe.io.schemas` for
forward speed and yaw rate.

Columns (canonical names; ``columns = {speed = "v_kmh"}`` renames them): ``time`` (declared
as for every table, :mod:`navsofe.io.tables`: ``time_scale``, ``time_units``, ...), ``speed``
(the vehicle's forward speed, signed: negative when reversing) and, optionally, ``yaw_rate``.
Units are declared: ``speed_units`` (m/s by default; km/h, mph, ...) and ``yaw_rate_units``
(rad/s by default; deg/s, ...). The yaw rate's sense is declared too, ``yaw_rate_axis``:
``"down"`` (the body z axis of forward-right-down, positive turning right, i.e. clockwise seen
from above: the heading increases; the default) or ``"up"`` (positive turning left, the
forward-left-up convention of ROS odometry). The output is always the body-down sense.

The Dataset returned: over ``time`` (datetime64, GPST) ``t_gps`` [s since the GPS epoch],
``speed`` [m/s] and ``yaw_rate`` [rad/s, about body down] (NaN when the table has none).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr

from navsofe.config import Table
from navsofe.gpstime import GPS_EPOCH
from navsofe.io.tables import TimeSpec, column_names, read_table, time_spec, unit_factor

__all__ = ["ODOMETRY_COLUMNS", "ODOMETRY_KEYS", "OdometryTableSpec", "odometry_table_spec", "read_odometry_table"]

ODOMETRY_COLUMNS = ("time", "speed", "yaw_rate")
#: Configuration keys of an odometry table (besides :data:`navsofe.io.tables.TABLE_KEYS`)
ODOMETRY_KEYS = {"speed_units", "yaw_rate_units", "yaw_rate_axis"}


@dataclass(frozen=True)
class OdometryTableSpec:
    """The declarations of an odometry table (module docstring)."""

    time: TimeSpec = TimeSpec()
    speed_units: str = "m/s"
    yaw_rate_units: str = "rad/s"
    yaw_rate_axis: str = "down"
    rename: dict = field(default_factory=dict)


def odometry_table_spec(t: Table) -> OdometryTableSpec:
    """The odometry-table declarations of a configuration table ([odometry]).

    Parameters
    ----------
    t : navsofe.config.Table
        The table (keys :data:`ODOMETRY_KEYS` and the time keys).

    Returns
    -------
    OdometryTableSpec
        Checked declarations.
    """
    su, wu = t.string("speed_units", "m/s"), t.string("yaw_rate_units", "rad/s")
    unit_factor(su, "m/s", t.where("speed_units"))
    unit_factor(wu, "rad/s", t.where("yaw_rate_units"))
    return OdometryTableSpec(time_spec(t), su, wu, t.choice("yaw_rate_axis", ("down", "up"), "down"),
                             column_names(t, ODOMETRY_COLUMNS))


def read_odometry_table(source: Any, spec: OdometryTableSpec | None = None) -> xr.Dataset:
    """Read odometry samples from a table (module docstring).

    Parameters
    ----------
    source : str, Path, pandas.DataFrame or xarray.Dataset
        The table.
    spec : OdometryTableSpec, optional
        Units, yaw-rate sense, time scale and column names (default m/s, rad/s about body down, GPST s).

    Returns
    -------
    xarray.Dataset
        ``t_gps`` [s], ``speed`` [m/s] and ``yaw_rate`` [rad/s, about body down] over ``time``.

    Raises
    ------
    navsofe.errors.DataFormatError
        A missing or bad column, a unit of the wrong dimension, time not increasing (one line
        naming the file and the column).
    """
    spec = spec or OdometryTableSpec()
    tab = read_table(source, "odometry", spec.rename)
    fs = unit_factor(spec.speed_units, "m/s", f"{tab.name}: speed_units")
    fw = unit_factor(spec.yaw_rate_units, "rad/s", f"{tab.name}: yaw_rate_units")
    ns = tab.gps_ns(spec.time)
    speed = tab.numbers("speed", fs)
    yaw = tab.numbers("yaw_rate", fw) if tab.has("yaw_rate") else np.full(len(ns), np.nan)
    if spec.yaw_rate_axis == "up":
        yaw = -yaw
    ds = xr.Dataset(coords={"time": GPS_EPOCH + ns.astype("timedelta64[ns]")})
    ds["time"].attrs["time_system"] = "GPS"
    ds["t_gps"] = ("time", ns * 1e-9, {"units": "s since 1980-01-06 GPST"})
    ds["speed"] = ("time", speed, {"units": "m/s", "long_name": "forward speed (odometer, signed)"})
    ds["yaw_rate"] = ("time", yaw, {"units": "rad/s", "long_name": "yaw rate about the body down axis"})
    ds.attrs.update(time_system="GPS", file=tab.name, source_time_scale=spec.time.scale,
                    time_offset_s=spec.time.offset, speed_input_units=spec.speed_units,
                    yaw_rate_input_units=spec.yaw_rate_units, yaw_rate_axis_input=spec.yaw_rate_axis)
    return ds
