"""Odometry + GNSS without an IMU: speed and yaw-rate dead reckoning aided by GNSS fixes.

For a wheeled vehicle with odometry (forward speed z_v and yaw rate z_w) and GNSS but no IMU
(``[process] mode = "odometry"``). Nominal state: latitude, longitude, height, heading psi
(of the body x axis from north, clockwise), the odometer scale factor k_hat (z_v = (1 + k) v)
and the yaw-rate bias b_hat (z_w = omega + b); between two odometry samples (step dt, the
trapezoid means of z_v and z_w over it)

    v = z_v / (1 + k_hat),  omega = z_w - b_hat,  psi_m = psi + omega dt / 2,
    dE = v dt sin psi_m,  dN = v dt cos psi_m,  psi <- psi + omega dt,  h unchanged

(the vehicle taken level; the height is a random walk the GNSS heights correct). Error state
x = true - nominal, [dE, dN, dU, dpsi, dk, db] (m, m, m, rad, 1, rad/s), with

    dE' = -v sin psi dk / (1 + k) + v cos psi dpsi - sin psi n_v / (1 + k)
    dN' = -v cos psi dk / (1 + k) - v sin psi dpsi - cos psi n_v / (1 + k)
    dU' = n_h,   dpsi' = -db - n_w,   dk' = 0,   db' = n_b

(white noises: n_v speed [m/s/sqrt(Hz)], n_w yaw rate [rad/s/sqrt(Hz)], n_h height
[m/sqrt(s)], n_b the yaw-rate bias random walk [rad/s/sqrt(s)]); Phi = I + F dt and
Q = G Qc G^T dt per odometry step (dt << the time constants). Updates at the GNSS epochs
(extended Kalman filter, Joseph form):

* position at the antenna, lever arm l = (l_F, l_R, l_D) on the level vehicle:
  r_a = r + (l_F sin psi + l_R cos psi, l_F cos psi - l_R sin psi, -l_D),
  y = r_gnss - r_hat_a (ENU), H = [I, d r_a / d psi, 0, 0];
* velocity (when the fixes have it): v_EN = v (sin psi, cos psi), the odometer's own speed
  noise (sigma_v^2 = speed_noise^2 / dt_odo) added to R, H on (dpsi, dk);
* pseudoranges with given satellite states (:meth:`DeadReckoning.pseudorange_update`, the
  model of :mod:`navsofe.gnss.spp`), with receiver-clock states c dt per system and a common
  drift (b' = d + w_b, d' = w_d) appended to the error state (``clock_systems``).

A fix is rejected when one of its components exceeds the ``gate`` [sigma]; the innovations
are recorded with their predicted sigma (the consistency check: they must be N(0, 1) once
normalised). Groves 2013 §16.3 (odometers, dead reckoning) and §16.1 (partial IMU, yaw rate).
No smoother: the solution is the forward filter.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from navsofe import earth
from navsofe.errors import UserError
from navsofe.gpstime import gps_seconds_to_datetime64

__all__ = ["DrState", "DeadReckoning", "dr_solution_dataset"]

_NAMES = ["dr_e", "dr_n", "dr_u", "psi", "odo_scale", "yaw_rate_bias"]
_ENU = ["E", "N", "U"]


@dataclass
class DrState:
    """Nominal dead-reckoning state at ``t`` [s]: lat, lon [rad], alt [m], heading [rad],
    odometer scale k [1], yaw-rate bias [rad/s], and the ENU velocity and speed last used."""

    t: float
    lat: float
    lon: float
    alt: float
    heading: float
    scale: float = 0.0
    bias: float = 0.0
    speed: float = 0.0
    #: receiver clock, pseudorange aiding only: c dt per system [m], then the common drift [m/s]
    clk: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def copy(self) -> DrState:
        return DrState(self.t, self.lat, self.lon, self.alt, self.heading, self.scale, self.bias, self.speed,
                       self.clk.copy())


@dataclass
class _Innovation:
    t: float
    kind: str
    component: str
    value: float
    sigma: float
    accepted: bool


@dataclass
class DeadReckoning:
    """The filter of the module docstring over odometry samples ``t`` [s], ``speed`` [m/s] and
    ``yaw_rate`` [rad/s about body down]; noises SI (module docstring); ``lever`` the GNSS
    antenna in body axes [m]; ``gate`` [sigma] or None."""

    t: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray
    speed_noise: float
    yaw_rate_noise: float
    height_rw: float
    bias_rw: float
    lever: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gate: float | None = None
    #: pseudorange aiding: the systems with a receiver clock each ("" : none), the clock PSDs
    #: (S_b [m^2/s], S_d [m^2/s^3]), elevation mask [rad], code sigma (a, b) [m]
    clock_systems: str = ""
    clock_psd: tuple[float, float] = (0.0, 0.0)
    elevation_mask: float = float(np.deg2rad(10.0))
    code_sigma: tuple[float, float] = (0.5, 0.5)
    innovations: list = field(default_factory=list, init=False)
    epochs: list = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        self.speed = np.asarray(self.speed, dtype=float)
        self.yaw_rate = np.asarray(self.yaw_rate, dtype=float)
        if np.any(~np.isfinite(self.yaw_rate)):
            raise UserError("odometry: mode 'odometry' needs a yaw_rate column (finite values) in the odometry table")
        self.lever = np.asarray(self.lever, dtype=float)
        self.n = 6 + (len(self.clock_systems) + 1 if self.clock_systems else 0)
        self.dt_odo = float(np.median(np.diff(self.t))) if len(self.t) > 1 else 1.0

    # -- propagation --------------------------------------------------------------------
    def _signals(self, a: float, b: float) -> tuple[float, float]:
        """Means of speed and yaw rate over [a, b] (linear between samples, held at the ends)."""
        tt = np.array([a, 0.5 * (a + b), b])
        v = np.interp(tt, self.t, self.speed)
        w = np.interp(tt, self.t, self.yaw_rate)
        return float((v[0] + 4 * v[1] + v[2]) / 6), float((w[0] + 4 * w[1] + w[2]) / 6)  # Simpson

    def propagate(self, s: DrState, P: np.ndarray, t1: float) -> tuple[DrState, np.ndarray]:
        """Nominal state and covariance from ``s.t`` to ``t1`` in steps at the odometry samples."""
        knots = self.t[(self.t > s.t + 1e-9) & (self.t < t1 - 1e-9)]
        grid = np.concatenate([[s.t], knots, [t1]])
        s = s.copy()
        qc = np.diag([self.speed_noise**2, self.yaw_rate_noise**2, self.height_rw**2, self.bias_rw**2])
        for a, b in zip(grid[:-1], grid[1:], strict=True):
            dt = b - a
            zv, zw = self._signals(a, b)
            g = 1.0 + s.scale
            v, w = zv / g, zw - s.bias
            psi_m = s.heading + 0.5 * w * dt
            sp, cp = np.sin(psi_m), np.cos(psi_m)
            n = self.n
            F = np.zeros((n, n))
            F[0, 3], F[1, 3] = v * cp, -v * sp
            F[0, 4], F[1, 4] = -v * sp / g, -v * cp / g
            F[3, 5] = -1.0
            G = np.zeros((n, 4))
            G[0, 0], G[1, 0] = -sp / g, -cp / g
            G[3, 1] = -1.0
            G[2, 2] = 1.0
            G[5, 3] = 1.0
            Qd = G @ qc @ G.T * dt
            if n > 6:  # clocks: b_j' = d + w_b, d' = w_d
                F[6:n - 1, n - 1] = 1.0
                Qd[np.arange(6, n - 1), np.arange(6, n - 1)] += self.clock_psd[0] * dt
                Qd[n - 1, n - 1] += self.clock_psd[1] * dt
                s.clk = s.clk.copy()
                s.clk[:-1] += s.clk[-1] * dt
            Phi = np.eye(n) + F * dt + 0.5 * (F @ F) * dt * dt
            P = Phi @ P @ Phi.T + Qd
            s.lat, s.lon, s.alt = earth.llh_offset(s.lat, s.lon, s.alt, np.array([v * dt * sp, v * dt * cp, 0.0]))
            s.lat, s.lon, s.alt = float(s.lat), float(s.lon), float(s.alt)
            s.heading = float(np.mod(s.heading + w * dt, 2 * np.pi))
            s.speed = v
        s.t = float(t1)
        return s, 0.5 * (P + P.T)

    # -- measurements -------------------------------------------------------------------
    def _arm(self, psi: float) -> tuple[np.ndarray, np.ndarray]:
        lf, lr, ld = self.lever
        sp, cp = np.sin(psi), np.cos(psi)
        return (np.array([lf * sp + lr * cp, lf * cp - lr * sp, -ld]),
                np.array([lf * cp - lr * sp, -lf * sp - lr * cp, 0.0]))

    def _update(self, s: DrState, P: np.ndarray, kind: str, comps: list[str], y: np.ndarray, H: np.ndarray,
                R: np.ndarray) -> tuple[DrState, np.ndarray]:
        S = H @ P @ H.T + R
        sig = np.sqrt(np.diagonal(S))
        ok = self.gate is None or bool(np.all(np.abs(y) <= self.gate * sig))
        self.innovations += [_Innovation(s.t, kind, c, float(v), float(q), ok) for c, v, q in zip(comps, y, sig,
                                                                                                  strict=True)]
        if not ok:
            return s, P
        K = np.linalg.solve(S, H @ P).T
        x = K @ y
        IKH = np.eye(self.n) - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T
        s = s.copy()
        s.lat, s.lon, s.alt = (float(v) for v in earth.llh_offset(s.lat, s.lon, s.alt, x[0:3]))
        s.heading = float(np.mod(s.heading + x[3], 2 * np.pi))
        s.scale += float(x[4])
        s.bias += float(x[5])
        if self.n > 6:
            s.clk = s.clk + x[6:]
        return s, 0.5 * (P + P.T)

    def fix_update(self, s: DrState, P: np.ndarray, lat: float, lon: float, alt: float, cov_pos: np.ndarray,
                   vel: np.ndarray | None = None, cov_vel: np.ndarray | None = None) -> tuple[DrState, np.ndarray]:
        """A GNSS position (and velocity) fix at ``s.t`` (module docstring)."""
        arm, d_arm = self._arm(s.heading)
        la, lo, al = earth.llh_offset(s.lat, s.lon, s.alt, arm)
        y = earth.enu_offset(lat, lon, alt, la, lo, al)
        H = np.zeros((3, self.n))
        H[:, 0:3] = np.eye(3)
        H[:, 3] = d_arm
        s, P = self._update(s, P, "gnss_pos", _ENU, np.asarray(y, dtype=float), H, np.asarray(cov_pos, dtype=float))
        if vel is not None and cov_vel is not None and np.all(np.isfinite(vel[:2])):
            zv, _ = self._signals(s.t, s.t)
            g = 1.0 + s.scale
            v = zv / g
            sp, cp = np.sin(s.heading), np.cos(s.heading)
            y = np.asarray(vel[:2], dtype=float) - v * np.array([sp, cp])
            H = np.zeros((2, self.n))
            H[:, 3] = v * np.array([cp, -sp])
            H[:, 4] = -v / g * np.array([sp, cp])
            u = np.array([sp, cp])
            R = np.asarray(cov_vel, dtype=float)[:2, :2] + np.outer(u, u) * self.speed_noise**2 / self.dt_odo / g**2
            s, P = self._update(s, P, "gnss_vel", _ENU[:2], y, H, R)
        return s, P

    def pseudorange_update(self, s: DrState, P: np.ndarray, t_gps: float, svs: np.ndarray, pr: np.ndarray,
                           sats, sigma: np.ndarray | None = None) -> tuple[DrState, np.ndarray]:
        """Pseudoranges ``pr`` [m] of satellites ``svs`` received at GPS time ``t_gps``, satellite
        states from ``sats`` (``state(sv, t)``: ECEF at transmission, clock [s], e.g.
        :class:`navsofe.gnss.given.GivenSatellites`). Model (as :mod:`navsofe.gnss.spp`):
        P = |R_z(omega_e tau) r_s(t - tau) - r_a| + c dt_sys - c dt_s + T(el) + w, the antenna
        r_a through the lever arm, T Saastamoinen x Niell; y = P - P_hat,
        H = [-u_ENU, d(-u . arm)/d psi, 0, 0, 1 (the system's clock), 0 (drift)]; the code
        sigma is the given one or a^2 + b^2 / sin^2 el (``code_sigma``); below
        ``elevation_mask`` no update."""
        from navsofe.earth import C_LIGHT
        from navsofe.gnss.atmosphere import tropo_delay
        from navsofe.gnss.geometry import line_of_sight, sagnac_rotate
        from navsofe.gpstime import day_of_year

        arm, d_arm = self._arm(s.heading)
        la, lo, al = (float(v) for v in earth.llh_offset(s.lat, s.lon, s.alt, arm))
        r_a = earth.geodetic_to_ecef(la, lo, al)
        sl, cl, so, co = np.sin(la), np.cos(la), np.sin(lo), np.cos(lo)
        c_ne = np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])  # ECEF -> ENU
        svs = np.asarray(svs).astype(str)
        pr = np.asarray(pr, dtype=float)
        tau = pr / C_LIGHT
        st = sats.state(svs, t_gps - tau)
        ok = st.valid & np.isfinite(pr)
        if not ok.any():
            return s, P
        svs, pr, tau = svs[ok], pr[ok], tau[ok]
        for _ in range(2):  # the travel time from the geometric range
            rs = sagnac_rotate(st.pos[ok], tau)
            u, rng = line_of_sight(r_a, rs)
            tau = rng / C_LIGHT
        u_enu = u @ c_ne.T
        el = np.arcsin(np.clip(u_enu[:, 2], -1.0, 1.0))
        ix = np.array([self.clock_systems.find(v[0]) for v in svs])
        keep = (el >= self.elevation_mask) & (ix >= 0)
        if not keep.any():
            return s, P
        pred = rng + s.clk[np.maximum(ix, 0)] - C_LIGHT * st.clock[ok] + tropo_delay(el, la, al, day_of_year(t_gps))
        y = (pr - pred)[keep]
        H = np.zeros((int(keep.sum()), self.n))
        H[:, 0:3] = -u_enu[keep]
        H[:, 3] = -u_enu[keep] @ d_arm
        H[np.arange(len(y)), 6 + ix[keep]] = 1.0
        if sigma is not None and np.all(np.isfinite(np.asarray(sigma, dtype=float)[ok][keep])):
            var = np.asarray(sigma, dtype=float)[ok][keep] ** 2
        else:
            a, b = self.code_sigma
            var = a * a + b * b / np.sin(el[keep]) ** 2
        return self._update(s, P, "pr", list(svs[keep]), y, H, np.diag(var))

    def run(self, s0: DrState, P0: np.ndarray, times: np.ndarray, fixes, use: np.ndarray, *,
            pseudoranges: list | None = None, sats=None, t_ref: float = 0.0) -> None:
        """Filter over the epochs ``times`` [s] (> s0.t): propagate, then apply fix i where
        ``use[i]``; ``fixes`` has ``lat``, ``lon``, ``alt``, ``vel``, ``cov_pos``, ``cov_vel``,
        ``vel_measured`` at the same epochs (:class:`navsofe.ins.pipeline.AlignmentTrack`), or is
        None. ``pseudoranges[i]``: None or (svs, pr [m], sigma [m] or None) received at
        ``t_ref + times[i]`` (GPS s), with the satellite source ``sats``
        (:meth:`pseudorange_update`; the clock states must exist)."""
        s, P = s0.copy(), np.array(P0, dtype=float)
        self.epochs = [(s.copy(), P.copy(), "")]
        for i, t in enumerate(np.asarray(times, dtype=float).tolist()):
            if t <= s.t + 1e-9:
                continue
            s, P = self.propagate(s, P, t)
            n0 = len(self.innovations)
            if fixes is not None and use[i]:
                vel = fixes.vel[i] if fixes.vel_measured else None
                s, P = self.fix_update(s, P, float(fixes.lat[i]), float(fixes.lon[i]), float(fixes.alt[i]),
                                       fixes.cov_pos[i], vel, fixes.cov_vel[i] if vel is not None else None)
            if pseudoranges is not None and pseudoranges[i] is not None and use[i]:
                svs, pr, sig = pseudoranges[i]
                s, P = self.pseudorange_update(s, P, t_ref + t, svs, pr, sats, sig)
            aided = ",".join(sorted({n.kind for n in self.innovations[n0:] if n.accepted}))
            self.epochs.append((s.copy(), P.copy(), aided))

def dr_solution_dataset(dr: DeadReckoning, t_ref: float, outages: list, *, name: str = "", config: str = ""
                        ) -> xr.Dataset:
    """The dead-reckoning solution in the layout of the INS solution Dataset (forward filter;
    roll and pitch zero: the vehicle is taken level), ``mode = "odometry"``."""
    from navsofe.analysis.evaluation import outage_mask

    st = [e[0] for e in dr.epochs]
    P = np.array([e[1] for e in dr.epochs])
    sd = np.sqrt(np.maximum(np.diagonal(P, axis1=1, axis2=2), 0.0))
    t = np.array([s.t for s in st])
    head = np.array([s.heading for s in st])
    speed = np.array([s.speed for s in st])
    ds = xr.Dataset(coords={"time": ("time", gps_seconds_to_datetime64(t + t_ref), {"time_system": "GPS"}),
                            "enu": ("enu", _ENU)})
    ds["t"] = ("time", t, {"units": "s", "long_name": f"time since GPS second {t_ref:.3f} (first GNSS epoch)"})
    lab = "(forward filter)"
    for k, v, u, ln in (("lat", [s.lat for s in st], "rad", "geodetic latitude of the odometer reference point"),
                        ("lon", [s.lon for s in st], "rad", "longitude"), ("alt", [s.alt for s in st], "m",
                                                                           "height above the WGS-84 ellipsoid"),
                        ("vel_east", speed * np.sin(head), "m/s", "east velocity"),
                        ("vel_north", speed * np.cos(head), "m/s", "north velocity"),
                        ("vel_up", np.zeros(len(t)), "m/s", "up velocity (level vehicle)"),
                        ("roll", np.zeros(len(t)), "rad", "roll (level vehicle)"),
                        ("pitch", np.zeros(len(t)), "rad", "pitch (level vehicle)"),
                        ("heading", head, "rad", "heading of the body x axis from north"),
                        ("sigma_heading", sd[:, 3], "rad", "1-sigma heading"),
                        ("odometer_scale", [s.scale for s in st], "1", "odometer scale factor k (z = (1 + k) v)"),
                        ("sigma_odometer_scale", sd[:, 4], "1", "1-sigma odometer scale factor"),
                        ("yaw_rate_bias", [s.bias for s in st], "rad/s", "yaw-rate bias"),
                        ("sigma_yaw_rate_bias", sd[:, 5], "rad/s", "1-sigma yaw-rate bias")):
        ds[k] = ("time", np.asarray(v, dtype=float), {"units": u, "long_name": f"{ln} {lab}"})
    ds["sigma_pos"] = (("time", "enu"), sd[:, 0:3], {"units": "m", "long_name": f"1-sigma position error {lab}"})
    ds["in_outage"] = ("time", outage_mask(t, outages).astype(np.int8), {"units": "1"})
    ds["aided"] = ("time", [e[2] for e in dr.epochs], {"units": "1", "long_name": "aiding applied"})
    inn = dr.innovations
    ds["innov_t"] = ("innovation", np.array([i.t for i in inn], dtype=float), {"units": "s"})
    ds["innov_kind"] = ("innovation", np.array([i.kind for i in inn], dtype=str), {"units": "1"})
    ds["innov_component"] = ("innovation", np.array([i.component for i in inn], dtype=str), {"units": "1"})
    ds["innov_value"] = ("innovation", np.array([i.value for i in inn], dtype=float), {"units": "SI (m, m/s)"})
    ds["innov_sigma"] = ("innovation", np.array([i.sigma for i in inn], dtype=float), {"units": "SI (m, m/s)"})
    ds["innov_accepted"] = ("innovation", np.array([i.accepted for i in inn], dtype=np.int8), {"units": "1"})
    ds.attrs.update(navsofe_kind="solution", title=f"navsofe solution: {name}", config=config, mode="odometry",
                    lever_arm_b=dr.lever.tolist(), state_names=",".join(_NAMES), t_ref_gps_s=t_ref,
                    n_outages=len(outages), outages=str([(round(a, 3), round(b, 3)) for a, b in outages]),
                    best="", frames="ENU navigation frame; body forward-right-down (level vehicle)")
    return ds
