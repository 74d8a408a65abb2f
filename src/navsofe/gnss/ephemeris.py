"""GPS satellite position, velocity and clock from broadcast ephemerides or SP3 precise orbits.

Broadcast orbit: IS-GPS-200N §20.3.3.4.3, Table 20-IV (user algorithm for ephemeris
determination), including the velocity equations of Table 20-IV (the "SV velocity" block added in
IRN-200H-003). Clock: §20.3.3.3.3.1 (polynomial plus relativistic term
``dt_r = F e sqrt(A) sin E``, ``F = -2 sqrt(mu)/c^2``) and §20.3.3.3.3.2 (group delay: an L1-only
user subtracts T_GD, an L2-only user subtracts gamma T_GD, the L1/L2 ionosphere-free user none).

Precise orbit: Lagrange interpolation (evaluated with Neville-equivalent barycentric weights) of
the SP3 positions over a sliding window of ``order + 1`` epochs, differentiated analytically for
the velocity; linear interpolation of the clock between the bracketing epochs; the periodic
relativistic clock term ``-2 r.v / c^2`` (IS-GPS-200 §20.3.3.3.3.1, its r.v form) is added so that
both sources return the same quantity.

All times are seconds since the GPS epoch (``t_gps``, see :mod:`navsofe.gpstime`); positions in
the ECEF frame of the ephemeris (WGS-84) at the instant asked for (no Earth-rotation correction:
that is :func:`navsofe.gnss.geometry.sagnac_rotate`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from navsofe.earth import C_LIGHT

__all__ = [
    "MU_GPS",
    "OMEGA_E_GPS",
    "F_REL",
    "SatState",
    "BroadcastEphemeris",
    "PreciseEphemeris",
    "kepler_orbit",
    "lagrange_interpolate",
    "state_at_transmission",
]

#: WGS-84 value of the Earth's gravitational parameter for GPS users [m^3/s^2] (IS-GPS-200 Table 20-IV)
MU_GPS = 3.986005e14
#: WGS-84 Earth rotation rate [rad/s] (IS-GPS-200 Table 20-IV)
OMEGA_E_GPS = 7.2921151467e-5
#: Relativistic clock constant F = -2 sqrt(mu)/c^2 [s/m^0.5] (IS-GPS-200 §20.3.3.3.3.1)
F_REL = -4.442807633e-10
#: (f_L1/f_L2)^2 (IS-GPS-200 §20.3.3.3.3.2)
GAMMA_L1L2 = (77.0 / 60.0) ** 2


@dataclass
class SatState:
    """Satellite state at the requested times (arrays over the queried entries).

    ``pos`` (n, 3) m and ``vel`` (n, 3) m/s in ECEF; ``clock`` s and ``clock_rate`` s/s of the
    satellite clock offset from GPS time *including* the relativistic term; ``tgd`` s (broadcast
    only, else 0); ``valid`` bool (an ephemeris/SP3 window was available and healthy);
    ``record`` the index of the ephemeris record used (-1 for SP3 or none).
    """

    pos: np.ndarray
    vel: np.ndarray
    clock: np.ndarray
    clock_rate: np.ndarray
    tgd: np.ndarray
    valid: np.ndarray
    record: np.ndarray


def kepler_orbit(eph: dict[str, np.ndarray], tk: np.ndarray, mu: float = MU_GPS,
                 omega_e: float = OMEGA_E_GPS) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """IS-GPS-200 Table 20-IV orbit with harmonic corrections (``mu``, ``omega_e`` of the
    system: the same algorithm serves Galileo and BeiDou MEO/IGSO, :mod:`navsofe.gnss.systems`).

    ``eph`` holds arrays (broadcastable with ``tk``) named as RINEX fields: ``sqrtA``, ``DeltaN``,
    ``M0``, ``Eccentricity``, ``omega``, ``Cus``, ``Cuc``, ``Crs``, ``Crc``, ``Cis``, ``Cic``,
    ``Io``, ``IDOT``, ``Omega0``, ``OmegaDot``, ``Toe``; ``tk`` = t - toe [s].
    Returns ECEF position (n, 3) [m], velocity (n, 3) [m/s], eccentric anomaly E [rad] and
    its rate dE/dt [rad/s].
    """
    a = eph["sqrtA"] ** 2
    e = eph["Eccentricity"]
    n = np.sqrt(mu / a**3) + eph["DeltaN"]
    m = eph["M0"] + n * tk
    ek = m.copy()
    for _ in range(30):  # Newton on Kepler's equation M = E - e sin E
        d = (ek - e * np.sin(ek) - m) / (1.0 - e * np.cos(ek))
        ek = ek - d
        if np.all(np.abs(d) < 1e-15):
            break
    se, ce = np.sin(ek), np.cos(ek)
    q = np.sqrt(1.0 - e * e)
    nu = np.arctan2(q * se, ce - e)
    phi = nu + eph["omega"]
    s2, c2 = np.sin(2 * phi), np.cos(2 * phi)
    du = eph["Cus"] * s2 + eph["Cuc"] * c2
    dr = eph["Crs"] * s2 + eph["Crc"] * c2
    di = eph["Cis"] * s2 + eph["Cic"] * c2
    u = phi + du
    r = a * (1.0 - e * ce) + dr
    inc = eph["Io"] + di + eph["IDOT"] * tk
    xp, yp = r * np.cos(u), r * np.sin(u)
    omega_dot_k = eph["OmegaDot"] - omega_e
    om = eph["Omega0"] + omega_dot_k * tk - omega_e * eph["Toe"]
    so, co = np.sin(om), np.cos(om)
    si, ci = np.sin(inc), np.cos(inc)
    pos = np.stack([xp * co - yp * ci * so, xp * so + yp * ci * co, yp * si], axis=-1)
    # velocity (IS-GPS-200 Table 20-IV, "SV velocity")
    edot = n / (1.0 - e * ce)
    nudot = edot * q / (1.0 - e * ce)
    didt = eph["IDOT"] + 2.0 * nudot * (eph["Cis"] * c2 - eph["Cic"] * s2)
    udot = nudot + 2.0 * nudot * (eph["Cus"] * c2 - eph["Cuc"] * s2)
    rdot = e * a * edot * se + 2.0 * nudot * (eph["Crs"] * c2 - eph["Crc"] * s2)
    xpd = rdot * np.cos(u) - r * udot * np.sin(u)
    ypd = rdot * np.sin(u) + r * udot * np.cos(u)
    vx = -xp * omega_dot_k * so + xpd * co - ypd * so * ci - yp * (omega_dot_k * co * ci - didt * so * si)
    vy = xp * omega_dot_k * co + xpd * so + ypd * co * ci - yp * (omega_dot_k * so * ci + didt * co * si)
    vz = ypd * si + yp * didt * ci
    vel = np.stack([vx, vy, vz], axis=-1)
    return pos, vel, ek, edot


_ORBIT_FIELDS = ["sqrtA", "DeltaN", "M0", "Eccentricity", "omega", "Cus", "Cuc", "Crs", "Crc",
                 "Cis", "Cic", "Io", "IDOT", "Omega0", "OmegaDot", "Toe"]


class BroadcastEphemeris:
    """Satellite states from a set of GPS LNAV broadcast ephemerides.

    Built from the record table of :func:`navsofe.io.rinex.read_rinex_nav` (or of the UBX
    SFRBX decoder, same layout). For each query the record with the nearest time of ephemeris
    among the healthy ones is used, provided ``|t - toe|`` is within half the fit interval
    plus ``margin`` (default 2 h + 0.5 h for a 4-hour fit interval).
    """

    #: the system's gravitational parameter, Earth rotation rate and relativistic constant
    mu = MU_GPS
    omega_e = OMEGA_E_GPS
    f_rel = F_REL
    #: GPST minus the system time of the record table [s] (0 for GPS and Galileo, 14 for BDT)
    time_offset = 0.0

    def __init__(self, nav: xr.Dataset, *, healthy_only: bool = True, margin: float = 1800.0):
        self.nav = nav
        self.sv = np.asarray(nav["sv"].values).astype(str)
        self.t_toe = np.asarray(nav["t_toe"].values, dtype=float)
        self.t_toc = np.asarray(nav["t_toc"].values, dtype=float)
        self.fields = {k: np.asarray(nav[k].values, dtype=float) for k in _ORBIT_FIELDS}
        self.af = [np.asarray(nav[k].values, dtype=float) for k in ("SVclockBias", "SVclockDrift", "SVclockDriftRate")]
        self.tgd = np.nan_to_num(np.asarray(nav["TGD"].values, dtype=float))
        health = np.nan_to_num(np.asarray(nav["health"].values, dtype=float))
        fit = np.asarray(nav["FitIntvl"].values, dtype=float)
        fit = np.where(np.isfinite(fit) & (fit > 0), fit, 4.0)
        self.half_fit = fit * 1800.0 + margin
        self.usable = (health == 0) if healthy_only else np.ones(len(self.sv), bool)
        self.usable &= np.isfinite(self.fields["sqrtA"]) & (self.fields["sqrtA"] > 1000.0)
        self._by_sv: dict[str, np.ndarray] = {}
        for s in np.unique(self.sv):
            self._by_sv[s] = np.nonzero((self.sv == s) & self.usable)[0]

    @property
    def satellites(self) -> list[str]:
        """Satellites with at least one usable record."""
        return sorted(s for s, idx in self._by_sv.items() if idx.size)

    def select(self, sv: ArrayLike, t_gps: ArrayLike) -> np.ndarray:
        """Index of the record to use for each (sv, t) pair; -1 where none is valid."""
        sv = np.atleast_1d(np.asarray(sv).astype(str))
        t = np.broadcast_to(np.asarray(t_gps, dtype=float), sv.shape)
        out = np.full(sv.shape, -1, dtype=int)
        for s in np.unique(sv):
            idx = self._by_sv.get(s)
            m = sv == s
            if idx is None or idx.size == 0:
                continue
            dt = np.abs(t[m][:, None] - self.t_toe[idx][None, :])
            j = np.argmin(dt, axis=1)
            rec = idx[j]
            ok = dt[np.arange(len(j)), j] <= self.half_fit[rec]
            out[m] = np.where(ok, rec, -1)
        return out

    def _orbit(self, eph: dict, tk: np.ndarray, sv: np.ndarray):
        return kepler_orbit(eph, tk, self.mu, self.omega_e)

    def state(self, sv: ArrayLike, t_gps: ArrayLike, record: ArrayLike | None = None) -> SatState:
        """Position, velocity and clock (with relativistic term) of ``sv`` at GPS time ``t_gps``."""
        sv = np.atleast_1d(np.asarray(sv).astype(str))
        t = np.broadcast_to(np.atleast_1d(np.asarray(t_gps, dtype=float)), sv.shape).copy()
        if self.time_offset:
            t = t - self.time_offset  # the record table's time scale
        rec = self.select(sv, t) if record is None else np.broadcast_to(np.asarray(record, dtype=int), sv.shape)
        valid = rec >= 0
        r = np.where(valid, rec, 0)
        eph = {k: v[r] for k, v in self.fields.items()}
        tk = t - self.t_toe[r]
        pos, vel, ek, edot = self._orbit(eph, tk, sv)
        e, sqa = eph["Eccentricity"], eph["sqrtA"]
        dtc = t - self.t_toc[r]
        af0, af1, af2 = (a[r] for a in self.af)
        rel = self.f_rel * e * sqa * np.sin(ek)
        clock = af0 + af1 * dtc + af2 * dtc**2 + rel
        clock_rate = af1 + 2.0 * af2 * dtc + self.f_rel * e * sqa * np.cos(ek) * edot
        nan = ~valid
        pos[nan] = np.nan
        vel[nan] = np.nan
        clock = np.where(valid, clock, np.nan)
        clock_rate = np.where(valid, clock_rate, np.nan)
        return SatState(pos, vel, clock, clock_rate, np.where(valid, self.tgd[r], np.nan), valid, np.where(valid, rec, -1))


def lagrange_interpolate(x_nodes: np.ndarray, y_nodes: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lagrange polynomial through (x_nodes[i, k], y_nodes[i, k, ...]) evaluated at x[i].

    Vectorised over the leading axis; returns the value and the derivative d/dx. Uses the
    product form p(x) = sum_k y_k prod_{j!=k} (x - x_j)/(x_k - x_j) and its analytic derivative
    (exact for polynomials of the window's degree; numerically equivalent to Neville's scheme).
    """
    x_nodes = np.asarray(x_nodes, dtype=float)
    y = np.asarray(y_nodes, dtype=float)
    x = np.asarray(x, dtype=float)
    n, m = x_nodes.shape
    dx = x[:, None] - x_nodes  # (n, m)
    diff = x_nodes[:, :, None] - x_nodes[:, None, :]  # (n, m, m): x_k - x_j
    eye = np.eye(m, dtype=bool)
    denom = np.where(eye, 1.0, diff).prod(axis=2)  # prod_{j!=k} (x_k - x_j)
    # numerator products and derivatives
    num = np.ones((n, m))
    dnum = np.zeros((n, m))
    for k in range(m):
        others = [j for j in range(m) if j != k]
        d_o = dx[:, others]  # (n, m-1)
        num[:, k] = d_o.prod(axis=1)
        # derivative of prod: sum_l prod_{j!=l} d_j
        s = np.zeros(n)
        for ll in range(m - 1):
            s += np.delete(d_o, ll, axis=1).prod(axis=1)
        dnum[:, k] = s
    w = num / denom
    dw = dnum / denom
    extra = (slice(None), slice(None)) + (None,) * (y.ndim - 2)
    val = (w[extra] * y).sum(axis=1)
    der = (dw[extra] * y).sum(axis=1)
    return val, der


