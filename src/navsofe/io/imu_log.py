"""Raw IMU CSV logs with RTKLIB ``str2str`` time-tag files (the rtklibexplorer GNSS_IMU format).

CSV: no header, 7 columns per line -- accelerometer x, y, z in **g**, gyro x, y, z in **deg/s**,
and the IMU tick in **ms since power-up** (not GPS time). Logging starts and stops in the middle
of lines, so the first line is always dropped (as the data author's converter does) and the last
one when it is incomplete; any other malformed line raises
:class:`~navsofe.errors.DataFormatError` with its line number, and so does a ``nan`` or ``inf``
(the sensor never writes them: they mean a corrupt log) and a tick that does not increase
(time going backwards or repeated).

Tag file (``*.tag``, RTKLIB ``strsvr`` time tags): a 60-byte ASCII header, ``uint32`` tick_f,
``uint32`` time (whole seconds since 1970-01-01 *counted on the GPS scale*), ``float64`` fraction,
then 8-byte records ``<uint32 tick_ms, uint32 file_offset>`` (little-endian).

Time mapping (the data author's): ``start`` = time + fraction; ``end = start + tick_ms[-1]/1000``
(the last tag record); the IMU ticks are mapped linearly,
``t = start + (tick - tick_0) (end - start)/(tick_last - tick_0) + time_offset``. The author's drive
configuration uses ``time_offset = -0.125 s`` ("logging delay"), the walk 0 s; navsofe applies only
what the caller passes.

Units out: specific force ``accel`` [m/s^2] (1 g = 9.80665 m/s^2, the standard gravity; the
sensor's own scale factor is *not* calibrated, at rest |f| is about 1.013 g on these logs),
angular rate ``gyro`` [rad/s]; both in the **sensor** frame (see SOURCE.md for the rotation to body).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from navsofe.errors import DataFormatError
from navsofe.gpstime import GPS_EPOCH, unix_gps_to_gps_seconds
from navsofe.io.text import read_bytes, read_lines

__all__ = ["TimeTag", "read_time_tag", "read_imu_log", "STANDARD_GRAVITY"]

#: Standard gravity used to convert g to m/s^2 (CGPM 1901)
STANDARD_GRAVITY = 9.80665


@dataclass
class TimeTag:
    """An RTKLIB time-tag file: header text, tick_f, start [GPS s], records (n, 2): tick_ms, offset."""

    header: str
    tick_f: int
    start_gps: float
    records: np.ndarray
    file: str
    start_ns: int = 0  # start in integer ns since the GPS epoch

    @property
    def end_gps(self) -> float:
        """Start plus the last record's tick [GPS s]."""
        return self.start_gps + float(self.records[-1, 0]) / 1000.0 if len(self.records) else self.start_gps


def read_time_tag(path: str | Path) -> TimeTag:
    """Read an RTKLIB ``.tag`` file (layout in the module docstring)."""
    path = Path(path)
    b = read_bytes(path)
    if len(b) < 76:
        raise DataFormatError(f"{path.name}: record 0: {len(b)} bytes, shorter than the 76-byte tag header")
    head = b[:60].rstrip(b"\x00").decode("ascii", errors="replace")
    if not head.startswith("TIMETAG"):
        raise DataFormatError(f"{path.name}: record 0: header {head[:20]!r} is not 'TIMETAG RTKLIB ...'")
    tick_f, t_int = struct.unpack("<II", b[60:68])
    (frac,) = struct.unpack("<d", b[68:76])
    if not 0.0 <= frac < 1.0:
        raise DataFormatError(f"{path.name}: record 0: fraction of second {frac} outside [0, 1)")
    body = b[76:]
    if len(body) % 8:
        n = len(body) // 8
        raise DataFormatError(f"{path.name}: record {n + 1}: truncated ({len(body) % 8} of 8 bytes)")
    rec = np.frombuffer(body, dtype="<u4").reshape(-1, 2).astype(np.int64)
    bad = np.nonzero(np.diff(rec[:, 0]) < 0)[0]
    if bad.size:
        raise DataFormatError(f"{path.name}: record {bad[0] + 2}: tick decreases ({rec[bad[0], 0]} -> {rec[bad[0] + 1, 0]})")
    start_ns = (int(t_int) - 315964800) * 1_000_000_000 + int(round(frac * 1e9))
    return TimeTag(head, int(tick_f), float(unix_gps_to_gps_seconds(t_int + frac)), rec, str(path), start_ns)


def _row(line: str) -> list[float] | None:
    """The 7 numbers of a line, or None."""
    parts = line.split(",")
    if len(parts) != 7:
        return None
    try:
        return [float(p) for p in parts]
    except ValueError:
        return None


