"""GLONASS broadcast orbits: numerical integration of the PZ-90 state vectors (GLONASS ICD 2008, A.3.1.2).

A GLONASS ephemeris is a state (position, velocity, lunisolar acceleration) in the Earth-fixed
PZ-90 frame at the reference time t_b. The satellite position at t is the solution of the
equations of motion in that rotating frame, with the central term, the second zonal harmonic
J2 and the broadcast lunisolar acceleration held constant (ICD A.3.1.2):

    dv_x/dt = -mu x/r^3 - 3/2 J2 mu a_e^2 x/r^5 (1 - 5 z^2/r^2) + w^2 x + 2 w v_y + a_x
    dv_y/dt = -mu y/r^3 - 3/2 J2 mu a_e^2 y/r^5 (1 - 5 z^2/r^2) + w^2 y - 2 w v_x + a_y
    dv_z/dt = -mu z/r^3 - 3/2 J2 mu a_e^2 z/r^5 (3 - 5 z^2/r^2) + a_z

with mu = 398600.4418 km^3/s^2, a_e = 6378.136 km, J2 = 1082625.75e-9, w = 7.292115e-5 rad/s,
integrated by fourth-order Runge-Kutta in steps of at most 30 s (the ICD's recommended method;
|t - t_b| is at most 15 min within the validity of one ephemeris). Clock: the RINEX fields
-tau_n and +gamma_n give dt_s = -tau_n + gamma_n (t - t_b) (relativity included, no extra term).
PZ-90.11 and WGS-84 (G1762) agree to a few centimetres; no transformation is applied.

The record table (:func:`navsofe.io.rinex_nav3.read_rinex3_nav`, system "R") holds per
ephemeris ``sv``, ``t_toe`` (= t_b) [GPS s], ``x``, ``y``, ``z`` [m], ``vx``, ``vy``, ``vz``
[m/s], ``ax``, ``ay``, ``az`` [m/s^2], ``tau_n`` (the RINEX -tau_n) [s], ``gamma_n`` [1],
``channel`` and ``health``.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from navsofe.gnss.ephemeris import SatState

__all__ = ["GlonassEphemeris", "glonass_acceleration", "integrate_glonass", "MU_PZ90", "AE_PZ90", "J2_PZ90",
           "OMEGA_PZ90"]

MU_PZ90 = 398600.4418e9
AE_PZ90 = 6378136.0
J2_PZ90 = 1082625.75e-9
OMEGA_PZ90 = 7.292115e-5


def glonass_acceleration(pos: np.ndarray, vel: np.ndarray, acc_ls: np.ndarray) -> np.ndarray:
    """Acceleration (n, 3) [m/s^2] in the rotating PZ-90 frame (module docstring)."""
    x, y, z = pos[:, 0], pos[:, 1], pos[:, 2]
    r2 = np.einsum("ij,ij->i", pos, pos)
    r = np.sqrt(r2)
    a = MU_PZ90 / r**3
    b = 1.5 * J2_PZ90 * MU_PZ90 * AE_PZ90**2 / r**5
    c = 5.0 * z * z / r2
    w2 = OMEGA_PZ90**2
    ax = -a * x - b * x * (1.0 - c) + w2 * x + 2.0 * OMEGA_PZ90 * vel[:, 1] + acc_ls[:, 0]
    ay = -a * y - b * y * (1.0 - c) + w2 * y - 2.0 * OMEGA_PZ90 * vel[:, 0] + acc_ls[:, 1]
    az = -a * z - b * z * (3.0 - c) + acc_ls[:, 2]
    return np.stack([ax, ay, az], axis=1)


def integrate_glonass(pos: np.ndarray, vel: np.ndarray, acc_ls: np.ndarray, dt: np.ndarray,
                      max_step: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity after ``dt`` [s] (n,) from (pos, vel) by RK4 in equal steps <= max_step."""
    pos = np.array(pos, dtype=float)
    vel = np.array(vel, dtype=float)
    dt = np.asarray(dt, dtype=float)
    n_steps = int(np.max(np.ceil(np.abs(dt) / max_step), initial=0))
    if n_steps == 0:
        return pos, vel
    h = (dt / n_steps)[:, None]
    for _ in range(n_steps):
        k1v = glonass_acceleration(pos, vel, acc_ls)
        k1r = vel
        k2v = glonass_acceleration(pos + 0.5 * h * k1r, vel + 0.5 * h * k1v, acc_ls)
        k2r = vel + 0.5 * h * k1v
        k3v = glonass_acceleration(pos + 0.5 * h * k2r, vel + 0.5 * h * k2v, acc_ls)
        k3r = vel + 0.5 * h * k2v
        k4v = glonass_acceleration(pos + h * k3r, vel + h * k3v, acc_ls)
        k4r = vel + h * k3v
        pos = pos + h / 6.0 * (k1r + 2 * k2r + 2 * k3r + k4r)
        vel = vel + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return pos, vel


