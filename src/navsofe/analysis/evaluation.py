"""Evaluation of a navigation solution against a reference trajectory, with simulated GNSS outages.

* :func:`outage_schedule`: outages of ``duration`` every ``period`` seconds, the first
  ``start`` seconds after the first GNSS epoch, none ending later than ``stop_before_end``
  before the last one (rtklibexplorer's evaluation: 15 s every 45 s from 40 s to 30 s before
  the end).
* :func:`evaluate`: the solution is interpolated to the reference epochs (linear in time for
  position, attitude by its unwrapped angles), moved to the reference point by the lever arm
  (r_a = r + C_b^n l^b, Groves eq 14.103), and differenced in local east-north-up metres.
  Horizontal error sqrt(dE^2 + dN^2), vertical dU; RMS over all epochs, over the outage
  epochs, and the error at the last reference epoch of each outage ("end of outage"); the
  "drift" of an outage is |e_end - e_before| horizontally (e_before at the last epoch before it),
  which separates the coasting error from a bias the aided solution already had.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from navsofe import earth, frames

__all__ = ["outage_schedule", "outage_mask", "EvaluationResult", "evaluate", "solution_point"]


def outage_schedule(t_first: float, t_last: float, start: float = 40.0, duration: float = 15.0,
                    period: float = 45.0, stop_before_end: float = 30.0) -> list[tuple[float, float]]:
    """Simulated GNSS outage intervals (module docstring).

    Parameters
    ----------
    t_first, t_last : float
        The span of the GNSS fixes [s].
    start : float
        Time after ``t_first`` of the first outage [s].
    duration : float
        Length of each outage [s].
    period : float
        Time from one outage's start to the next [s].
    stop_before_end : float
        No outage ends later than this before ``t_last`` [s].

    Returns
    -------
    list of (float, float)
        Intervals (t_a, t_b] [s], same time scale as the inputs.
    """
    if duration <= 0 or period < duration:
        raise ValueError("need 0 < duration <= period")
    out = []
    a = t_first + start
    while a + duration <= t_last - stop_before_end + 1e-9:
        out.append((a, a + duration))
        a += period
    return out


def outage_mask(t: np.ndarray, outages: list[tuple[float, float]]) -> np.ndarray:
    """Which times fall inside an outage.

    Parameters
    ----------
    t : numpy.ndarray
        Times [s].
    outages : list of (float, float)
        Intervals (t_a, t_b] [s].

    Returns
    -------
    numpy.ndarray of bool
        True for t_a < t <= t_b (the fix at t_a is still used).
    """
    t = np.asarray(t, dtype=float)
    m = np.zeros(t.shape, dtype=bool)
    for a, b in outages:
        m |= (t > a + 1e-6) & (t <= b + 1e-6)
    return m


@dataclass
class EvaluationResult:
    """Per-epoch errors and the summary numbers (metres)."""

    t: np.ndarray
    error_enu: np.ndarray
    in_outage: np.ndarray
    end_index: list[int]
    summary: dict = field(default_factory=dict)

    @property
    def horizontal(self) -> np.ndarray:
        return np.hypot(self.error_enu[:, 0], self.error_enu[:, 1])

    def to_dataset(self) -> xr.Dataset:
        ds = xr.Dataset(coords={"t": ("t", self.t, {"units": "s", "long_name": "time since the reference epoch"})})
        for i, c in enumerate("enu"):
            ds[f"error_{c}"] = ("t", self.error_enu[:, i], {"units": "m", "long_name": f"solution minus reference, {c.upper()}"})
        ds["error_horizontal"] = ("t", self.horizontal, {"units": "m"})
        ds["in_outage"] = ("t", self.in_outage, {"units": "1"})
        ds.attrs.update({k: v for k, v in self.summary.items() if np.isscalar(v)})
        return ds


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def solution_point(sol: xr.Dataset, t: np.ndarray, lever_b: np.ndarray | None, suffix: str = ""
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Solution position at times t [s, the solution's ``t`` variable] moved by the lever arm.

    Returns (lat, lon, alt, valid) at t; valid is False outside the solution's span.
    """
    ts = sol["t"].values
    valid = (t >= ts[0] - 1e-9) & (t <= ts[-1] + 1e-9)
    lat = np.interp(t, ts, sol["lat" + suffix].values)
    lon = np.interp(t, ts, sol["lon" + suffix].values)
    alt = np.interp(t, ts, sol["alt" + suffix].values)
    if lever_b is not None and np.any(lever_b):
        ang = [np.interp(t, ts, np.unwrap(sol[k + suffix].values)) for k in ("roll", "pitch", "heading")]
        c_bn = np.swapaxes(frames.dcm_body_from_nav(*ang), -1, -2)
        lat, lon, alt = earth.llh_offset(lat, lon, alt, c_bn @ np.asarray(lever_b, dtype=float))
    return lat, lon, alt, valid


