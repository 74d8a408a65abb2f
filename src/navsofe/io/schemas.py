"""The generic input schemas: IMU samples, GNSS fixes and a reference trajectory as tables.

Each reader takes a table (:func:`navsofe.io.tables.read_table`: CSV, Parquet, a pandas
DataFrame, an xarray Dataset) and a declaration of its units, axes and time scale, and returns
the Dataset layout of the format-specific readers, so the pipeline cannot tell them apart:

* IMU (:func:`read_imu_table`, like :func:`navsofe.io.imu_log.read_imu_log`): columns ``time``,
  ``gyro_x``, ``gyro_y``, ``gyro_z``, ``accel_x``, ``accel_y``, ``accel_z``. ``samples =
  "rates"`` (angular rate and specific force at ``time``) or ``"increments"`` (angle and
  velocity increments over (previous time, time]: they become rates at the middle of the
  interval, the first row only opens the first interval). Units ``gyro_units`` (rates: rad/s
  by default, or deg/s, deg/h, ...; increments: rad, deg, ...) and ``accel_units`` (m/s^2, g,
  mg; increments m/s). ``axes``: where the table's x, y, z point, as three letters of
  F/B, R/L, D/U (``"FRD"`` default, ``"FLU"``, ``"RFU"``, ...); the output is in the sensor's
  FRD axes, and ``[imu] mounting`` still rotates those to the body.
* GNSS fixes (:func:`read_fixes_table`, like :func:`navsofe.io.pos.read_pos`): ``time``,
  ``lat``, ``lon`` [``angle_units``, deg by default], ``height`` [m] (``position = "llh"``) or
  ``ecef_x``, ``ecef_y``, ``ecef_z`` [m] (``position = "ecef"``); the position sigmas ``sde``,
  ``sdn``, ``sdu`` [m, local east/north/up] or one ``position_sigma`` for all; optional
  velocity ``ve``, ``vn``, ``vu`` [m/s] (or ``ecef_vx``, ``ecef_vy``, ``ecef_vz``) with ``sdve``,
  ``sdvn``, ``sdvu`` or ``velocity_sigma``; optional quality ``q`` (RTKLIB's: 1 fix ... 5
  single; 1 when absent) and satellite count ``ns``.
* Reference trajectory (:func:`read_reference_table`): ``time`` and the position as for the
  fixes, sigmas not needed; optional ``roll``, ``pitch``, ``heading`` [``angle_units``] and
  ``q``.

Heights are ellipsoidal unless ``height_reference = "msl"`` with ``geoid_undulation`` N
(h = H + N), as for ``.pos`` files.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr

from navsofe import earth, units
from navsofe.config import Table
from navsofe.errors import DataFormatError
from navsofe.gpstime import GPS_EPOCH
from navsofe.io.tables import (
    TableData,
    TimeSpec,
    axes_matrix,
    column_names,
    read_table,
    time_spec,
    unit_factor,
)

__all__ = ["IMU_COLUMNS", "FIX_COLUMNS", "REFERENCE_COLUMNS", "IMU_KEYS", "FIX_KEYS", "ImuTableSpec",
           "FixTableSpec", "imu_table_spec", "fix_table_spec", "read_imu_table", "read_fixes_table",
           "read_reference_table"]

IMU_COLUMNS = ("time", "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
_POS = ("lat", "lon", "height", "ecef_x", "ecef_y", "ecef_z")
_VEL = ("ve", "vn", "vu", "ecef_vx", "ecef_vy", "ecef_vz")
FIX_COLUMNS = ("time", *_POS, "sde", "sdn", "sdu", *_VEL, "sdve", "sdvn", "sdvu", "q", "ns")
REFERENCE_COLUMNS = ("time", *_POS, *_VEL, "roll", "pitch", "heading", "q")
#: Configuration keys of an IMU table (besides :data:`navsofe.io.tables.TABLE_KEYS`)
IMU_KEYS = {"gyro_units", "accel_units", "samples", "axes"}
#: Configuration keys of a fixes or reference table (besides :data:`navsofe.io.tables.TABLE_KEYS`)
FIX_KEYS = {"position", "angle_units", "position_sigma", "velocity_sigma", "height", "geoid_undulation"}


@dataclass(frozen=True)
class ImuTableSpec:
    """The declarations of an IMU table (module docstring); ``gyro_units``/``accel_units`` None:
    SI (rad/s and m/s^2 for rates, rad and m/s for increments)."""

    time: TimeSpec = TimeSpec()
    samples: str = "rates"
    gyro_units: str | None = None
    accel_units: str | None = None
    axes: str = "FRD"
    rename: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class FixTableSpec:
    """The declarations of a fixes or reference table (module docstring); sigmas [m, m/s], one
    value or (east, north, up), used where the table has no sigma columns."""

    time: TimeSpec = TimeSpec()
    position: str = "llh"
    angle_units: str = "deg"
    position_sigma: Any = None
    velocity_sigma: Any = None
    height_reference: str = "ellipsoidal"
    geoid_undulation: float | None = None
    rename: Mapping[str, str] = field(default_factory=dict)


def imu_table_spec(t: Table) -> ImuTableSpec:
    """The IMU-table declarations of a configuration table ([imu]).

    Parameters
    ----------
    t : navsofe.config.Table
        The table (keys :data:`IMU_KEYS` and the time keys).

    Returns
    -------
    ImuTableSpec
        Checked declarations.
    """
    samples = t.choice("samples", ("rates", "increments"), "rates")
    rate = samples == "rates"
    gu, au = t.string("gyro_units", None), t.string("accel_units", None)
    for key, unit, want in (("gyro_units", gu, "rad/s" if rate else "rad"),
                            ("accel_units", au, "m/s^2" if rate else "m/s")):
        if unit is not None:
            unit_factor(unit, want, t.where(key))
    axes = t.string("axes", "FRD")
    axes_matrix(axes, t.where("axes"))
    return ImuTableSpec(time_spec(t), samples, gu, au, axes, column_names(t, IMU_COLUMNS))


def fix_table_spec(t: Table, columns: tuple[str, ...] = FIX_COLUMNS) -> FixTableSpec:
    """The fixes- or reference-table declarations of a configuration table ([gnss], [reference]).

    Parameters
    ----------
    t : navsofe.config.Table
        The table (keys :data:`FIX_KEYS` and the time keys).
    columns : tuple of str
        The schema's canonical columns (for the ``columns`` key).

    Returns
    -------
    FixTableSpec
        Checked declarations.
    """
    def sigma(key: str, unit: str):
        v = t.quantities(key, unit, None)
        if v is not None and (np.shape(v) not in ((), (1,), (3,)) or np.any(np.asarray(v) <= 0)):
            raise t.error(key, "expected one positive value or three (east, north, up)")
        return v

    height = t.choice("height", ("ellipsoidal", "msl"), "ellipsoidal")
    n_geoid = t.quantity("geoid_undulation", "m", None)
    if height == "msl" and n_geoid is None:
        raise t.error("geoid_undulation", "needed with height = 'msl' (N = h - H, in m)")
    return FixTableSpec(time_spec(t), t.choice("position", ("llh", "ecef"), "llh"),
                        t.choice("angle_units", ("deg", "rad"), "deg"), sigma("position_sigma", "m"),
                        sigma("velocity_sigma", "m/s"), height, n_geoid, column_names(t, columns))


def _time_coord(ns: np.ndarray) -> np.ndarray:
    return GPS_EPOCH + ns.astype("timedelta64[ns]")


def read_imu_table(source: Any, spec: ImuTableSpec | None = None) -> xr.Dataset:
    """Read IMU samples from a table (module docstring).

    Parameters
    ----------
    source : str, Path, pandas.DataFrame or xarray.Dataset
        The table.
    spec : ImuTableSpec, optional
        Units, sample kind, axes, time scale and column names (default SI rates, FRD, GPST s).

    Returns
    -------
    xarray.Dataset
        Over ``time`` (datetime64, GPST): ``gyro`` [rad/s], ``accel`` [m/s^2] (time, axis) in
        the sensor's FRD axes and ``t_gps`` [s since the GPS epoch].

    Raises
    ------
    navsofe.errors.DataFormatError
        A missing or bad column, a unit of the wrong dimension, time not increasing (one line
        naming the file and the column).
    """
    spec = spec or ImuTableSpec()
    tab = read_table(source, "IMU", spec.rename)
    rate = spec.samples == "rates"
    if spec.samples not in ("rates", "increments"):
        raise ValueError(f"samples must be 'rates' or 'increments', got {spec.samples!r}")
    fg = unit_factor(spec.gyro_units or ("rad/s" if rate else "rad"), "rad/s" if rate else "rad",
                     f"{tab.name}: gyro_units")
    fa = unit_factor(spec.accel_units or ("m/s^2" if rate else "m/s"), "m/s^2" if rate else "m/s",
                     f"{tab.name}: accel_units")
    m = axes_matrix(spec.axes, f"{tab.name}: axes")
    ns = tab.gps_ns(spec.time)
    gyro = np.stack([tab.numbers(f"gyro_{c}", fg) for c in "xyz"], axis=1) @ m.T
    accel = np.stack([tab.numbers(f"accel_{c}", fa) for c in "xyz"], axis=1) @ m.T
    if not rate:  # increments over (t[k-1], t[k]] -> rates at the middle of the interval
        dt = np.diff(ns) * 1e-9
        gyro, accel = gyro[1:] / dt[:, None], accel[1:] / dt[:, None]
        ns = ns[:-1] + np.diff(ns) // 2
    ds = xr.Dataset(coords={"time": _time_coord(ns), "axis": ["x", "y", "z"]})
    ds["gyro"] = (("time", "axis"), gyro, {"units": "rad/s", "long_name": "angular rate, sensor FRD axes"})
    ds["accel"] = (("time", "axis"), accel, {"units": "m/s^2", "long_name": "specific force, sensor FRD axes"})
    ds["t_gps"] = ("time", ns * 1e-9, {"units": "s since 1980-01-06 GPST"})
    ds["time"].attrs["time_system"] = "GPS"
    ds.attrs.update(time_system="GPS", file=tab.name, source_time_scale=spec.time.scale,
                    time_offset_s=spec.time.offset, samples=spec.samples, axes=spec.axes, frame="sensor",
                    gyro_input_units=spec.gyro_units or ("rad/s" if rate else "rad"),
                    accel_input_units=spec.accel_units or ("m/s^2" if rate else "m/s"))
    return ds


def _position(tab: TableData, spec: FixTableSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if spec.position == "ecef":
        r = np.stack([tab.numbers(f"ecef_{c}") for c in "xyz"], axis=1)
        if np.any(np.linalg.norm(r, axis=1) < 6.0e6):
            i = int(np.flatnonzero(np.linalg.norm(r, axis=1) < 6.0e6)[0])
            raise DataFormatError(f"{tab.where('ecef_x')}: row {i + 1}: |r| = {np.linalg.norm(r[i]):.1f} m is "
                                  "inside the Earth (expected ECEF metres)")
        return earth.ecef_to_geodetic(r)
    if spec.position != "llh":
        raise ValueError(f"position must be 'llh' or 'ecef', got {spec.position!r}")
    f = np.pi / 180.0 if spec.angle_units == "deg" else 1.0
    lat, lon = tab.numbers("lat", f), tab.numbers("lon", f)
    for name, v, lim in (("lat", lat, np.pi / 2), ("lon", lon, 2 * np.pi)):
        bad = np.flatnonzero(np.abs(v) > lim + 1e-12)
        if bad.size:
            raise DataFormatError(f"{tab.where(name)}: row {bad[0] + 1}: {float(tab.raw(name)[bad[0]])} is outside the "
                                  f"range of a {name} in {spec.angle_units}")
    h = tab.numbers("height")
    if spec.height_reference == "msl":
        if spec.geoid_undulation is None:
            raise ValueError("height_reference 'msl' needs geoid_undulation")
        h = h + spec.geoid_undulation
    return lat, lon, h


def _velocity(tab: TableData, lat: np.ndarray, lon: np.ndarray) -> np.ndarray | None:
    """ENU velocity (n, 3) [m/s] from ve/vn/vu or ecef_v*, None when the table has neither."""
    for names in (("ve", "vn", "vu"), ("ecef_vx", "ecef_vy", "ecef_vz")):
        present = [tab.has(c) for c in names]
        if any(present) and not all(present):
            missing = names[present.index(False)]
            raise DataFormatError(f"{tab.name}: no column {tab.column_name(missing)!r} (velocity needs all of "
                                  f"{', '.join(tab.column_name(c) for c in names)})")
        if all(present):
            v = np.stack([tab.numbers(c) for c in names], axis=1)
            if names[0] == "ve":
                return v
            sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
            e = -so * v[:, 0] + co * v[:, 1]
            n = -sl * co * v[:, 0] - sl * so * v[:, 1] + cl * v[:, 2]
            u = cl * co * v[:, 0] + cl * so * v[:, 1] + sl * v[:, 2]
            return np.stack([e, n, u], axis=1)
    return None


def _sigmas(tab: TableData, names: tuple[str, str, str], constant: Any, key: str, n: int,
            required: bool) -> np.ndarray | None:
    """(n, 3) sigmas (east, north, up) from the columns or the constant."""
    present = [tab.has(c) for c in names]
    if all(present):
        s = np.stack([tab.numbers(c) for c in names], axis=1)
        bad = np.argwhere(s <= 0)
        if len(bad):
            i, j = bad[0]
            raise DataFormatError(f"{tab.where(names[j])}: row {i + 1}: sigma {float(s[i, j])} is not positive")
        return s
    if constant is not None:
        return np.broadcast_to(np.atleast_1d(np.asarray(constant, dtype=float)), (n, 3)).copy()
    if any(present) or required:
        missing = names[present.index(False)]
        raise DataFormatError(f"{tab.name}: no column {tab.column_name(missing)!r} (give {', '.join(names)}, "
                              f"or {key} in the configuration)")
    return None


def _fix_dataset(tab: TableData, spec: FixTableSpec, *, sigmas_required: bool) -> tuple[xr.Dataset, np.ndarray]:
    ns = tab.gps_ns(spec.time)
    lat, lon, h = _position(tab, spec)
    n = len(ns)
    ds = xr.Dataset(coords={"time": _time_coord(ns)})
    ds["lat"] = ("time", lat, {"units": "rad", "long_name": "geodetic latitude"})
    ds["lon"] = ("time", lon, {"units": "rad", "long_name": "longitude"})
    ds["height"] = ("time", h, {"units": "m", "height_reference": "ellipsoidal",
                                "long_name": "height above the WGS-84 ellipsoid"})
    q = tab.numbers("q") if tab.has("q") else np.ones(n)
    if np.any(q != np.round(q)):
        raise DataFormatError(f"{tab.where('q')}: row {int(np.flatnonzero(q != np.round(q))[0]) + 1}: "
                              "the quality is an integer (1 fix, 2 float, ..., 5 single)")
    ds["q"] = ("time", q.astype(int), {"units": "1", "long_name": "quality: 1 fix, 2 float, 3 sbas, 4 dgps, "
                                                                   "5 single, 6 ppp"})
    sp = _sigmas(tab, ("sde", "sdn", "sdu"), spec.position_sigma, "position_sigma", n, sigmas_required)
    if sp is not None:
        for j, c in enumerate("enu"):
            ds[f"sd{c}"] = ("time", sp[:, j], {"units": "m"})
    vel = _velocity(tab, lat, lon)
    if vel is not None:
        for j, c in enumerate("enu"):
            ds[f"v{c}"] = ("time", vel[:, j], {"units": "m/s", "long_name": {"e": "east", "n": "north",
                                                                              "u": "up"}[c] + " velocity"})
        sv = _sigmas(tab, ("sdve", "sdvn", "sdvu"), spec.velocity_sigma, "velocity_sigma", n, sigmas_required)
        if sv is not None:
            for j, c in enumerate("enu"):
                ds[f"sdv{c}"] = ("time", sv[:, j], {"units": "m/s"})
    ds["time"].attrs["time_system"] = "GPS"
    ds.attrs.update(time_system="GPS", file=tab.name, coordinates="llh", source_time_scale=spec.time.scale,
                    source_position=spec.position)
    return ds, ns


def read_fixes_table(source: Any, spec: FixTableSpec | None = None) -> xr.Dataset:
    """Read GNSS position (and velocity) fixes from a table (module docstring).

    Parameters
    ----------
    source : str, Path, pandas.DataFrame or xarray.Dataset
        The table.
    spec : FixTableSpec, optional
        Position kind, angle units, default sigmas, time scale, column names.

    Returns
    -------
    xarray.Dataset
        The layout of :func:`navsofe.io.pos.read_pos`: ``lat``, ``lon`` [rad], ``height`` [m,
        ellipsoidal], ``q``, ``sde``, ``sdn``, ``sdu`` [m] and, with velocity, ``ve``, ``vn``,
        ``vu`` [m/s] with ``sdve``, ``sdvn``, ``sdvu``; over ``time`` (GPST).

    Raises
    ------
    navsofe.errors.DataFormatError
        A missing or bad column, time not increasing (one line naming the file and the column).
    """
    spec = spec or FixTableSpec()
    tab = read_table(source, "GNSS fixes", spec.rename)
    ds, _ = _fix_dataset(tab, spec, sigmas_required=True)
    if tab.has("ns"):
        ds["ns"] = ("time", tab.numbers("ns").astype(int), {"units": "1", "long_name": "satellites used"})
    return ds


def read_reference_table(source: Any, spec: FixTableSpec | None = None) -> xr.Dataset:
    """Read a reference trajectory from a table (module docstring).

    Parameters
    ----------
    source : str, Path, pandas.DataFrame or xarray.Dataset
        The table.
    spec : FixTableSpec, optional
        Position kind, angle units, time scale, column names.

    Returns
    -------
    xarray.Dataset
        ``lat``, ``lon`` [rad], ``height`` [m, ellipsoidal], ``q`` (1 when absent) over ``time``
        (GPST); ``ve``, ``vn``, ``vu`` [m/s] and ``roll``, ``pitch``, ``heading`` [rad] when given.
    """
    spec = spec or FixTableSpec()
    tab = read_table(source, "reference", spec.rename)
    ds, _ = _fix_dataset(tab, spec, sigmas_required=False)
    f = units.to_si(f"1 {spec.angle_units}", "rad", "angle_units")
    for k in ("roll", "pitch", "heading"):
        if tab.has(k):
            ds[k] = ("time", tab.numbers(k, f), {"units": "rad"})
    return ds
