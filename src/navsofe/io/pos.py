"""RTKLIB ``.pos`` solution files (RTKLIB manual, App. B.5 "Solution file format").

The header line starting ``%  GPST`` (or ``%  UTC`` / ``%  JST``) names the columns. Supported:
time as ``YYYY/MM/DD HH:MM:SS.sss`` or ``WEEK TOW``; positions as latitude/longitude/height
(deg, deg, m) or ECEF x/y/z (m); then ``Q``, ``ns``, the standard deviations and, when present,
``age``, ``ratio`` and the velocity columns.

Returned Dataset over ``time`` (``datetime64[ns]`` on the file's time scale, ``attrs
time_system``): ``lat``, ``lon`` [rad] and ``height`` [m] (llh files) or ``ecef_x/y/z`` [m];
``q`` (1 fix, 2 float, 3 SBAS, 4 DGPS, 5 single, 6 PPP), ``ns``; ``sdn``, ``sde``, ``sdu``,
``sdne``, ``sdeu``, ``sdun`` [m] (RTKLIB's signed square roots of the covariances); ``vn``,
``ve``, ``vu`` [m/s] (north-east-up) and their sigmas when present.

Refused (:class:`~navsofe.errors.DataFormatError` naming the line): a field that is not a
finite number (``nan``, ``inf``: RTKLIB never writes them), and a record whose time is not
after the previous one's (a solution file is one pass in time; backwards or repeated time
means spliced or corrupt files).

Height: RTKLIB writes ellipsoidal height unless the solution was output with "height:
geodetic"; the rtklibexplorer files are the receiver's **mean-sea-level** height (SOURCE.md).
The reader cannot tell from the file, so ``height_reference`` ("ellipsoidal" or "msl", default
"ellipsoidal") is the caller's statement; it is stored in ``height.attrs``, and with
``geoid_undulation`` N [m] an MSL height is converted to ellipsoidal, h = H + N.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import xarray as xr

from navsofe.errors import DataFormatError
from navsofe.io.text import read_lines

__all__ = ["read_pos"]

_TIME_SCALES = {"GPST": "GPS", "UTC": "UTC", "JST": "JST"}


def read_pos(path: str | Path, *, height_reference: str = "ellipsoidal",
             geoid_undulation: float | None = None) -> xr.Dataset:
    """Read an RTKLIB ``.pos`` solution file (module docstring).

    Parameters
    ----------
    path : str or Path
        The file.
    height_reference : {"ellipsoidal", "msl"}
        What the file's height is (the caller's statement: the file cannot tell).
    geoid_undulation : float, optional
        N [m]: an MSL height becomes ellipsoidal, h = H + N.

    Returns
    -------
    xarray.Dataset
        Over ``time``: ``lat``, ``lon`` [rad], ``height`` [m] or ``ecef_x/y/z`` [m], ``q``,
        ``ns``, the standard deviations [m] and, when present, velocities [m/s].
    """
    if height_reference not in ("ellipsoidal", "msl"):
        raise ValueError(f"height_reference must be 'ellipsoidal' or 'msl', got {height_reference!r}")
    path = Path(path)
    lines = read_lines(path, "an RTKLIB .pos text file")
    header = None
    hline = 0
    for i, ln in enumerate(lines):
        if ln.startswith("%"):
            cols = ln[1:].split()
            if len(cols) > 3 and cols[0] in _TIME_SCALES:
                header, hline = cols, i
    if header is None:
        raise DataFormatError(f"{path.name}: line 1: no RTKLIB column header ('%  GPST  latitude(deg) ...')")
    scale = _TIME_SCALES[header[0]]
    names = header[1:]
    xyz = names[0].startswith("x-ecef")
    week_tow = False
    # with "WEEK TOW" time the header still says GPST once; the data then have 2 numeric time fields
    first = next((ln for ln in lines[hline + 1:] if ln.strip() and not ln.startswith("%")), None)
    if first is None:
        raise DataFormatError(f"{path.name}: line {hline + 2}: no solution records after the header")
    if "/" not in first.split()[0]:
        week_tow = True
    ntime = 2
    key_map = {"latitude(deg)": "lat", "longitude(deg)": "lon", "height(m)": "height", "x-ecef(m)": "ecef_x",
               "y-ecef(m)": "ecef_y", "z-ecef(m)": "ecef_z", "Q": "q", "ns": "ns", "age(s)": "age",
               "ratio": "ratio", "vn(m/s)": "vn", "ve(m/s)": "ve", "vu(m/s)": "vu", "sdvn": "sdvn", "sdve": "sdve",
               "sdvu": "sdvu", "sdvne": "sdvne", "sdveu": "sdveu", "sdvun": "sdvun", "sdx(m)": "sdx",
               "sdy(m)": "sdy", "sdz(m)": "sdz", "sdxy(m)": "sdxy", "sdyz(m)": "sdyz", "sdzx(m)": "sdzx",
               "vx(m/s)": "vx", "vy(m/s)": "vy", "vz(m/s)": "vz"}
    keys = [key_map.get(n, n.split("(")[0]) for n in names]
    times: list[np.datetime64] = []
    rows: list[list[float]] = []
    for i in range(hline + 1, len(lines)):
        ln = lines[i]
        if not ln.strip() or ln.startswith("%"):
            continue
        parts = ln.split()
        if len(parts) != ntime + len(keys):
            raise DataFormatError(f"{path.name}: line {i + 1}: {len(parts)} fields where {ntime + len(keys)} "
                                  f"are expected{' (truncated?)' if len(parts) < ntime + len(keys) else ''}")
        try:
            if week_tow:
                from navsofe.gpstime import GPS_EPOCH

                ns = int(parts[0]) * 604800 * 1_000_000_000 + round(float(parts[1]) * 1e9)
                t = GPS_EPOCH + np.timedelta64(ns, "ns")
            else:
                d, tm = parts[0].replace("/", "-"), parts[1]
                hh, mm, ss = tm.split(":")
                whole, _, frac = ss.partition(".")
                t = (np.datetime64(f"{d}T{int(hh):02d}:{int(mm):02d}:{int(whole):02d}", "ns")
                     + np.timedelta64(int((frac + "000000000")[:9]) if frac else 0, "ns"))
            row = [float(p) for p in parts[ntime:]]
        except ValueError:
            raise DataFormatError(f"{path.name}: line {i + 1}: cannot parse {ln[:60]!r}") from None
        bad = next((p for p, x in zip(parts[ntime:], row, strict=True) if not math.isfinite(x)), None)
        if bad is not None:
            raise DataFormatError(f"{path.name}: line {i + 1}: {bad!r} is not a finite number")
        if times and t <= times[-1]:
            raise DataFormatError(f"{path.name}: line {i + 1}: time {t} is not after the previous record's "
                                  f"{times[-1]} (time going backwards or repeated)")
        rows.append(row)
        times.append(t)
    if not rows:
        raise DataFormatError(f"{path.name}: line {hline + 2}: no solution records after the header")
    arr = np.array(rows)
    ds = xr.Dataset(coords={"time": np.array(times, dtype="datetime64[ns]")})
    units = {"lat": "rad", "lon": "rad", "height": "m", "q": "1", "ns": "1", "age": "s", "ratio": "1"}
    for j, k in enumerate(keys):
        v = arr[:, j]
        if k in ("lat", "lon"):
            v = np.deg2rad(v)
        unit = units.get(k, "m/s" if k.startswith(("v", "sdv")) else "m")
        if k in ("q", "ns"):
            v = v.astype(int)
        ds[k] = ("time", v, {"units": unit})
    if not xyz and "height" in ds:
        h = ds["height"].values
        ref = height_reference
        if height_reference == "msl" and geoid_undulation is not None:
            h = h + geoid_undulation
            ds["height_msl"] = ("time", ds["height"].values, {"units": "m", "long_name": "height above MSL"})
            ref = "ellipsoidal"
        ds["height"] = ("time", h, {"units": "m", "height_reference": ref,
                                    "long_name": "height above the WGS-84 ellipsoid" if ref == "ellipsoidal"
                                    else "height above mean sea level (as in the file)"})
        ds["lat"].attrs["long_name"] = "geodetic latitude"
        ds["lon"].attrs["long_name"] = "longitude"
    if "q" in ds:
        ds["q"].attrs["long_name"] = "quality: 1 fix, 2 float, 3 sbas, 4 dgps, 5 single, 6 ppp"
    if "vn" in ds:
        for k in ("vn", "ve", "vu"):
            ds[k].attrs["long_name"] = {"vn": "north", "ve": "east", "vu": "up"}[k] + " velocity"
    ds["time"].attrs["time_system"] = scale
    ds.attrs.update(time_system=scale, file=str(path), coordinates="ecef" if xyz else "llh")
    return ds
