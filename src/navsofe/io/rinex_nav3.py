"""RINEX 3 navigation files of every system: GPS, Galileo, BeiDou, QZSS (Keplerian) and GLONASS (state vectors).

navsofe reads the records itself (the file's structure is checked by the same walk that reads
it, so a malformed record names its line): a record starts with ``Snn yyyy mm dd hh mm ss`` and
three fields of 19 characters, then 7 (Keplerian) or 3 (GLONASS, SBAS) "broadcast orbit" lines
of up to four 19-character fields from column 5 (RINEX 3.04 §6, Tables A6, A8, A10, A14).

Returned: ``{system letter: record table}``.

* Keplerian systems: the table of :mod:`navsofe.io.navrecords` (the fields in file order under the
  GPS names; their meaning per system is in :mod:`navsofe.io.ubx_gnss`'s docstring). The epoch
  (time of clock) is on the system's time: GPST (G, J), GST (E, = GPST), BDT (C: the table is
  then on BDT and ``GPSWeek`` holds the BDT week + 1356, as :class:`navsofe.gnss.systems.BeidouEphemeris`
  expects).
* GLONASS: ``sv``, ``toc`` (GPST), ``t_toe`` = t_b [s since the GPS epoch, GPST], ``tau_n`` (the
  file's -TauN) [s], ``gamma_n`` [1], ``x``, ``y``, ``z`` [m], ``vx``, ``vy``, ``vz`` [m/s], ``ax``,
  ``ay``, ``az`` [m/s^2] (the file's km, km/s, km/s^2 converted), ``health``, ``channel``. The
  epoch is UTC(SU) in the file; GPST = UTC + the leap seconds, from the header's ``LEAP SECONDS``
  or else ``leap_seconds`` (the caller's statement; never guessed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from navsofe.errors import DataFormatError
from navsofe.gpstime import datetime64_to_gps_seconds
from navsofe.io.navrecords import NAV_FIELDS, nav_records
from navsofe.io.text import read_lines

__all__ = ["read_rinex3_nav", "GLONASS_FIELDS"]

_LINES = {"G": 7, "E": 7, "C": 7, "J": 7, "I": 7, "R": 3, "S": 3}
#: GLONASS record fields in file order (RINEX 3.04 Table A10)
GLONASS_FIELDS = ["tau_n", "gamma_n", "frame_time", "x", "vx", "ax", "health", "y", "vy", "ay", "channel",
                  "z", "vz", "az", "age"]
_GLO_UNITS = {"tau_n": "s", "gamma_n": "1", "frame_time": "s", "x": "m", "vx": "m/s", "ax": "m/s^2", "health": "1",
              "y": "m", "vy": "m/s", "ay": "m/s^2", "channel": "1", "z": "m", "vz": "m/s", "az": "m/s^2",
              "age": "day"}


def _num(text: str) -> float:
    s = text.strip()
    return float(s.replace("D", "E").replace("d", "e")) if s else np.nan


def read_rinex3_nav(path: str | Path, *, leap_seconds: int | None = None) -> dict[str, xr.Dataset]:
    """Read a RINEX 3 navigation file (any system or mixed) into record tables per system.

    Parameters
    ----------
    path : str or Path
        The file (``.gz`` is decompressed).
    leap_seconds : int, optional
        GPST - UTC [s], needed for GLONASS (on UTC) when the header does not declare it.

    Returns
    -------
    dict of str to xarray.Dataset
        System letter ("G", "E", "C", "R", ...) -> its record table (module docstring).

    Raises
    ------
    navsofe.errors.DataFormatError
        Not a RINEX 3 navigation file, or a malformed line (named by its number).
    """
    path = Path(path)
    lines = read_lines(path, "a RINEX text file")
    if not lines or "RINEX VERSION" not in lines[0][60:]:
        raise DataFormatError(f"{path.name}: line 1: not a RINEX file ('RINEX VERSION / TYPE' missing)")
    try:
        version = float(lines[0][:9])
    except ValueError:
        raise DataFormatError(f"{path.name}: line 1: bad RINEX version {lines[0][:9]!r}") from None
    if version < 3 or lines[0][20:21] != "N":
        raise DataFormatError(f"{path.name}: line 1: not a RINEX 3 navigation file (version {version}, "
                              f"type {lines[0][20:21]!r})")
    end = next((i + 1 for i, ln in enumerate(lines) if "END OF HEADER" in ln[60:]), None)
    if end is None:
        raise DataFormatError(f"{path.name}: no 'END OF HEADER' line")
    for ln in lines[:end]:
        if "LEAP SECONDS" in ln[60:]:
            try:
                leap_seconds = int(ln[:6])
            except ValueError:
                pass
    recs: dict[str, list] = {}
    i, n = end, len(lines)
    while i < n:
        ln = lines[i]
        if not ln.strip():
            i += 1
            continue
        sys_ = ln[:1]
        if sys_ not in _LINES:
            raise DataFormatError(f"{path.name}: line {i + 1}: expected a record start 'Snn yyyy mm dd ...', "
                                  f"got {ln[:23]!r}")
        nl = _LINES[sys_]
        if i + nl > n - 1:
            raise DataFormatError(f"{path.name}: line {n}: file ends inside the record started at line {i + 1}")
        try:
            prn = int(ln[1:3])
            y, mo, d, hh, mi, ss = (int(ln[a:b]) for a, b in ((4, 8), (9, 11), (12, 14), (15, 17), (18, 20),
                                                              (21, 23)))
            vals = [_num(ln[23 + 19 * k: 42 + 19 * k]) for k in range(3)]
            for k in range(1, nl + 1):
                row = lines[i + k]
                vals += [_num(row[4 + 19 * j: 23 + 19 * j]) for j in range(4)]
        except (ValueError, IndexError):
            raise DataFormatError(f"{path.name}: line {i + 1}: bad navigation record starting {ln[:23]!r}") from None
        toc = np.datetime64(f"{y:04d}-{mo:02d}-{d:02d}T{hh:02d}:{mi:02d}:{ss:02d}", "ns")
        recs.setdefault(sys_, []).append((f"{sys_}{prn:02d}", toc, vals))
        i += nl + 1
    out: dict[str, xr.Dataset] = {}
    for sys_, rows in recs.items():
        if sys_ in ("G", "E", "C", "J", "I"):
            vals = [r[2][: len(NAV_FIELDS)] + [np.nan] * (len(NAV_FIELDS) - len(r[2][: len(NAV_FIELDS)])) for r in rows]
            if sys_ == "C":
                for v in vals:
                    v[NAV_FIELDS.index("GPSWeek")] += 1356  # BDT week -> continuous weeks from the GPS epoch
            ds = nav_records([r[0] for r in rows], [r[1] for r in rows], vals)
            ds.attrs.update(system=sys_, time_system={"C": "BDT", "E": "GST"}.get(sys_, "GPS"))
        elif sys_ == "R":
            if leap_seconds is None:
                raise DataFormatError(f"{path.name}: GLONASS records are on UTC and the header has no LEAP SECONDS; "
                                      "pass leap_seconds (GPST - UTC)")
            ds = _glonass_table(rows, leap_seconds)
        else:
            continue
        ds.attrs.update(file=str(path), reader="navsofe RINEX 3 navigation reader", version=version)
        out[sys_] = ds
    if not out:
        raise DataFormatError(f"{path.name}: no navigation records")
    return out


def _glonass_table(rows, leap: int) -> xr.Dataset:
    arr = np.array([r[2][: len(GLONASS_FIELDS)] for r in rows], dtype=float)
    toc = np.array([r[1] for r in rows], dtype="datetime64[ns]") + np.timedelta64(int(leap), "s")
    order = np.lexsort((toc.astype(np.int64), np.array([r[0] for r in rows])))
    ds = xr.Dataset(coords={"record": np.arange(len(rows))})
    ds["sv"] = ("record", np.array([rows[k][0] for k in order], dtype="U3"))
    ds["toc"] = ("record", toc[order], {"long_name": "t_b, GPST"})
    ds["t_toe"] = ("record", datetime64_to_gps_seconds(toc[order]), {"units": "s since 1980-01-06 GPST"})
    for j, name in enumerate(GLONASS_FIELDS):
        v = arr[order, j]
        if name in ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az"):
            v = v * 1e3
        ds[name] = ("record", v, {"units": _GLO_UNITS[name]})
    ds.attrs.update(system="R", time_system="GPS", leap_seconds=int(leap))
    return ds