def evaluate(sol: xr.Dataset, ref_t: np.ndarray, ref_lat: np.ndarray, ref_lon: np.ndarray, ref_alt: np.ndarray,
             lever_b: np.ndarray | None = None, outages: list[tuple[float, float]] | None = None,
             suffix: str = "", ref_valid: np.ndarray | None = None) -> EvaluationResult:
    """Errors of a navigation solution at the reference epochs.

    Parameters
    ----------
    sol : xarray.Dataset
        Variables ``lat``, ``lon`` [rad], ``alt`` [m], ``roll``, ``pitch``, ``heading`` [rad]
        (each + ``suffix``) over ``t`` [s].
    ref_t : numpy.ndarray
        Reference epochs [s, the solution's time scale].
    ref_lat, ref_lon : numpy.ndarray
        Reference latitude and longitude [rad].
    ref_alt : numpy.ndarray
        Reference height [m, the solution's height system].
    lever_b : numpy.ndarray, optional
        Body-frame lever arm from the solution's point to the reference point [m].
    outages : list of (float, float), optional
        GNSS outage intervals (t_a, t_b] [s]; errors inside them are also summarised apart.
    suffix : str
        Which solution: ``""`` (forward) or ``"_smoothed"``.
    ref_valid : numpy.ndarray, optional
        Mask of the reference epochs to use (e.g. RTK fixed only).

    Returns
    -------
    EvaluationResult
        East/north/up and attitude errors at the used epochs and their statistics (m, rad).
    """
    ref_t = np.asarray(ref_t, dtype=float)
    lat, lon, alt, valid = solution_point(sol, ref_t, lever_b, suffix)
    if ref_valid is not None:
        valid &= np.asarray(ref_valid, dtype=bool)
    err = earth.enu_offset(lat, lon, alt, ref_lat, ref_lon, ref_alt)[valid]
    t = ref_t[valid]
    outages = outages or []
    ino = outage_mask(t, outages)
    ends = []
    drift = []
    for a, b in outages:
        idx = np.flatnonzero((t <= b + 1e-6) & (t > a + 1e-6))
        before = np.flatnonzero(t <= a + 1e-6)
        if len(idx):
            ends.append(int(idx[-1]))
            if len(before):  # error growth over the outage: e(end) - e(last epoch before it)
                drift.append(float(np.hypot(*(err[idx[-1], :2] - err[before[-1], :2]))))
    res = EvaluationResult(t, err, ino, ends)
    h = res.horizontal
    s = {"n_epochs": int(len(t)), "horizontal_rms_m": _rms(h), "vertical_rms_m": _rms(err[:, 2]),
         "n_outages": len(outages)}
    if outages:
        he = h[ends]
        s.update(outage_horizontal_rms_m=_rms(h[ino]), outage_vertical_rms_m=_rms(err[ino, 2]),
                 outage_end_horizontal_rms_m=_rms(he), outage_end_horizontal_max_m=float(np.max(he)) if len(he) else float("nan"),
                 outage_end_vertical_rms_m=_rms(err[ends, 2]), gnss_epochs_horizontal_rms_m=_rms(h[~ino]),
                 outage_end_horizontal_m=[float(x) for x in he],
                 outage_drift_horizontal_rms_m=_rms(np.array(drift)), outage_drift_horizontal_m=drift)
    res.summary = s
    return res
