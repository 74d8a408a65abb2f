"""Navigation state of the aided INS: propagation with the strapdown mechanisation, feedback of
the error-state estimates, sensor-to-body rotation and lever arms.

The whole-value state is that of :func:`navsofe.trajectory.strapdown.strapdown` (latitude,
longitude, height, wander angle, true-frame velocity, attitude quaternion q_b^t) plus the
sensor-error compensation b_g, b_a, s_g, s_a and, for tightly coupled processing, the receiver
clock bias and drift. Increments are compensated before mechanisation (inverse of the model of
:class:`navsofe.trajectory.strapdown.ImuErrors`):

    dtheta_c = (dtheta - b_g dt) / (1 + s_g),   dv_c = (dv - b_a dt) / (1 + s_a)   (per axis).

Feedback (closed-loop error-state filter, Groves §14.1.1) of the estimate x of
:mod:`navsofe.ins.errorstate` (computed minus true): L -= dr_N/(R_N+h),
lambda -= dr_E/((R_E+h) cos L), h -= dr_U, v^n -= dv, C_b^n <- exp(-[psi x]) C_b^n;
b <- b + x_b, s <- s + x_s (the sensor states are the residual errors of the compensated
outputs); clock <- clock - x_clk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from navsofe import earth, frames
from navsofe.ins import point
from navsofe.ins.errorstate import StateLayout
from navsofe.trajectory.strapdown import StrapdownResult, dcm_from_quat, strapdown

__all__ = ["NavState", "NavTrack", "propagate", "apply_correction", "sensor_to_body", "antenna_position", "antenna_velocity"]


def sensor_to_body(rotations_deg: list | np.ndarray | None) -> np.ndarray:
    """C_s^b from successive (roll, pitch, yaw) [deg] rotations, sensor side first.

    Each triple gives the orientation of the frame before it relative to the frame after it
    (C_after^before = R1 R2 R3, :func:`navsofe.frames.dcm_euler321`), so C_s^b = R_n^T ... R_1^T. ``[[180, 0, 180]]`` turns a
    (backward, right, up)-mounted sensor into forward-right-down body axes.
    """
    c = np.eye(3)
    if rotations_deg is None:
        return c
    rots = np.atleast_2d(np.asarray(rotations_deg, dtype=float))
    for r in rots:
        c = frames.dcm_euler321(*np.deg2rad(r)).T @ c
    return c


@dataclass
class NavState:
    """Whole-value navigation state at time ``t`` [s] (see the module docstring)."""

    t: float
    lat: float
    lon: float
    alt: float
    wander: float
    vel_t: np.ndarray
    quat: np.ndarray
    bg: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ba: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sg: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sa: np.ndarray = field(default_factory=lambda: np.zeros(3))
    clk: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @classmethod
    def from_euler(cls, t: float, lat: float, lon: float, alt: float, vel_n: np.ndarray, roll: float,
                   pitch: float, heading: float, **kw) -> NavState:
        """A state with zero wander angle from ENU velocity and roll, pitch, heading [rad]."""
        c_nb = frames.dcm_body_from_true(roll, pitch, heading)
        return cls(t, lat, lon, alt, 0.0, np.asarray(vel_n, dtype=float).copy(), point.quat_from_dcm(c_nb.T), **kw)

    def copy(self) -> NavState:
        return NavState(self.t, self.lat, self.lon, self.alt, self.wander, self.vel_t.copy(), self.quat.copy(),
                        self.bg.copy(), self.ba.copy(), self.sg.copy(), self.sa.copy(), self.clk.copy())

    @property
    def c_tn(self) -> np.ndarray:
        """C_t^n (the wander-angle rotation)."""
        return point.dcm_nav_from_true(self.wander)

    @property
    def c_bn(self) -> np.ndarray:
        """C_b^n (ENU) = C_t^n C_b^t."""
        return point.dcm_body_to_nav(self.quat, self.wander)

    @property
    def vel_n(self) -> np.ndarray:
        """ENU velocity C_t^n v^t [m/s]."""
        return point.rotate_wander(self.vel_t, self.wander)

    def euler(self) -> tuple[float, float, float]:
        """Roll, pitch, heading [rad] relative to ENU (heading from north, in [0, 2 pi))."""
        r, p, y = point.euler_from_dcm_bn(self.c_bn)
        return r, p, y % (2 * math.pi)


def compensate(nav: NavState, dtheta: np.ndarray, dv: np.ndarray, dt: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Compensated increments (module docstring)."""
    dt = np.asarray(dt, dtype=float).reshape(-1, 1) if np.ndim(dt) else dt
    return (dtheta - nav.bg * dt) / (1.0 + nav.sg), (dv - nav.ba * dt) / (1.0 + nav.sa)


def propagate(nav: NavState, dtheta: np.ndarray, dv: np.ndarray, dt: float) -> tuple[NavState, StrapdownResult]:
    """Mechanise compensated increments (m, 3) of equal length dt from ``nav`` (free vertical).

    Returns the state at the end and the strapdown result at all m+1 boundaries.
    """
    dth_c, dv_c = compensate(nav, dtheta, dv, dt)
    roll, pitch, yaw = frames.euler_from_dcm_body_from_true(dcm_from_quat(nav.quat).T)
    res = strapdown(dth_c, dv_c, dt, nav.lat, nav.lon, nav.alt, nav.wander, nav.vel_t, float(roll),
                    float(pitch), float(yaw), vertical="free", t0=nav.t)
    # the quaternion itself (no Euler round trip at the start), exact final state
    out = replace(nav.copy(), t=nav.t + dt * len(dtheta), lat=float(res.lat[-1]), lon=float(res.lon[-1]),
                  alt=float(res.alt[-1]), wander=float(res.wander_angle[-1]), vel_t=res.vel_t[-1].copy(),
                  quat=res.quat[-1].copy())
    res.dtheta_c = dth_c  # type: ignore[attr-defined]
    res.dv_c = dv_c  # type: ignore[attr-defined]
    return out, res


