"""Satellite states given with the observations (an observation table), as an orbit source.

:class:`GivenSatellites` serves the states of an observation Dataset
(:func:`navsofe.io.observation_table.read_observation_table`: per (time, sv) the satellite
position r_i and velocity v_i at the provider's transmission time, the clock dt_i and its rate)
through the ``state(sv, t)`` interface of the broadcast and precise sources, so that
:func:`navsofe.gnss.spp.solve_epoch`, the diagnostics and the tightly coupled filter take them
unchanged. The row of a request (sv, t) is that satellite's epoch whose transmission time
t_tx,i = t_rx,i - P_i/c - dt_i is nearest to t (within 0.5 s); the state is carried to t to
first order, r = r_i + v_i (t - t_tx,i), dt_s = dt_i + dt_i' (t - t_tx,i) (the SPP asks for
t_tx,i itself up to its own clock iteration, so this is a correction of micro-seconds).
Group delays are taken as included in the given clock (T_GD = 0).

:func:`spp_from_table` solves every epoch of such a Dataset by
:func:`navsofe.gnss.spp.solve_epoch` with one receiver clock per system (Doppler as the given
range rate; the given sigma when ``weighting = "sigma"``, C/N0 for ``"cn0"``).
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from navsofe.earth import C_LIGHT
from navsofe.gnss.ephemeris import SatState
from navsofe.gnss.spp import SppOptions, solve_epoch
from navsofe.gpstime import datetime64_to_gps_seconds

__all__ = ["GivenSatellites", "spp_from_table"]


class GivenSatellites:
    """The orbit source of an observation Dataset's given satellite states (module docstring)."""

    def __init__(self, obs: xr.Dataset, max_gap: float = 0.5):
        self.t_rx = datetime64_to_gps_seconds(obs["time"].values)
        self.sv = np.array([str(s) for s in obs["sv"].values])
        g = {k: obs[k].transpose("time", "sv").values.astype(float) for k in
             ("pseudorange", "sat_x", "sat_y", "sat_z", "sat_vx", "sat_vy", "sat_vz", "sat_clock", "sat_clock_rate")}
        self.pos = np.stack([g["sat_x"], g["sat_y"], g["sat_z"]], axis=-1)
        self.vel = np.nan_to_num(np.stack([g["sat_vx"], g["sat_vy"], g["sat_vz"]], axis=-1))
        self.clock = g["sat_clock"]
        self.rate = np.nan_to_num(g["sat_clock_rate"])
        self.t_tx = self.t_rx[:, None] - g["pseudorange"] / C_LIGHT - self.clock
        self.max_gap = max_gap
        self._col = {s: j for j, s in enumerate(self.sv)}
        self._rows = {s: np.flatnonzero(np.isfinite(self.pos[:, j, 0]) & np.isfinite(self.t_tx[:, j]))
                      for j, s in enumerate(self.sv)}

    @property
    def satellites(self) -> list[str]:
        return [s for s in self.sv if self._rows[s].size]

    @property
    def systems(self) -> str:
        return "".join(c for c in "GRECJ" if any(s[0] == c for s in self.satellites))

    def glonass_channel(self, sv: ArrayLike) -> np.ndarray:
        """NaN for every satellite (the table gives range rates, no channel is needed)."""
        return np.full(np.atleast_1d(np.asarray(sv)).shape, np.nan)

    def state(self, sv: ArrayLike, t_gps: ArrayLike) -> SatState:
        """Position, velocity and clock of ``sv`` at GPS time ``t_gps`` from the nearest given row."""
        sv = np.atleast_1d(np.asarray(sv).astype(str))
        t = np.broadcast_to(np.atleast_1d(np.asarray(t_gps, dtype=float)), sv.shape)
        n = sv.size
        pos, vel = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
        clk, rate = np.full(n, np.nan), np.full(n, np.nan)
        valid = np.zeros(n, bool)
        rec = np.full(n, -1)
        for i, (s, ti) in enumerate(zip(sv, t, strict=True)):
            rows = self._rows.get(s)
            if rows is None or not rows.size:
                continue
            j = self._col[s]
            tt = self.t_tx[rows, j]
            k = int(np.searchsorted(tt, ti))
            cand = [c for c in (k - 1, k) if 0 <= c < rows.size]
            best = min(cand, key=lambda c: abs(tt[c] - ti))
            dt = ti - tt[best]
            if abs(dt) > self.max_gap:
                continue
            r = rows[best]
            pos[i] = self.pos[r, j] + self.vel[r, j] * dt
            vel[i] = self.vel[r, j]
            clk[i] = self.clock[r, j] + self.rate[r, j] * dt
            rate[i] = self.rate[r, j]
            valid[i] = True
            rec[i] = r
        return SatState(pos, vel, clk, rate, np.zeros(n), valid, rec)