def _parse_rows(lines: list[str], name: str) -> np.ndarray:
    """The (m, 7) numbers of the lines after the first (the last too when complete); any
    other line that is not 7 comma-separated numbers raises DataFormatError naming it.

    NumPy's parser reads the lines at once (the same correctly rounded values as float());
    when it refuses them, a line-by-line pass finds the line to name."""
    last = len(lines) - 1
    while last > 0 and not lines[last].strip():
        last -= 1
    keep = lines[1:last + (1 if _row(lines[last]) is not None else 0)]  # drop line 1, the last if incomplete
    try:
        v = np.loadtxt(keep, delimiter=",", comments=None, ndmin=2) if keep else np.empty((0, 7))
        if v.shape == (len(keep), 7):
            return v
    except ValueError:
        pass
    rows = []
    for i, ln in enumerate(keep, start=1):
        r = _row(ln)
        if r is None:
            raise DataFormatError(f"{name}: line {i + 1}: expected 7 comma-separated numbers, got {ln[:60]!r}")
        rows.append(r)
    return np.array(rows).reshape(-1, 7)


def read_imu_log(path: str | Path, tag: str | Path | TimeTag | None = None, *, time_offset: float = 0.0) -> xr.Dataset:
    """Read a raw IMU CSV log and map its ticks to GPS time with the tag file.

    Parameters
    ----------
    path : str or Path
        The CSV log.
    tag : str, Path or TimeTag, optional
        The time-tag file (default ``<path>.tag``) or its contents.
    time_offset : float
        Added to every GPS time [s] (a known latency of the log).

    Returns
    -------
    xarray.Dataset
        Over ``time`` (``datetime64[ns]``, GPST): ``accel`` (time, axis) [m/s^2], ``gyro``
        (time, axis) [rad/s], ``tick`` [ms] and ``t_gps`` [s since the GPS epoch]; ``axis`` =
        x, y, z of the sensor frame.
    """
    path = Path(path)
    lines = read_lines(path, "an IMU CSV log")
    if tag is None:
        tag = path.with_name(path.name + ".tag")
    tt = tag if isinstance(tag, TimeTag) else read_time_tag(tag)
    if len(lines) < 3:
        raise DataFormatError(f"{path.name}: line {len(lines)}: fewer than 3 lines of IMU data")
    v = _parse_rows(lines, path.name)
    nonfinite = np.nonzero(~np.all(np.isfinite(v), axis=1))[0]
    if nonfinite.size:
        i = int(nonfinite[0] + 1)  # row k of v is line k + 2 (line 1 is dropped)
        raise DataFormatError(f"{path.name}: line {i + 1}: a value that is not a finite number in {lines[i][:60]!r} "
                              f"({nonfinite.size} such lines)")
    tick = v[:, 6]
    dec = np.nonzero(np.diff(tick) <= 0)[0]
    if dec.size:
        i = int(dec[0] + 2)
        raise DataFormatError(f"{path.name}: line {i + 1}: IMU tick {tick[dec[0] + 1]:.0f} does not increase "
                              f"(previous {tick[dec[0]]:.0f})")
    start, end = tt.start_gps, tt.end_gps
    span = tick[-1] - tick[0]
    if span <= 0 or end <= start:
        raise DataFormatError(f"{path.name}: cannot map ticks to time (tick span {span}, tag span {end - start} s)")
    t = start + (tick - tick[0]) * (end - start) / span + time_offset
    # exact integer ns: start_ns + the mapped tick interval
    ns = tt.start_ns + np.round(((tick - tick[0]) * (end - start) / span + time_offset) * 1e9).astype(np.int64)
    ds = xr.Dataset(coords={"time": GPS_EPOCH + ns.astype("timedelta64[ns]"), "axis": ["x", "y", "z"]})
    ds["accel"] = (("time", "axis"), v[:, 0:3] * STANDARD_GRAVITY,
                   {"units": "m/s^2", "long_name": "specific force, sensor frame (raw scale)"})
    ds["gyro"] = (("time", "axis"), np.deg2rad(v[:, 3:6]), {"units": "rad/s", "long_name": "angular rate, sensor frame"})
    ds["tick"] = ("time", tick.astype(np.int64), {"units": "ms", "long_name": "IMU tick since power-up"})
    ds["t_gps"] = ("time", t, {"units": "s since 1980-01-06 GPST"})
    ds["time"].attrs["time_system"] = "GPS"
    ds.attrs.update(time_system="GPS", file=str(path), tag_file=tt.file, time_offset_s=time_offset,
                    time_mapping="linear: tag start .. start + last tag tick, over the first .. last IMU tick",
                    accel_input_units="g (x 9.80665)", gyro_input_units="deg/s", frame="sensor")
    return ds
