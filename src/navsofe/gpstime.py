"""GPS time: the GPST scale and conversions between its representations.

A top-level module beside :mod:`navsofe.earth` and :mod:`navsofe.frames`: the file readers
(:mod:`navsofe.io`) and the GNSS computations (:mod:`navsofe.gnss`) both use it, and neither
imports the other.

navsofe keeps GNSS time stamps on the GPS time scale (GPST: continuous, no leap seconds,
epoch 1980-01-06 00:00:00, IS-GPS-200 §20.3.3.5.2.4 and §6.2.4). In xarray/pandas the time
coordinate is ``datetime64[ns]`` holding GPST *as if* it were a calendar date (the RINEX
convention); ``attrs["time_system"] = "GPS"`` says so. Inside computations time is a float
``t_gps``: seconds since the GPS epoch. At 1.4e9 s a float64 resolves 0.24 us, i.e. < 1 mm of
satellite motion; signal travel times are never formed by differencing two such numbers.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

#: GPS time origin, 1980-01-06 00:00:00 GPST
GPS_EPOCH = np.datetime64("1980-01-06T00:00:00", "ns")
#: Seconds in a GPS week
SECONDS_PER_WEEK = 604800.0
#: Offset GPST - (Unix seconds counted on the GPS scale): 1980-01-06 is 315964800 s after 1970-01-01
UNIX_TO_GPS_OFFSET = 315964800.0


def datetime64_to_gps_seconds(t: ArrayLike) -> np.ndarray:
    """Seconds since the GPS epoch from ``datetime64`` values that are on the GPST scale."""
    t = np.asarray(t, dtype="datetime64[ns]")
    return (t - GPS_EPOCH).astype("timedelta64[ns]").astype(np.int64) * 1e-9


def gps_seconds_to_datetime64(t_gps: ArrayLike) -> np.ndarray:
    """``datetime64[ns]`` (GPST scale) from seconds since the GPS epoch."""
    t = np.asarray(t_gps, dtype=float)
    whole = np.floor(t)
    ns = np.round((t - whole) * 1e9).astype(np.int64)
    return GPS_EPOCH + (whole.astype(np.int64) * 1_000_000_000 + ns).astype("timedelta64[ns]")


def day_of_year(t_gps: float) -> float:
    """Day of the year of a GPS time [s], 1.0 at 00:00 of 1 January (GPST read as a calendar date)."""
    d = gps_seconds_to_datetime64(t_gps)
    year_start = d.astype("datetime64[Y]").astype("datetime64[ns]")
    return float((d - year_start).astype("timedelta64[ns]").astype(np.int64)) / 86400e9 + 1.0


def week_sow_to_gps_seconds(week: ArrayLike, sow: ArrayLike) -> np.ndarray:
    """Seconds since the GPS epoch from full GPS week and seconds of week."""
    return np.asarray(week, dtype=float) * SECONDS_PER_WEEK + np.asarray(sow, dtype=float)


def unix_gps_to_gps_seconds(t_unix_gps: ArrayLike) -> np.ndarray:
    """GPS seconds from "seconds since 1970-01-01 counted on the GPS scale" (RTKLIB tag files)."""
    return np.asarray(t_unix_gps, dtype=float) - UNIX_TO_GPS_OFFSET


def resolve_week_rollover(week_mod: int, bits: int = 10, reference: ArrayLike | None = None,
                          now: np.datetime64 | None = None) -> int:
    """Full GPS week from a week number truncated to ``bits`` bits (IS-GPS-200 §20.3.3.3.1.1).

    With ``reference`` (a full week number, or a ``datetime64`` on the GPST scale) the candidate
    ``week_mod + k 2^bits`` closest to it is returned. Without one, the latest candidate that is not
    in the future (relative to ``now``, default the system clock) is returned -- right for any
    almanac published after the last rollover (2019-04-07) and before the next (2038-11-21).
    """
    span = 1 << bits
    if week_mod < 0 or week_mod >= span:
        raise ValueError(f"week {week_mod} is not a {bits}-bit week number")
    if reference is not None:
        ref = np.asarray(reference)
        if np.issubdtype(ref.dtype, np.datetime64):
            ref_week = float(datetime64_to_gps_seconds(ref)) / SECONDS_PER_WEEK
        else:
            ref_week = float(ref)
        k = round((ref_week - week_mod) / span)
        return int(week_mod + max(k, 0) * span)
    if now is None:
        now = np.datetime64("now", "ns")
    now_week = int(datetime64_to_gps_seconds(now) // SECONDS_PER_WEEK)
    k = (now_week - week_mod) // span
    return int(week_mod + max(k, 0) * span)


#: GPS - UTC [s] from each leap second on (UTC date of the first second it applies; IERS
#: Bulletin C): 18 s since 2017-01-01, none announced since
LEAP_SECONDS = (
    ("1981-07-01", 1), ("1982-07-01", 2), ("1983-07-01", 3), ("1985-07-01", 4), ("1988-01-01", 5),
    ("1990-01-01", 6), ("1991-01-01", 7), ("1992-07-01", 8), ("1993-07-01", 9), ("1994-07-01", 10),
    ("1996-01-01", 11), ("1997-07-01", 12), ("1999-01-01", 13), ("2006-01-01", 14), ("2009-01-01", 15),
    ("2012-07-01", 16), ("2015-07-01", 17), ("2017-01-01", 18),
)
#: The table is known to hold up to this UTC date (IERS Bulletin C: no leap second at the end of
#: December 2025); later times need the GPS - UTC offset stated by the caller
LEAP_SECONDS_KNOWN_UNTIL = np.datetime64("2026-01-01T00:00:00", "ns")


def gps_minus_utc(t_utc: ArrayLike) -> np.ndarray:
    """GPS - UTC [s] (the leap seconds since 1980) at UTC date-times, from :data:`LEAP_SECONDS`.

    Parameters
    ----------
    t_utc : array_like of datetime64
        UTC date-times, not later than :data:`LEAP_SECONDS_KNOWN_UNTIL`.

    Returns
    -------
    numpy.ndarray of int
        The leap seconds in force at each time (0 before 1981-07-01).

    Raises
    ------
    ValueError
        A time before the GPS epoch or after :data:`LEAP_SECONDS_KNOWN_UNTIL`.
    """
    t = np.asarray(t_utc, dtype="datetime64[ns]")
    if t.size and (np.min(t) < GPS_EPOCH or np.max(t) >= LEAP_SECONDS_KNOWN_UNTIL):
        raise ValueError(f"the leap-second table covers {GPS_EPOCH} .. {LEAP_SECONDS_KNOWN_UNTIL} UTC; "
                         f"got {np.min(t)} .. {np.max(t)}")
    steps = np.array([np.datetime64(d, "ns") for d, _ in LEAP_SECONDS])
    return np.searchsorted(steps, t, side="right").astype(np.int64)