def spp_from_table(obs: xr.Dataset, options: SppOptions | None = None) -> xr.Dataset:
    """Single-point positions of every epoch of an observation Dataset with given satellite states.

    Parameters
    ----------
    obs : xarray.Dataset
        From :func:`navsofe.io.observation_table.read_observation_table`.
    options : SppOptions, optional
        Mask, weighting, fault exclusion, models (``apply_tgd`` is ignored: the given clocks
        carry the group delays; ``ionosphere`` should be "none" unless the codes are raw
        single-frequency ones). Default: SppOptions with no ionosphere model.

    Returns
    -------
    xarray.Dataset
        Over ``time``: ``ecef_x``, ``ecef_y``, ``ecef_z`` [m], ``lat``, ``lon`` [rad], ``height``
        [m], ``clock_bias`` [m] (the first system's), ``vel_x``, ``vel_y``, ``vel_z`` [m/s] and
        ``clock_drift`` [m/s] with range rates, ``nsat``, ``hdop``, ``vdop``, ``rms_residual``
        [m], ``valid``; ``system_clock`` [m] over (time, system).
    """
    from navsofe.earth import ecef_to_geodetic

    options = options or SppOptions(ionosphere="none")
    src = GivenSatellites(obs)
    t = src.t_rx
    svs = src.sv
    pr = obs["pseudorange"].transpose("time", "sv").values.astype(float)
    rr = obs["range_rate"].transpose("time", "sv").values.astype(float)
    sig = obs["sigma"].transpose("time", "sv").values.astype(float)
    cn0 = obs["cn0"].transpose("time", "sv").values.astype(float)
    systems = src.systems
    nt = len(t)
    out = {k: np.full(nt, np.nan) for k in ("ecef_x", "ecef_y", "ecef_z", "clock_bias", "hdop", "vdop",
                                            "rms_residual", "vel_x", "vel_y", "vel_z", "clock_drift")}
    sys_clock = np.full((nt, len(systems)), np.nan)
    nsat = np.zeros(nt, int)
    valid = np.zeros(nt, bool)
    x0 = None
    for k in range(nt):
        m = np.isfinite(pr[k])
        if m.sum() < 4:
            continue
        d = -rr[k, m]
        sol = solve_epoch(t[k], svs[m], pr[k, m], src, options, x0=x0,
                          doppler=d if np.isfinite(d).sum() >= 4 else None,
                          sigma=sig[k, m] if options.weighting == "sigma" else None,
                          cn0=cn0[k, m] if options.weighting == "cn0" else None, wavelength=np.ones(m.sum()))
        if not np.all(np.isfinite(sol.x)):
            continue
        out["ecef_x"][k], out["ecef_y"][k], out["ecef_z"][k], out["clock_bias"][k] = sol.x[:4]
        for j, c in enumerate(sol.clock_systems):
            if c in systems:
                sys_clock[k, systems.index(c)] = sol.x[3 + j]
        out["hdop"][k], out["vdop"][k], out["rms_residual"][k] = sol.dop["hdop"], sol.dop["vdop"], sol.rms
        if sol.velocity is not None:
            out["vel_x"][k], out["vel_y"][k], out["vel_z"][k], out["clock_drift"][k] = sol.velocity
        nsat[k] = int(sol.used.sum())
        valid[k] = sol.valid
        if sol.valid:
            x0 = sol.x
    ds = xr.Dataset(coords={"time": obs["time"].values, "system": list(systems)})
    units = {"hdop": "1", "vdop": "1", "clock_bias": "m", "rms_residual": "m", "clock_drift": "m/s"}
    for key, val in out.items():
        ds[key] = ("time", val, {"units": units.get(key, "m/s" if key.startswith("vel") else "m")})
    pos = np.stack([out["ecef_x"], out["ecef_y"], out["ecef_z"]], axis=-1)
    lat, lon, h = ecef_to_geodetic(np.nan_to_num(pos, nan=1.0))
    bad = ~np.isfinite(pos).all(axis=1)
    ds["lat"] = ("time", np.where(bad, np.nan, lat), {"units": "rad"})
    ds["lon"] = ("time", np.where(bad, np.nan, lon), {"units": "rad"})
    ds["height"] = ("time", np.where(bad, np.nan, h), {"units": "m", "long_name": "ellipsoidal height (WGS-84)"})
    ds["nsat"] = ("time", nsat, {"units": "1"})
    ds["valid"] = ("time", valid.astype(np.int8), {"units": "1"})
    ds["system_clock"] = (("time", "system"), sys_clock, {"units": "m", "long_name": "receiver clock per system"})
    ds["time"].attrs["time_system"] = "GPS"
    ds.attrs.update(title="navsofe single-point positioning (given satellite states)", time_system="GPS",
                    frame="WGS-84 ECEF", systems=systems, fde=options.fde if options.raim else "none")
    return ds
