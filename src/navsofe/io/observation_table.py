"""Pseudorange/Doppler observations with the satellite states given, as a table.

A common research-data layout (one row per satellite and epoch): the receiver time, the
satellite, its code pseudorange, its Doppler or range rate, and the satellite's position,
velocity and clock as the data provider computed them. Read from CSV, Parquet, a pandas
DataFrame or an xarray Dataset (:func:`navsofe.io.tables.read_table`; columns may be renamed,
time declared as in :mod:`navsofe.io.tables`). Canonical columns (:data:`OBS_COLUMNS`):

* ``time`` -- receiver time tag of the epoch (rows of one epoch share it; times must not
  decrease, and one satellite appears once per epoch);
* ``system`` -- ``G``, ``R``, ``E``, ``C``, ``J`` (or ``GPS``, ``GLONASS``, ``Galileo``,
  ``BeiDou``/``BDS``, ``QZSS``, any case); ``prn`` -- the satellite number (integer);
* ``pseudorange`` [m] -- the code, as the filter should use it (single frequency or a
  combination; any ionosphere/troposphere corrections the provider made are in it);
* ``range_rate`` [m/s] (positive when the range grows) or ``doppler`` [Hz] (positive when
  approaching, range rate = -lambda D with lambda of ``doppler_frequency`` [Hz], default each
  system's first frequency; GLONASS needs ``range_rate``); optional;
* ``sat_x``, ``sat_y``, ``sat_z`` [m] -- the satellite at the signal's transmission time, ECEF
  (``sat_frame = "transmission"``: the frame at transmission, navsofe applies the Earth's
  rotation during the travel time; ``"reception"``: already rotated into the frame of
  reception); ``sat_vx``, ``sat_vy``, ``sat_vz`` [m/s], optional (needed for Doppler);
* ``sat_clock`` -- the satellite clock offset (the range is corrected by +c dt_s), in
  ``sat_clock_units`` ``"s"`` (default) or ``"m"`` (c dt_s), with the relativistic and group
  delay terms the code needs; ``sat_clock_rate`` [s/s or m/s], optional;
* ``sigma`` [m] -- the code's 1-sigma, optional; ``cn0`` [dB-Hz], optional.

The output (:func:`read_observation_table`) is a Dataset over (``time``, ``sv``) with
``pseudorange`` [m], ``range_rate`` [m/s], ``sat_x`` ... ``sat_vz`` [m, m/s] (in the frame
of transmission), ``sat_clock`` [s], ``sat_clock_rate`` [s/s], ``sigma`` [m], ``cn0``
[dB-Hz] (NaN where absent), attribute ``navsofe_kind = "observation_table"``; it feeds
:func:`navsofe.gnss.given.spp_from_table` and
:meth:`navsofe.ins.tight.TightInput.from_table`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr

from navsofe.config import Table
from navsofe.errors import DataFormatError
from navsofe.gpstime import GPS_EPOCH
from navsofe.io.tables import TimeSpec, column_names, read_table, time_spec

__all__ = ["OBS_COLUMNS", "OBS_KEYS", "ObservationTableSpec", "observation_table_spec", "read_observation_table"]

OBS_COLUMNS = ("time", "system", "prn", "pseudorange", "range_rate", "doppler", "sat_x", "sat_y", "sat_z",
               "sat_vx", "sat_vy", "sat_vz", "sat_clock", "sat_clock_rate", "sigma", "cn0")
#: Configuration keys of an observation table (besides :data:`navsofe.io.tables.TABLE_KEYS`)
OBS_KEYS = {"sat_clock_units", "sat_frame", "doppler_frequency"}
_C = 299792458.0
_OMEGA_E = 7.2921151467e-5
_SYSTEMS = {"G": "G", "GPS": "G", "R": "R", "GLONASS": "R", "GLO": "R", "E": "E", "GALILEO": "E", "GAL": "E",
            "C": "C", "BEIDOU": "C", "BDS": "C", "J": "J", "QZSS": "J"}
#: first-frequency carrier [Hz] of the Doppler when not declared
_F1 = {"G": 1575.42e6, "E": 1575.42e6, "J": 1575.42e6, "C": 1561.098e6}


@dataclass(frozen=True)
class ObservationTableSpec:
    """The declarations of an observation table (module docstring)."""

    time: TimeSpec = TimeSpec()
    sat_clock_units: str = "s"
    sat_frame: str = "transmission"
    doppler_frequency: float | None = None
    rename: Mapping[str, str] = field(default_factory=dict)


def observation_table_spec(t: Table) -> ObservationTableSpec:
    """The observation-table declarations of a configuration table.

    Parameters
    ----------
    t : navsofe.config.Table
        The table (keys :data:`OBS_KEYS` and the time keys).

    Returns
    -------
    ObservationTableSpec
        Checked declarations.
    """
    f = t.quantity("doppler_frequency", "Hz", None)
    if f is not None and f <= 0:
        raise t.error("doppler_frequency", "expected a positive carrier frequency")
    return ObservationTableSpec(time_spec(t), t.choice("sat_clock_units", ("s", "m"), "s"),
                                t.choice("sat_frame", ("transmission", "reception"), "transmission"), f,
                                column_names(t, OBS_COLUMNS))


def _satellites(tab) -> np.ndarray:
    sys_raw = tab.raw("system")
    prn = tab.numbers("prn")
    bad = np.flatnonzero((prn != np.round(prn)) | (prn < 1) | (prn > 99))
    if bad.size:
        raise DataFormatError(f"{tab.where('prn')}: row {bad[0] + 1}: {float(prn[bad[0]]):g} is not a satellite number 1-99")
    out = []
    for i, (s, p) in enumerate(zip(sys_raw, prn.astype(int), strict=True)):
        letter = _SYSTEMS.get(str(s).strip().upper())
        if letter is None:
            raise DataFormatError(f"{tab.where('system')}: row {i + 1}: {s!r} is not a satellite system "
                                  "(G/GPS, R/GLONASS, E/Galileo, C/BeiDou, J/QZSS)")
        out.append(f"{letter}{p:02d}")
    return np.array(out)


def read_observation_table(source: Any, spec: ObservationTableSpec | None = None) -> xr.Dataset:
    """Read pseudorange/Doppler observations with given satellite states (module docstring).

    Parameters
    ----------
    source : str, Path, pandas.DataFrame or xarray.Dataset
        The table.
    spec : ObservationTableSpec, optional
        Time scale, clock units, satellite frame and column names (default GPST s, clock in s,
        positions at transmission in its own frame).

    Returns
    -------
    xarray.Dataset
        Over (``time``, ``sv``): the observations and satellite states in SI (module docstring).

    Raises
    ------
    navsofe.errors.DataFormatError
        A missing or bad column, a time that decreases, a satellite twice in one epoch (one line
        naming the file and the column).
    """
    spec = spec or ObservationTableSpec()
    if spec.sat_clock_units not in ("s", "m") or spec.sat_frame not in ("transmission", "reception"):
        raise ValueError("sat_clock_units must be 's' or 'm', sat_frame 'transmission' or 'reception'")
    tab = read_table(source, "observation", spec.rename)
    ns = spec.time.to_gps_ns(tab.raw("time"), tab.where("time"))
    dec = np.flatnonzero(np.diff(ns) < 0)
    if dec.size:
        raise DataFormatError(f"{tab.where('time')}: row {dec[0] + 2}: time decreases (rows must be in time order)")
    sv = _satellites(tab)
    times, ti = np.unique(ns, return_inverse=True)
    svs = np.array(sorted(set(sv.tolist()), key=lambda s: ("GRECJ".find(s[0]), s)))
    index = {s: i for i, s in enumerate(svs)}
    si = np.array([index[s] for s in sv])
    key = ti * len(svs) + si
    u, first, count = np.unique(key, return_index=True, return_counts=True)
    if np.any(count > 1):
        i = int(np.sort(np.flatnonzero(key == u[count > 1][0]))[1])
        raise DataFormatError(f"{tab.where('prn')}: row {i + 1}: {sv[i]} appears twice in one epoch")
    shape = (len(times), len(svs))

    def grid(values: np.ndarray) -> np.ndarray:
        g = np.full(shape, np.nan)
        g[ti, si] = values
        return g

    def optional(name: str, factor: float = 1.0) -> np.ndarray:
        return tab.numbers(name, factor) if tab.has(name) else np.full(len(sv), np.nan)

    pr = tab.numbers("pseudorange")
    pos = np.stack([tab.numbers(f"sat_{c}") for c in "xyz"], axis=1)
    far = np.flatnonzero(np.linalg.norm(pos, axis=1) < 7.0e6)
    if far.size:
        raise DataFormatError(f"{tab.where('sat_x')}: row {far[0] + 1}: the satellite is {np.linalg.norm(pos[far[0]]):.0f} "
                              "m from the Earth's centre (expected ECEF metres)")
    vel = np.stack([optional(f"sat_v{c}") for c in "xyz"], axis=1)
    fc = _C if spec.sat_clock_units == "m" else 1.0
    clk = tab.numbers("sat_clock") / fc
    clk_rate = optional("sat_clock_rate") / fc
    if tab.has("range_rate"):
        rr = tab.numbers("range_rate")
    elif tab.has("doppler"):
        d = tab.numbers("doppler")
        f = np.array([spec.doppler_frequency or _F1.get(s[0], np.nan) for s in sv])
        if np.isnan(f).any():
            i = int(np.flatnonzero(np.isnan(f))[0])
            raise DataFormatError(f"{tab.where('doppler')}: row {i + 1}: {sv[i]}: no default carrier for its "
                                  "Doppler (give range_rate, or doppler_frequency)")
        rr = -_C / f * d
    else:
        rr = np.full(len(sv), np.nan)
    if spec.sat_frame == "reception":  # back into the frame of transmission (navsofe rotates it forward)
        th = -_OMEGA_E * pr / _C
        c, s = np.cos(th), np.sin(th)
        pos = np.stack([c * pos[:, 0] + s * pos[:, 1], -s * pos[:, 0] + c * pos[:, 1], pos[:, 2]], axis=1)
        vel = np.stack([c * vel[:, 0] + s * vel[:, 1], -s * vel[:, 0] + c * vel[:, 1], vel[:, 2]], axis=1)
    ds = xr.Dataset(coords={"time": GPS_EPOCH + times.astype("timedelta64[ns]"), "sv": svs})
    items = {"pseudorange": (pr, "m"), "range_rate": (rr, "m/s"), "sat_x": (pos[:, 0], "m"), "sat_y": (pos[:, 1], "m"),
             "sat_z": (pos[:, 2], "m"), "sat_vx": (vel[:, 0], "m/s"), "sat_vy": (vel[:, 1], "m/s"),
             "sat_vz": (vel[:, 2], "m/s"), "sat_clock": (clk, "s"), "sat_clock_rate": (clk_rate, "s/s"),
             "sigma": (optional("sigma"), "m"), "cn0": (optional("cn0"), "dB-Hz")}
    for k, (v, unit) in items.items():
        ds[k] = (("time", "sv"), grid(v), {"units": unit})
    ds["sat_x"].attrs["long_name"] = "satellite ECEF x at transmission, frame of transmission"
    ds["sat_clock"].attrs["long_name"] = "satellite clock offset (range corrected by + c dt_s)"
    ds["time"].attrs["time_system"] = "GPS"
    ds.attrs.update(navsofe_kind="observation_table", time_system="GPS", file=tab.name,
                    source_time_scale=spec.time.scale, sat_frame_input=spec.sat_frame)
    return ds
