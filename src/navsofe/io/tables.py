"""Tables of recorded data as users bring them: the column, unit and time-scale declarations.

A table is a CSV file (``.csv``, ``.txt``; a header line names the columns), a Parquet file
(``.parquet``, ``.pq``; read with pyarrow), a netCDF file (``.nc``: its Dataset, e.g. a navsofe
solution or trajectory), a pandas DataFrame or an xarray Dataset (its
one-dimensional variables and coordinates are columns; a two-dimensional ``name`` (time, 3) is
the three columns ``name_x``, ``name_y``, ``name_z``). Every schema (:mod:`navsofe.io.schemas`
and the readers built on this module) names its columns; the configuration may rename them
(``columns = {time = "t_s", gyro_x = "wx"}``: canonical name = the table's name).

Time is declared, never guessed (:class:`TimeSpec`, configuration keys :data:`TIME_KEYS`):

* ``time_scale = "gps"``: GPST, as seconds since 1980-01-06 00:00:00 (numbers) or as calendar
  date-times on the GPS scale (ISO 8601 text or datetime64 values);
* ``time_scale = "utc"``: UTC, as POSIX seconds since 1970-01-01 (numbers) or calendar
  date-times; GPST = UTC + the leap seconds, from :data:`navsofe.gpstime.LEAP_SECONDS` or
  ``leap_seconds`` (the stated GPS - UTC [s], needed after
  :data:`navsofe.gpstime.LEAP_SECONDS_KNOWN_UNTIL`);
* ``time_scale = "boot"``: a receiver's or logger's clock since power-up (numbers only);
  GPST = t + ``boot_offset`` (the GPS time of the clock's zero: seconds since the GPS epoch,
  or a GPST date-time text).

Numeric times are in ``time_units`` (``"s"``, ``"ms"``, ``"us"``, ``"ns"``; default s);
``time_offset`` [s] is then added (a known latency). The times must increase strictly.

A missing or non-numeric column, a value that is not finite, an unknown unit, a time that
does not increase: a :class:`~navsofe.errors.DataFormatError` of one line naming the file (or
the DataFrame) and the column (exit status 2 on the command line).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from navsofe import units
from navsofe.config import Table
from navsofe.errors import DataFormatError
from navsofe.gpstime import GPS_EPOCH, LEAP_SECONDS_KNOWN_UNTIL, gps_minus_utc

__all__ = ["TIME_KEYS", "TABLE_KEYS", "TimeSpec", "TableData", "read_table", "time_spec", "column_names",
           "unit_factor", "axes_matrix", "table_source"]

#: The configuration keys of a table's time declaration (any table of a processing configuration)
TIME_KEYS = {"time_scale", "time_units", "leap_seconds", "boot_offset", "time_offset"}
#: The keys of any table input: the file and its column names, plus :data:`TIME_KEYS`
TABLE_KEYS = {"table", "columns"} | TIME_KEYS

_TIME_UNITS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
_POSIX_EPOCH = np.datetime64("1970-01-01T00:00:00", "ns")


@dataclass(frozen=True)
class TimeSpec:
    """How a table's time column maps to GPST (module docstring).

    ``scale``: "gps", "utc" or "boot"; ``units``: of numeric times; ``leap_seconds``: GPS - UTC
    [s] when stated (else the leap-second table); ``boot_offset``: GPS time [s since the GPS
    epoch] of the boot clock's zero; ``offset``: added to every time [s].
    """

    scale: str = "gps"
    units: str = "s"
    leap_seconds: int | None = None
    boot_offset: float | None = None
    offset: float = 0.0

    def __post_init__(self) -> None:
        if self.scale not in ("gps", "utc", "boot"):
            raise ValueError(f"time scale must be 'gps', 'utc' or 'boot', got {self.scale!r}")
        if self.units not in _TIME_UNITS:
            raise ValueError(f"time units must be one of {', '.join(_TIME_UNITS)}, got {self.units!r}")
        if self.scale == "boot" and self.boot_offset is None:
            raise ValueError("time scale 'boot' needs boot_offset (the GPS time of the clock's zero)")

    def to_gps_ns(self, values: Any, where: str) -> np.ndarray:
        """Integer nanoseconds since the GPS epoch (GPST) of a time column.

        Parameters
        ----------
        values : array_like
            The column: numbers in ``units``, or date-times (datetime64, ISO 8601 text).
        where : str
            ``"<file>: column 'time'"`` for the messages.

        Returns
        -------
        numpy.ndarray of int64
            GPST [ns since 1980-01-06], ``offset`` included.
        """
        v = np.asarray(values)
        if v.dtype.kind in "iuf":
            x = v.astype(float) if v.dtype.kind == "f" else v
            if v.dtype.kind == "f" and not np.all(np.isfinite(x)):
                i = int(np.flatnonzero(~np.isfinite(x))[0])
                raise DataFormatError(f"{where}: row {i + 1}: {float(x[i])} is not a finite time")
            mult = _TIME_UNITS[self.units]
            if v.dtype.kind == "f":  # whole units and the fraction apart: every ns a float64 holds
                whole = np.floor(x)
                ns = whole.astype(np.int64) * mult + np.round((x - whole) * mult).astype(np.int64)
            else:
                ns = x.astype(np.int64) * mult
            if self.scale == "gps":
                gps = ns
            elif self.scale == "boot":
                gps = ns + int(round(self.boot_offset * 1e9))
            else:
                gps = self._utc_to_gps(_POSIX_EPOCH + ns.astype("timedelta64[ns]"), where)
        else:
            if self.scale == "boot":
                raise DataFormatError(f"{where}: time_scale 'boot' takes numbers (clock time since power-up "
                                      f"in {self.units}), got date-times such as {_show(v.flat[0])}")
            try:
                dt = np.asarray(v, dtype="datetime64[ns]") if v.dtype.kind == "M" else \
                    np.array([np.datetime64(str(s).strip().rstrip("Z"), "ns") for s in v.ravel()])
            except ValueError:
                bad = next(s for s in v.ravel() if not _is_datetime(s))
                raise DataFormatError(f"{where}: {_show(bad)} is neither a number nor an ISO 8601 date-time") from None
            if np.any(np.isnat(dt)):
                raise DataFormatError(f"{where}: row {int(np.flatnonzero(np.isnat(dt))[0]) + 1}: missing time")
            rel = (dt - GPS_EPOCH).astype(np.int64)
            gps = rel if self.scale == "gps" else self._utc_to_gps(dt, where)
        return gps + int(round(self.offset * 1e9))

    def _utc_to_gps(self, utc: np.ndarray, where: str) -> np.ndarray:
        rel = (utc - GPS_EPOCH).astype("timedelta64[ns]").astype(np.int64)
        if self.leap_seconds is not None:
            return rel + int(self.leap_seconds) * 1_000_000_000
        if utc.size and (np.min(utc) < GPS_EPOCH or np.max(utc) >= LEAP_SECONDS_KNOWN_UNTIL):
            raise DataFormatError(f"{where}: UTC times {np.min(utc)} .. {np.max(utc)} reach outside the "
                                  f"leap-second table (1980-01-06 .. {str(LEAP_SECONDS_KNOWN_UNTIL)[:10]}); "
                                  "state leap_seconds (GPS - UTC, s)")
        return rel + gps_minus_utc(utc) * 1_000_000_000

    def to_gps_seconds(self, values: Any, where: str) -> np.ndarray:
        """GPST [s since the GPS epoch] of a time column (:meth:`to_gps_ns` as float).

        Parameters
        ----------
        values : array_like
            The column.
        where : str
            For the messages.

        Returns
        -------
        numpy.ndarray
            GPST [s].
        """
        return self.to_gps_ns(values, where) * 1e-9


def _is_datetime(s: Any) -> bool:
    try:
        np.datetime64(str(s).strip().rstrip("Z"), "ns")
        return True
    except ValueError:
        return False


@dataclass
class TableData:
    """A table read from any source: ``columns`` (name -> NumPy array), ``name`` (the file or
    "<what> DataFrame", for the messages), ``rename`` (canonical -> the table's column name)."""

    columns: dict[str, np.ndarray]
    name: str
    rename: dict[str, str] = field(default_factory=dict)
    #: columns that held time-zone-aware date-times (now naive UTC): only ``time_scale = "utc"`` takes them
    utc_columns: set[str] = field(default_factory=set)

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def column_name(self, canonical: str) -> str:
        """The table's own name of a canonical column."""
        return self.rename.get(canonical, canonical)

    def where(self, canonical: str) -> str:
        """``"<file>: column '<name>'"``."""
        return f"{self.name}: column {self.column_name(canonical)!r}"

    def has(self, canonical: str) -> bool:
        """Whether the table has the column."""
        return self.column_name(canonical) in self.columns

    def raw(self, canonical: str) -> np.ndarray:
        """A column as stored (any dtype); a missing one is an error naming it."""
        name = self.column_name(canonical)
        if name not in self.columns:
            have = ", ".join(list(self.columns)[:12]) + (", ..." if len(self.columns) > 12 else "")
            raise DataFormatError(f"{self.name}: no column {name!r} (it has: {have})")
        return self.columns[name]

    def numbers(self, canonical: str, factor: float = 1.0) -> np.ndarray:
        """A numeric column as float, times ``factor``; text or a value that is not finite is an
        error naming the column and the first bad row."""
        v = self.raw(canonical)
        if v.dtype.kind not in "iuf":
            try:
                v = v.astype(float)
            except (TypeError, ValueError):
                i = next(i for i, s in enumerate(v) if not _is_float(s))
                raise DataFormatError(f"{self.where(canonical)}: row {i + 1}: {_show(v[i])} is not a number") from None
        v = np.asarray(v, dtype=float)
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise DataFormatError(f"{self.where(canonical)}: row {bad[0] + 1}: {float(v[bad[0]])} is not a finite number "
                                  f"({bad.size} such rows)")
        return v * factor

    def gps_ns(self, spec: TimeSpec, canonical: str = "time") -> np.ndarray:
        """The time column as GPST [ns], checked to increase strictly.

        Parameters
        ----------
        spec : TimeSpec
            The declared time scale.
        canonical : str
            The time column.

        Returns
        -------
        numpy.ndarray of int64
            GPST [ns since the GPS epoch].
        """
        if self.column_name(canonical) in self.utc_columns and spec.scale != "utc":
            raise DataFormatError(f"{self.where(canonical)}: time-zone-aware date-times are UTC, but the declared "
                                  f"time_scale is {spec.scale!r} (declare 'utc')")
        ns = spec.to_gps_ns(self.raw(canonical), self.where(canonical))
        dec = np.flatnonzero(np.diff(ns) <= 0)
        if dec.size:
            i = int(dec[0]) + 1
            raise DataFormatError(f"{self.where(canonical)}: row {i + 1}: time does not increase "
                                  f"({_show(self.raw(canonical)[i - 1])} -> {_show(self.raw(canonical)[i])}; sort the table, "
                                  "remove repeated rows)")
        if len(ns) < 2:
            raise DataFormatError(f"{self.where(canonical)}: {len(ns)} rows; a table needs at least 2")
        return ns


def _show(x: Any) -> str:
    """A cell for a message: its Python value's repr (no NumPy type names)."""
    return repr(x.item() if isinstance(x, np.generic) else x)


def _is_float(s: Any) -> bool:
    try:
        float(s)
        return True
    except (TypeError, ValueError):
        return False


def _column(series) -> np.ndarray:
    """A DataFrame column as a NumPy array; time-zone-aware date-times as naive UTC datetime64."""
    import pandas as pd

    if isinstance(series.dtype, pd.DatetimeTZDtype):
        return series.dt.tz_convert("UTC").dt.tz_localize(None).to_numpy(dtype="datetime64[ns]")
    return series.to_numpy()


def _from_dataset(ds) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for name in list(ds.coords) + list(ds.data_vars):
        v = ds[name]
        if v.ndim == 1:
            out[str(name)] = np.asarray(v.values)
        elif v.ndim == 2 and v.shape[1] == 3:
            for j, c in enumerate("xyz"):
                out[f"{name}_{c}"] = np.asarray(v.values[:, j])
    return out


def read_table(source: Any, what: str, rename: Mapping[str, str] | None = None) -> TableData:
    """Read a table from a file or take it from a DataFrame or Dataset (module docstring).

    Parameters
    ----------
    source : str, Path, pandas.DataFrame or xarray.Dataset
        A ``.csv``/``.txt`` (header line, comma-separated; ``#`` comment lines),
        ``.parquet``/``.pq`` or ``.nc`` file, or the data themselves.
    what : str
        What the table holds ("IMU", "GNSS fixes", ...), for the messages about data in memory.
    rename : mapping, optional
        Canonical column name -> the table's name.

    Returns
    -------
    TableData
        The columns as NumPy arrays.

    Raises
    ------
    navsofe.errors.DataFormatError
        An unreadable file, an unknown suffix, an empty table (one line naming the file).
    """
    import pandas as pd
    import xarray as xr

    rename = dict(rename or {})
    if isinstance(source, pd.DataFrame):
        df = source
        if "time" not in df.columns and df.index.name is not None:
            df = df.reset_index()
        cols = {str(c): _column(df[c]) for c in df.columns}
        name = f"the {what} DataFrame"
    elif isinstance(source, xr.Dataset):
        cols, name, df = _from_dataset(source), f"the {what} Dataset", None
    elif isinstance(source, str | Path):
        path = Path(source)
        name = path.name
        suffix = path.suffix.lower()
        if not path.is_file():
            raise DataFormatError(f"{name}: no such file ({path})")
        try:
            if suffix in (".csv", ".txt"):
                df = pd.read_csv(path, comment="#", skipinitialspace=True)
            elif suffix in (".parquet", ".pq"):
                df = pd.read_parquet(path, engine="pyarrow")
            elif suffix == ".nc":  # a netCDF Dataset (a navsofe solution or trajectory, ...)
                with xr.open_dataset(path, engine="h5netcdf") as ds:
                    return _checked(_from_dataset(ds.load()), name, rename)
            else:
                raise DataFormatError(f"{name}: unknown table suffix {suffix!r} (expected .csv, .txt, .parquet, .pq, "
                                      ".nc)")
        except DataFormatError:
            raise
        except ImportError as exc:
            raise DataFormatError(f"{name}: reading Parquet needs pyarrow ({exc})") from None
        except Exception as exc:  # pandas/pyarrow parse errors of many kinds
            msg = " ".join(str(exc).split())[:160]
            raise DataFormatError(f"{name}: cannot read the table ({type(exc).__name__}: {msg})") from None
        df.columns = [str(c).strip() for c in df.columns]
        cols = {c: _column(df[c]) for c in df.columns}
    else:
        raise TypeError(f"a {what} table must be a file name, a pandas DataFrame or an xarray Dataset, "
                        f"got {type(source).__name__}")
    utc = {str(c) for c in df.columns if isinstance(df[c].dtype, pd.DatetimeTZDtype)} if df is not None else set()
    return _checked(cols, name, rename, utc)


def _checked(cols: dict[str, np.ndarray], name: str, rename: dict[str, str], utc: set[str] = frozenset()) -> TableData:
    if not cols or not len(next(iter(cols.values()))):
        raise DataFormatError(f"{name}: an empty table (no rows)")
    return TableData(cols, name, rename, set(utc))


def column_names(t: Table, allowed: Iterable[str]) -> dict[str, str]:
    """The ``columns`` key of a configuration table: canonical name -> the table's name.

    Parameters
    ----------
    t : navsofe.config.Table
        The configuration table.
    allowed : iterable of str
        The schema's canonical column names.

    Returns
    -------
    dict
        The renames (empty when the key is absent).
    """
    value = t.get("columns", {})
    allowed = sorted(allowed)
    if not isinstance(value, dict):
        raise t.error("columns", f"expected a table {{canonical = 'name in the file'}}, got {value!r}")
    for k, v in value.items():
        if k not in allowed:
            raise t.error("columns", f"unknown column {k!r} (the schema's columns: {', '.join(allowed)})")
        if not isinstance(v, str) or not v:
            raise t.error("columns", f"{k}: expected the table's column name (a string), got {v!r}")
    return dict(value)


def time_spec(t: Table) -> TimeSpec:
    """The time declaration (:data:`TIME_KEYS`) of a configuration table.

    Parameters
    ----------
    t : navsofe.config.Table
        The configuration table.

    Returns
    -------
    TimeSpec
        Its scale, units, leap seconds, boot offset and time offset (default: GPST seconds).
    """
    scale = t.choice("time_scale", ("gps", "utc", "boot"), "gps")
    tu = t.choice("time_units", tuple(_TIME_UNITS), "s")
    leap = t.integer("leap_seconds", None, minimum=0)
    boot = None
    if scale == "boot":
        value = t.lookup("boot_offset", None)
        if value is None:
            raise t.error("boot_offset", "needed with time_scale = 'boot' (the GPS time of the clock's zero: "
                                         "seconds since 1980-01-06, or a GPST date-time text)")
        if isinstance(value, str) and "-" in value[1:] and ":" in value:
            try:
                boot = float((np.datetime64(value.strip().rstrip("Z"), "ns") - GPS_EPOCH).astype(np.int64)) * 1e-9
            except ValueError:
                raise t.error("boot_offset", f"{value!r} is not an ISO 8601 date-time") from None
        else:
            boot = t.quantity("boot_offset", "s")
    elif "boot_offset" in t:
        raise t.error("boot_offset", f"only with time_scale = 'boot' (this table's is {scale!r})")
    if leap is not None and scale != "utc":
        raise t.error("leap_seconds", f"only with time_scale = 'utc' (this table's is {scale!r})")
    return TimeSpec(scale, tu, leap, boot, t.quantity("time_offset", "s", 0.0))


def unit_factor(unit: str, expected: str, where: str) -> float:
    """The factor from a declared unit to SI, checked against the expected dimension.

    Parameters
    ----------
    unit : str
        The declared unit ("deg/s", "g", "mg", "m/s^2", ...).
    expected : str
        An SI unit of the right dimension ("rad/s").
    where : str
        For the message ("<file>: [imu] gyro_units").

    Returns
    -------
    float
        SI value per unit.
    """
    return units.to_si(f"1 {unit}", expected, where)


_AXIS = {"F": (0, 1.0), "B": (0, -1.0), "R": (1, 1.0), "L": (1, -1.0), "D": (2, 1.0), "U": (2, -1.0)}


def axes_matrix(axes: str | Sequence[str], where: str) -> np.ndarray:
    """The signed permutation from a table's x, y, z axes to forward-right-down (FRD).

    Parameters
    ----------
    axes : str or sequence of str
        Three letters, what the table's x, y, z point to: F/B (forward/back), R/L (right/left),
        D/U (down/up) -- "FRD" (identity), "FLU", "RFU", ...; each of the three directions once.
    where : str
        For the message.

    Returns
    -------
    numpy.ndarray
        M (3, 3), v_FRD = M v_table.
    """
    letters = "".join(axes) if not isinstance(axes, str) else axes
    letters = letters.upper()
    if len(letters) != 3 or any(c not in _AXIS for c in letters) or \
            sorted(_AXIS[c][0] for c in letters) != [0, 1, 2]:
        raise DataFormatError(f"{where}: {axes!r}: expected three letters F/B, R/L, D/U, one of each "
                              "(e.g. 'FRD', 'FLU', 'RFU')")
    m = np.zeros((3, 3))
    for col, c in enumerate(letters):
        row, sign = _AXIS[c]
        m[row, col] = sign
    return m


def table_source(t: Table, given: Any = None, key: str = "table") -> Any:
    """The table's data: the object given through the Python API, else the file of ``key``.

    Parameters
    ----------
    t : navsofe.config.Table
        The configuration table.
    given : str, Path, DataFrame, Dataset, optional
        Data passed by the caller (they take precedence over the file).
    key : str
        The file's key.

    Returns
    -------
    str, Path, DataFrame or Dataset
        What :func:`read_table` takes.
    """
    if given is not None:
        if isinstance(given, str | Path):
            p = Path(given)
            if not p.is_file():
                raise DataFormatError(f"{p.name}: no such file ({p})")
        return given
    return t.file(key, search_parents=True)
