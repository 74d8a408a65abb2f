"""Aiding measurements for the closed-loop error-state filter (loosely coupled and motion constraints).

Residuals are y = z - h(x_hat); with the errors of :mod:`navsofe.ins.errorstate` (computed
minus true) the rows of H follow (Groves 2013 §14.3.1, §15.4):

* GNSS position at the antenna, lever arm l^b (body): r_a = r + C_b^n l,
  y_r = r_gnss - r_hat_a (ENU metres),   H = [-I, 0, [(C_b^n l) x], 0 ...]   (eq 14.110);
* GNSS velocity: v_a = v + C_b^n (omega_nb^b x l),
  y_v = v_gnss - v_hat_a,               H = [0, -I, [(C_b^n (omega x l)) x], C_b^n [l x], 0 ...] (eq 14.111);
  a velocity tagged t_k that the receiver measured at t_k - tau (latency tau, e.g. a Doppler
  velocity filtered or time-tagged differently from the position) is compared with the INS at
  its own time: v_hat_a(t_k - tau) = v_hat_a(t_k) - (v_hat(t_k) - v_hat(t_k - tau)), the
  difference taken from the nominal solution at the IMU steps (H unchanged: the error state
  changes by F tau, negligible over tau < one GNSS interval);
* zero velocity (ZUPT) at rest: y = -v_hat, H = [0, -I, 0 ...];
  zero angular rate (ZARU): y = mean(omega_c) - C_n^b omega_ie^n, H = [.., I (gyro bias), ..];
* non-holonomic constraint (wheeled vehicles: no lateral or vertical body velocity, Dissanayake
  et al. 2001, Shin 2001): y = -(C_n^b v_hat)_{y,z}, H = -(C_n^b [I, [v_hat x]])_{y,z} on (dv, psi).
  The IMU is not on the rear axle, so a turn at rate omega_z gives it a lateral velocity
  l_x omega_z; the constraint's sigma is sqrt(sigma_0^2 + (l_x omega_z)^2) with l_x the
  (unknown) distance along the body to the rear axle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from navsofe import earth
from navsofe.ins import point
from navsofe.ins.imu_data import ImuData, static_mask
from navsofe.ins.navstate import antenna_velocity
from navsofe.ins.robust import robust_update

__all__ = ["GnssFixes", "Zupt", "Nhc"]

_I3 = np.arange(3)
_ENU = ["E", "N", "U"]


@dataclass
class GnssFixes:
    """Loosely coupled GNSS position (and velocity) fixes at their own epochs.

    ``t`` (k,) [s, engine time]; ``lat``, ``lon`` [rad], ``alt`` [m ellipsoidal]; ``vel`` (k, 3)
    ENU [m/s] or None; ``cov_pos``/``cov_vel`` (k, 3, 3) ENU; ``use`` (k,) bool: False for
    withheld fixes (simulated outages); ``lever`` antenna in body axes [m]; ``gate``
    innovation gate in sigmas (None: none); ``vel_latency`` tau [s]: the velocity tagged t
    was measured at t - tau (module docstring).
    """

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    vel: np.ndarray | None
    cov_pos: np.ndarray
    cov_vel: np.ndarray | None
    lever: np.ndarray
    use: np.ndarray | None = None
    gate: float | None = 5.0
    use_velocity: bool = True
    horizontal: bool = True
    vel_latency: float = 0.0
    #: (mode, Huber k, p_fa) of navsofe.ins.robust for the positions
    gating: tuple = ("gate", 3.0, 1e-3)

    def __post_init__(self) -> None:
        if self.use is None:
            self.use = np.ones(len(self.t), dtype=bool)

    def index(self, t: float) -> int | None:
        i = int(np.searchsorted(self.t, t - 1e-6))
        if i < len(self.t) and abs(self.t[i] - t) < 1e-6:
            return i
        return None

    def apply(self, eng, t: float) -> None:
        i = self.index(t)
        if i is None or not self.use[i]:
            return
        nav = eng.nav
        n = eng.layout.n
        c_bn = nav.c_bn
        arm = c_bn @ self.lever
        lat_a, lon_a, alt_a = point.llh_offset(nav.lat, nav.lon, nav.alt, arm)
        y = point.enu_offset(float(self.lat[i]), float(self.lon[i]), float(self.alt[i]), lat_a, lon_a, alt_a)
        H = np.zeros((3, n))
        H[_I3, _I3] = -1.0
        H[:, 6:9] = point.skew(arm)
        if self.horizontal:
            robust_update(eng, "gnss_pos", _ENU, H, y, self.cov_pos[i], self.gate, *self.gating)
        else:
            robust_update(eng, "gnss_pos", ["U"], H[2:], y[2:], self.cov_pos[i][2:, 2:], self.gate, *self.gating)
        if self.use_velocity and self.vel is not None:
            va = antenna_velocity(nav, self.lever, eng.omega_b)
            if self.vel_latency:
                va = va - (nav.vel_n - eng.velocity_at(t - self.vel_latency))
            y = self.vel[i] - va
            b = c_bn @ (point.skew(eng.omega_b) @ self.lever)
            H = np.zeros((3, n))
            H[_I3, 3 + _I3] = -1.0
            H[:, 6:9] = point.skew(b)
            H[:, 9:12] = c_bn @ point.skew(self.lever)
            eng.update("gnss_vel", _ENU, H, y, self.cov_vel[i], self.gate)


@dataclass
class Zupt:
    """Zero-velocity and zero-angular-rate updates when the IMU is detected at rest.

    Detection by :func:`static_mask` over ``window`` s; ``sigma_v`` [m/s] for the zero
    velocity, ``sigma_w`` [rad/s] for the window-mean gyro rate (None: no ZARU).
    """

    imu: ImuData
    window: float
    gyro_std: float
    accel_std: float
    sigma_v: float
    sigma_w: float | None
    gate: float | None = None
    _cache: dict = field(default_factory=dict)

    def prepare(self, times: np.ndarray) -> None:
        """Detect rest at all the epoch times at once (the engine calls this before its run)."""
        times = np.asarray(times, dtype=float)
        for t, s in zip(times.tolist(), static_mask(self.imu, times, self.window, self.gyro_std,
                                                    self.accel_std).tolist(), strict=True):
            self._cache.setdefault(t, s)

    def is_static(self, t: float) -> bool:
        if t not in self._cache:
            self._cache[t] = bool(static_mask(self.imu, np.array([t]), self.window, self.gyro_std, self.accel_std)[0])
        return self._cache[t]

    def apply(self, eng, t: float) -> None:
        if not self.is_static(t):
            return
        nav = eng.nav
        n = eng.layout.n
        H = np.zeros((3, n))
        H[:, 3:6] = -np.eye(3)
        eng.update("zupt", ["E", "N", "U"], H, -nav.vel_n, np.eye(3) * self.sigma_v**2, self.gate)
        if self.sigma_w is not None:
            g, _ = self.imu.window(t - self.window, t)
            w_c = (g.mean(axis=0) - nav.bg) / (1.0 + nav.sg)
            y = w_c - nav.c_bn.T @ earth.earth_rate_nav(nav.lat)
            H = np.zeros((3, n))
            H[:, 9:12] = np.eye(3)
            eng.update("zaru", ["x", "y", "z"], H, y, np.eye(3) * self.sigma_w**2, self.gate)


@dataclass
class Nhc:
    """Non-holonomic constraint (module docstring) when moving faster than ``min_speed`` [m/s]
    and not at rest. ``sigma`` = (lateral, vertical) [m/s]; ``lever_x`` [m] distance to the rear axle."""

    sigma: tuple[float, float]
    lever_x: float = 0.0
    min_speed: float = 1.0
    gate: float | None = 5.0
    zupt: Zupt | None = None

    def apply(self, eng, t: float) -> None:
        nav = eng.nav
        v = nav.vel_n
        if math.sqrt(float(v @ v)) < self.min_speed:
            return
        if self.zupt is not None and self.zupt.is_static(t):
            return
        c_nb = nav.c_bn.T
        n = eng.layout.n
        vb = c_nb @ v
        H = np.zeros((2, n))
        H[:, 3:6] = -c_nb[1:3]
        H[:, 6:9] = -c_nb[1:3] @ point.skew(v)
        wz = float(eng.omega_b[2])
        s_lat = math.hypot(self.sigma[0], self.lever_x * wz)
        R = np.array([[s_lat**2, 0.0], [0.0, self.sigma[1] ** 2]])
        eng.update("nhc", ["y", "z"], H, -vb[1:3], R, self.gate)