class GlonassEphemeris:
    """Satellite states from a GLONASS record table (module docstring): the record with the
    nearest t_b, if |t - t_b| <= ``max_age`` (default 15 min + 15 min margin), healthy ones only."""

    def __init__(self, nav: xr.Dataset, *, healthy_only: bool = True, max_age: float = 1800.0):
        self.nav = nav
        self.sv = np.asarray(nav["sv"].values).astype(str)
        self.t_b = np.asarray(nav["t_toe"].values, dtype=float)
        self.r = np.stack([nav[k].values for k in ("x", "y", "z")], axis=1).astype(float)
        self.v = np.stack([nav[k].values for k in ("vx", "vy", "vz")], axis=1).astype(float)
        self.a = np.stack([nav[k].values for k in ("ax", "ay", "az")], axis=1).astype(float)
        self.tau = np.asarray(nav["tau_n"].values, dtype=float)
        self.gamma = np.asarray(nav["gamma_n"].values, dtype=float)
        self.chan = np.asarray(nav["channel"].values, dtype=float)
        health = np.nan_to_num(np.asarray(nav["health"].values, dtype=float))
        self.usable = (health == 0) if healthy_only else np.ones(len(self.sv), bool)
        self.max_age = max_age
        self._by_sv = {s: np.flatnonzero((self.sv == s) & self.usable) for s in np.unique(self.sv)}

    @property
    def satellites(self) -> list[str]:
        return sorted(s for s, idx in self._by_sv.items() if idx.size)

    def channel(self, sv: str) -> float:
        """The frequency channel k of ``sv`` (NaN when it has no record)."""
        idx = self._by_sv.get(sv)
        return float(self.chan[idx[-1]]) if idx is not None and idx.size else np.nan

    def select(self, sv: np.ndarray, t: np.ndarray) -> np.ndarray:
        out = np.full(sv.shape, -1, dtype=int)
        for s in np.unique(sv):
            idx = self._by_sv.get(s)
            if idx is None or not idx.size:
                continue
            m = sv == s
            d = np.abs(t[m][:, None] - self.t_b[idx][None, :])
            j = np.argmin(d, axis=1)
            out[m] = np.where(d[np.arange(len(j)), j] <= self.max_age, idx[j], -1)
        return out

    def state(self, sv: ArrayLike, t_gps: ArrayLike) -> SatState:
        """Position, velocity (integrated) and clock of ``sv`` at GPS time ``t_gps``."""
        sv = np.atleast_1d(np.asarray(sv).astype(str))
        t = np.broadcast_to(np.atleast_1d(np.asarray(t_gps, dtype=float)), sv.shape).copy()
        rec = self.select(sv, t)
        valid = rec >= 0
        r = np.where(valid, rec, 0)
        dt = np.where(valid, t - self.t_b[r], 0.0)
        pos, vel = integrate_glonass(self.r[r], self.v[r], self.a[r], dt)
        clock = self.tau[r] + self.gamma[r] * dt
        rate = self.gamma[r].copy()
        pos[~valid] = np.nan
        vel[~valid] = np.nan
        n = sv.size
        return SatState(pos, vel, np.where(valid, clock, np.nan), np.where(valid, rate, np.nan), np.zeros(n), valid,
                        np.where(valid, rec, -1))