def apply_correction(nav: NavState, x: np.ndarray, layout: StateLayout) -> NavState:
    """Feedback of the error-state estimate x (module docstring); returns a new state."""
    x = np.asarray(x, dtype=float)
    lat, lon, alt = point.llh_offset(nav.lat, nav.lon, nav.alt, -x[0:3])
    # v^t - C_n^t dv; C_b^n <- exp(-[psi x]) C_b^n is q_b^t <- q(-C_n^t psi) (x) q_b^t
    vel_t = nav.vel_t - point.rotate_wander(x[3:6], -nav.wander)
    quat = point.rotate_quat(nav.quat, -point.rotate_wander(x[6:9], -nav.wander))
    sg = nav.sg + x[layout.sg] if layout.scale_factors else nav.sg.copy()
    sa = nav.sa + x[layout.sa] if layout.scale_factors else nav.sa.copy()
    clk = nav.clk - x[layout.clk] if layout.clock else nav.clk.copy()
    return NavState(nav.t, lat, lon, alt, nav.wander, vel_t, quat, nav.bg + x[9:12], nav.ba + x[12:15], sg, sa, clk)


@dataclass
class NavTrack:
    """Navigation states along a run as arrays (N epochs): what the solution Dataset needs of a
    list of :class:`NavState`, with the attitude as C_b^n (N, 3, 3)."""

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    vel_n: np.ndarray
    c_bn: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    sg: np.ndarray
    sa: np.ndarray
    clk: np.ndarray

    @classmethod
    def from_states(cls, states: list[NavState]) -> NavTrack:
        """The arrays of a list of states (C_b^n = C_t^n C_b^t, v^n = C_t^n v^t)."""
        wander = np.array([s.wander for s in states])
        c_tn = frames.dcm_nav_from_true(wander)
        c_bt = dcm_from_quat(np.array([s.quat for s in states]))
        vel_t = np.array([s.vel_t for s in states])
        return cls(np.array([s.t for s in states]), np.array([s.lat for s in states]),
                   np.array([s.lon for s in states]), np.array([s.alt for s in states]),
                   np.einsum("kij,kj->ki", c_tn, vel_t), c_tn @ c_bt,
                   *(np.array([getattr(s, k) for s in states]) for k in ("bg", "ba", "sg", "sa", "clk")))

    def euler(self) -> np.ndarray:
        """(N, 3) roll, pitch, heading [rad] relative to ENU (heading in [0, 2 pi)), as :meth:`NavState.euler`."""
        r, p, y = frames.euler_from_dcm_body_from_true(np.swapaxes(self.c_bn, -1, -2))
        return np.stack([r, p, np.mod(y, 2 * np.pi)], axis=-1)

    def corrected(self, X: np.ndarray, layout: StateLayout) -> NavTrack:
        """:func:`apply_correction` of the estimates X (N, n) at every epoch, vectorised."""
        lat, lon, alt = earth.llh_offset(self.lat, self.lon, self.alt, -X[:, 0:3])
        c_bn = _rotation_vectors(-X[:, 6:9]) @ self.c_bn
        sg = self.sg + X[:, layout.sg] if layout.scale_factors else self.sg
        sa = self.sa + X[:, layout.sa] if layout.scale_factors else self.sa
        clk = self.clk - X[:, layout.clk] if layout.clock else self.clk
        return NavTrack(self.t, lat, lon, alt, self.vel_n - X[:, 3:6], c_bn, self.bg + X[:, 9:12],
                        self.ba + X[:, 12:15], sg, sa, clk)


def _rotation_vectors(phi: np.ndarray) -> np.ndarray:
    """exp([phi x]) for rotation vectors phi (N, 3) (:func:`navsofe.frames.dcm_from_rotation_vector`)."""
    k = frames.skew(phi)
    kk = k @ k
    a = np.linalg.norm(phi, axis=-1)
    small = a < 1e-8
    a_safe = np.where(small, 1.0, a)
    s = np.where(small, 1.0, np.sin(a_safe) / a_safe)
    c = np.where(small, 0.5, (1 - np.cos(a_safe)) / a_safe**2)
    return np.eye(3) + s[:, None, None] * k + c[:, None, None] * kk


def antenna_position(nav: NavState, lever_b: np.ndarray) -> tuple[float, float, float]:
    """Antenna position: r^n + C_b^n l^b (Groves eq 14.103)."""
    return point.llh_offset(nav.lat, nav.lon, nav.alt, nav.c_bn @ lever_b)


def antenna_velocity(nav: NavState, lever_b: np.ndarray, omega_ib_b: np.ndarray) -> np.ndarray:
    """Antenna ENU velocity v^n + C_b^n (omega_nb^b x l^b), omega_nb^b = omega_ib^b - C_n^b omega_in^n
    (Groves eq 14.104)."""
    c_bn = nav.c_bn
    v = nav.vel_n
    w_in = point.earth_rate_plus_transport(nav.lat, nav.alt, v)
    w_nb = np.asarray(omega_ib_b) - c_bn.T @ w_in
    return v + c_bn @ (point.skew(w_nb) @ lever_b)
