"""Error-state model of a strapdown INS in local-level east-north-up axes, for the filter.

States (all errors are *computed minus true*, Groves 2013 §14.2 convention, in SI):

===========  =====================================================================  ========
``dr``       position error, ENU metres: (R_E+h) cos L dlambda, (R_N+h) dL, dh       m
``dv``       velocity error v_hat^n - v^n (ENU)                                     m/s
``psi``      attitude error: C_hat_b^n = (I + [psi x]) C_b^n                         rad
``bg``       residual gyro bias in the compensated rates (body axes)               rad/s
``ba``       residual accelerometer bias (body axes)                               m/s^2
``sg, sa``   residual scale-factor errors (optional)                                1
``clk``      receiver clock bias and drift, c dt_hat - c dt (optional, tightly coupled) m, m/s
             then one inter-system bias per further system (``isb_systems``,        m
             multi-GNSS tightly coupled): the receiver clock against that system's
             time minus the first system's, a random constant
``odo``      residual odometer scale factor k - k_hat (optional, odometry aiding,    1
             :mod:`navsofe.ins.odometry`; a random constant: F and Qc rows zero)
===========  =====================================================================  ========

Compensated sensor outputs are omega_hat = omega + bg + diag(omega) sg + w_g and
f_hat = f + ba + diag(f) sa + w_a. Linearising the navigation equations of
:mod:`navsofe.trajectory.strapdown` (Groves eqs 5.46, 5.54, 5.56 in ENU axes; the phi-angle
form of Titterton & Weston §12.3, Savage §12.2.1) gives

    psi'  = -omega_in^n x psi + C_b^n (bg + diag(omega) sg) - d omega_in^n
    dv'   = -[f^n x] psi + C_b^n (ba + diag(f) sa) - (2 omega_ie^n + omega_en^n) x dv
            + v^n x (2 d omega_ie^n + d omega_en^n) + dg^n
    dr_N' = dv_N - v_N dh / (R_N+h) + v_U dr_N / (R_N+h)
    dr_E' = dv_E + v_E tan L dr_N/(R_N+h) - v_E dh/(R_E+h) + (v_U/(R_E+h) - v_N tan L/(R_N+h)) dr_E
    dh'   = dv_U

with d omega_ie^n = (0, -Omega sin L, Omega cos L) dL, d omega_en^n from
omega_en^n = (-v_N/(R_N+h), v_E/(R_E+h), v_E tan L/(R_E+h)), and dg^n = (0, 0, -d gamma) from
the WGS-84 normal gravity's derivatives in L and h (the free-air term 2 gamma / R dh drives the
vertical instability). Biases follow :class:`~navsofe.ins.imu_model.TriadModel`; the clock
is b' = d + w_b, d' = w_d (Brown & Hwang 2012 §9.3).

Process noise: Qc_vv = C_b^n diag(N_a^2) C_n^b, Qc_psipsi = C_b^n diag(N_g^2) C_n^b (per-axis
densities; isotropic ones make C_b^n drop out), the bias
PSDs, and the clock PSDs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navsofe import earth
from navsofe.frames import skew
from navsofe.ins.imu_model import ImuErrorModel

__all__ = ["StateLayout", "error_dynamics", "initial_covariance"]


@dataclass(frozen=True)
class StateLayout:
    """Index layout of the error state: 15 core states, optional scale factors and clock
    (bias, drift, then one inter-system bias per letter of ``isb_systems``, e.g. "EC")."""

    scale_factors: bool = False
    clock: bool = False
    isb_systems: str = ""
    odometer: bool = False

    @property
    def names(self) -> list[str]:
        n = ["dr_e", "dr_n", "dr_u", "dv_e", "dv_n", "dv_u", "psi_e", "psi_n", "psi_u",
             "bg_x", "bg_y", "bg_z", "ba_x", "ba_y", "ba_z"]
        if self.scale_factors:
            n += ["sg_x", "sg_y", "sg_z", "sa_x", "sa_y", "sa_z"]
        if self.clock:
            n += ["clk_bias", "clk_drift"] + [f"isb_{c}" for c in self.isb_systems]
        if self.odometer:
            n += ["odo_scale"]
        return n

    @property
    def units(self) -> list[str]:
        u = ["m"] * 3 + ["m/s"] * 3 + ["rad"] * 3 + ["rad/s"] * 3 + ["m/s^2"] * 3
        if self.scale_factors:
            u += ["1"] * 6
        if self.clock:
            u += ["m", "m/s"] + ["m"] * len(self.isb_systems)
        if self.odometer:
            u += ["1"]
        return u

    @property
    def n(self) -> int:
        return (15 + (6 if self.scale_factors else 0) + (2 + len(self.isb_systems) if self.clock else 0)
                + (1 if self.odometer else 0))

    pos = slice(0, 3)
    vel = slice(3, 6)
    att = slice(6, 9)
    bg = slice(9, 12)
    ba = slice(12, 15)

    @property
    def sg(self) -> slice | None:
        return slice(15, 18) if self.scale_factors else None

    @property
    def sa(self) -> slice | None:
        return slice(18, 21) if self.scale_factors else None

    @property
    def clk(self) -> slice | None:
        if not self.clock:
            return None
        s = 21 if self.scale_factors else 15
        return slice(s, s + 2 + len(self.isb_systems))

    @property
    def odo(self) -> int | None:
        """Index of the odometer scale-factor state (the last one), or None."""
        return self.n - 1 if self.odometer else None


def _gravity_derivatives(lat: float, h: float) -> tuple[float, float]:
    """(d gamma/dL [m/s^2/rad], d gamma/dh [1/s^2]) of WGS-84 normal gravity (central differences)."""
    dl, dh = 1e-6, 1.0
    g_l = (earth.normal_gravity(lat + dl, h) - earth.normal_gravity(lat - dl, h)) / (2 * dl)
    g_h = (earth.normal_gravity(lat, h + dh) - earth.normal_gravity(lat, h - dh)) / (2 * dh)
    return float(g_l), float(g_h)


def error_dynamics(layout: StateLayout, model: ImuErrorModel, lat: float, h: float, v_n: np.ndarray,
                   f_n: np.ndarray, c_bn: np.ndarray, omega_b: np.ndarray | None = None,
                   f_b: np.ndarray | None = None, clock_psd: tuple[float, float] = (0.0, 0.0)
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (F, Qc) of the module docstring at one point of the mechanised trajectory.

    ``v_n`` ENU velocity [m/s], ``f_n`` specific force in ENU [m/s^2], ``c_bn`` C_b^n,
    ``omega_b`` and ``f_b`` the body rate and specific force (needed for scale-factor states),
    ``clock_psd`` (S_b [m^2/s], S_d [m^2/s^3]).
    """
    n = layout.n
    F = np.zeros((n, n))
    Qc = np.zeros((n, n))
    ve, vn, vu = v_n
    rm = float(earth.meridian_radius(lat)) + h
    rt = float(earth.transverse_radius(lat)) + h
    sl, cl = np.sin(lat), np.cos(lat)
    tl = sl / cl
    om = earth.OMEGA
    w_ie = np.array([0.0, om * cl, om * sl])
    w_en = np.array([-vn / rm, ve / rt, ve * tl / rt])
    w_in = w_ie + w_en
    # derivatives of omega_ie and omega_en w.r.t. the position errors (dr_e, dr_n, dr_u) and dv
    d_wie_dr = np.zeros((3, 3))
    d_wie_dr[1, 1] = -om * sl / rm
    d_wie_dr[2, 1] = om * cl / rm
    d_wen_dr = np.zeros((3, 3))
    d_wen_dr[0, 2] = vn / rm**2
    d_wen_dr[1, 2] = -ve / rt**2
    d_wen_dr[2, 1] = ve / (rt * cl * cl) / rm
    d_wen_dr[2, 2] = -ve * tl / rt**2
    d_wen_dv = np.zeros((3, 3))
    d_wen_dv[0, 1] = -1.0 / rm
    d_wen_dv[1, 0] = 1.0 / rt
    d_wen_dv[2, 0] = tl / rt
    p, v, a, bg, ba = layout.pos, layout.vel, layout.att, layout.bg, layout.ba
    # position
    F[0, 3] = 1.0
    F[1, 4] = 1.0
    F[2, 5] = 1.0
    F[1, 1] = vu / rm
    F[1, 2] = -vn / rm
    F[0, 1] = ve * tl / rm
    F[0, 2] = -ve / rt
    F[0, 0] = vu / rt - vn * tl / rm
    # velocity
    F[v, a] = skew(-np.asarray(f_n))
    F[v, v] = -skew(2.0 * w_ie + w_en) + skew(v_n) @ d_wen_dv
    F[v, p] = skew(v_n) @ (2.0 * d_wie_dr + d_wen_dr)
    g_l, g_h = _gravity_derivatives(lat, h)
    F[5, 1] += -g_l / rm
    F[5, 2] += -g_h
    F[v, ba] = c_bn
    # attitude
    F[a, a] = -skew(w_in)
    F[a, p] = -(d_wie_dr + d_wen_dr)
    F[a, v] = -d_wen_dv
    F[a, bg] = c_bn
    if layout.scale_factors:
        ob = np.zeros(3) if omega_b is None else np.asarray(omega_b)
        fb = np.zeros(3) if f_b is None else np.asarray(f_b)
        F[a, layout.sg] = c_bn @ np.diag(ob)
        F[v, layout.sa] = c_bn @ np.diag(fb)
    # sensor errors
    lam_g, q_g = model.gyro.bias_dynamics()
    lam_a, q_a = model.accel.bias_dynamics()
    idx_g = np.arange(9, 12)
    idx_a = np.arange(12, 15)
    F[idx_g, idx_g] = lam_g
    F[idx_a, idx_a] = lam_a
    Qc[idx_g, idx_g] = q_g
    Qc[idx_a, idx_a] = q_a
    idx_v = np.arange(3, 6)
    idx_p = np.arange(6, 9)
    na2 = np.broadcast_to(np.asarray(model.accel.noise_density, dtype=float) ** 2, (3,))
    ng2 = np.broadcast_to(np.asarray(model.gyro.noise_density, dtype=float) ** 2, (3,))
    Qc[np.ix_(idx_v, idx_v)] = (c_bn * na2) @ c_bn.T
    Qc[np.ix_(idx_p, idx_p)] = (c_bn * ng2) @ c_bn.T
    if layout.clock:
        c = layout.clk.start
        F[c, c + 1] = 1.0
        Qc[c, c] = clock_psd[0]
        Qc[c + 1, c + 1] = clock_psd[1]
    return F, Qc


def initial_covariance(layout: StateLayout, model: ImuErrorModel, sigma_pos: np.ndarray, sigma_vel: np.ndarray,
                       sigma_att: np.ndarray, sigma_clock: tuple[float, ...] = (1e3, 1e2),
                       sigma_odometer: float = 0.0) -> np.ndarray:
    """Diagonal P0 from the alignment sigmas and the sensor model (``sigma_clock``: bias [m],
    drift [m/s], then one [m] per inter-system bias of the layout; ``sigma_odometer`` [1]: the
    odometer scale factor's, when the layout has it)."""
    d = np.concatenate([np.broadcast_to(sigma_pos, 3), np.broadcast_to(sigma_vel, 3), np.broadcast_to(sigma_att, 3),
                        np.full(3, model.gyro.bias_sigma), np.full(3, model.accel.bias_sigma)])
    if layout.scale_factors:
        d = np.concatenate([d, np.full(3, model.gyro.scale_sigma), np.full(3, model.accel.scale_sigma)])
    if layout.clock:
        d = np.concatenate([d, np.asarray(sigma_clock, dtype=float)])
    if layout.odometer:
        d = np.concatenate([d, [float(sigma_odometer)]])
    return np.diag(d**2)