class PreciseEphemeris:
    """Satellite states from an SP3 file (:func:`navsofe.io.sp3.read_sp3`).

    ``order`` is the degree of the Lagrange polynomial (default 9: 10 epochs, the usual choice
    for 15-min and 5-min IGS/NGA orbits; interpolation error well below 1 cm). The window is
    centred on the query; queries within ``order/2`` epochs of the file's ends use a one-sided
    window, and queries outside the file are invalid.
    """

    def __init__(self, sp3: xr.Dataset, *, order: int = 9):
        if sp3.attrs.get("time_system", "GPS") != "GPS":
            raise ValueError(f"SP3 time system {sp3.attrs.get('time_system')!r} is not GPS")
        from navsofe.gpstime import datetime64_to_gps_seconds

        self.sp3 = sp3
        self.t = datetime64_to_gps_seconds(sp3["time"].values)
        self.svs = [str(s) for s in sp3["sv"].values]
        self.index = {s: k for k, s in enumerate(self.svs)}
        self.pos = np.asarray(sp3["position"].values, dtype=float)
        self.clk = np.asarray(sp3["clock"].values, dtype=float)
        self.order = order
        self.t0 = self.t[0]
        self.t_scale = float(np.median(np.diff(self.t))) if self.t.size > 1 else 1.0

    @property
    def satellites(self) -> list[str]:
        return [s for s in self.svs if np.isfinite(self.pos[:, self.index[s], 0]).any()]

    def state(self, sv: ArrayLike, t_gps: ArrayLike) -> SatState:
        """Interpolated position, velocity, clock (with relativistic term) at GPS time ``t_gps``."""
        sv = np.atleast_1d(np.asarray(sv).astype(str))
        t = np.broadcast_to(np.atleast_1d(np.asarray(t_gps, dtype=float)), sv.shape).copy()
        n = sv.size
        m = self.order + 1
        ne = self.t.size
        k_sv = np.array([self.index.get(s, -1) for s in sv], dtype=int)
        valid = (k_sv >= 0) & (t >= self.t[0]) & (t <= self.t[-1]) & (ne >= m)
        i_near = np.clip(np.searchsorted(self.t, t) - m // 2, 0, max(ne - m, 0))
        win = i_near[:, None] + np.arange(min(m, ne))[None, :]
        ks = np.where(k_sv >= 0, k_sv, 0)
        xs = (self.t[win] - self.t0) / self.t_scale
        ys = self.pos[win, ks[:, None], :]  # (n, m, 3)
        valid &= np.isfinite(ys).all(axis=(1, 2))
        pos, dpos = lagrange_interpolate(xs, np.nan_to_num(ys), (t - self.t0) / self.t_scale)
        vel = dpos / self.t_scale
        # clock: linear between the bracketing epochs
        j = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, ne - 2)
        c0, c1 = self.clk[j, ks], self.clk[j + 1, ks]
        dt = self.t[j + 1] - self.t[j]
        rate = (c1 - c0) / dt
        clock = c0 + rate * (t - self.t[j])
        valid &= np.isfinite(clock)
        rel = -2.0 * np.einsum("ij,ij->i", pos, vel) / C_LIGHT**2
        rnorm = np.linalg.norm(pos, axis=1)
        # d(r.v)/dt = |v_i|^2 + r.a_i with the inertial velocity v_i = v + w x r and a_i = -mu r/|r|^3
        v_i = vel + np.cross(np.array([0.0, 0.0, OMEGA_E_GPS]), pos)
        rel_rate = -2.0 * (np.einsum("ij,ij->i", v_i, v_i) - MU_GPS / rnorm) / C_LIGHT**2
        clock = clock + rel
        rate = rate + rel_rate
        pos[~valid] = np.nan
        vel[~valid] = np.nan
        clock = np.where(valid, clock, np.nan)
        rate = np.where(valid, rate, np.nan)
        return SatState(pos, vel, clock, rate, np.zeros(n), valid, np.full(n, -1))


def state_at_transmission(source: BroadcastEphemeris | PreciseEphemeris, sv: ArrayLike, t_rx: ArrayLike,
                          pseudorange: ArrayLike, iterations: int = 2) -> tuple[SatState, np.ndarray]:
    """Satellite states at the transmission of pseudoranges received at GPS time ``t_rx``.

    IS-GPS-200 §20.3.3.3.3.1: the satellite time of transmission is t_sv = t_r - P/c and the GPS
    time t_tx = t_sv - dt_s(t_tx), solved by ``iterations`` fixed-point steps from dt_s(t_sv)
    (NaN clocks count as 0). SPP, the diagnostics and the tightly coupled filter all use this.

    Parameters
    ----------
    source : BroadcastEphemeris or PreciseEphemeris
        The orbits and clocks.
    sv : array_like of str
        The satellites.
    t_rx : array_like
        Receiver time [GPS s].
    pseudorange : array_like
        P [m].
    iterations : int
        Fixed-point steps.

    Returns
    -------
    tuple of (SatState, numpy.ndarray)
        The states at t_tx (position [m], velocity [m/s], clock with the relativistic term [s],
        clock rate [s/s], validity) and t_sv [GPS s].
    """
    t_sv = t_rx - np.asarray(pseudorange, dtype=float) / C_LIGHT
    st = source.state(sv, t_sv)
    for _ in range(iterations):
        st = source.state(sv, t_sv - np.nan_to_num(st.clock))
    return st, t_sv
