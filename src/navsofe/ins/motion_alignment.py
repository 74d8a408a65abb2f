"""In-motion coarse alignment: attitude from GNSS velocity and the IMU while the vehicle moves.

Velocity matching (the optimisation-based alignment of Wu & Pan 2013, "Optimization-based
alignment for inertial navigation systems: theory and algorithm", Aerosp. Sci. Technol. 28;
Groves 2013 §14.4.3 "alignment in motion"). Split the attitude over a window [t_0, t_0 + T] as
C_b^n(t) = C_b0^n C_b(t)^b0 (the navigation frame's own rotation, omega_in^n T < 1e-3 rad over
a few seconds, neglected). The gyros give C_b(t)^b0 alone, and the velocity equation
v^n' = C_b^n f^b + g^n - (2 omega_ie^n + omega_en^n) x v^n integrates to

    C_b0^n alpha(t) = beta(t),
    alpha(t) = int_t0^t C_b(s)^b0 f^b(s) ds                       (IMU, body frame at t_0)
    beta(t)  = v^n(t) - v^n(t_0) - g^n (t - t_0) + int_t0^t (2 omega_ie^n + omega_en^n) x v^n ds
                                                                  (GNSS velocity, ENU)

at every GNSS epoch t_k of the window. The attitude is the solution of Wahba's problem,
min sum_k |beta_k - C alpha_k|^2 over rotations: with B = sum_k beta_k alpha_k^T = U S V^T,
C_b0^n = U diag(1, 1, det U det V) V^T (Markley 1988). Gravity makes beta mostly vertical,
so roll and pitch are always well determined (to about the accelerometer bias over g, like
static levelling); the heading only from the horizontal velocity changes, i.e. when the
vehicle accelerates or turns in the window. A wheeled vehicle that drives steadily gives no
such change, so by default (``heading = "track"``) the heading is that of the GNSS course at
t_0 (the body x axis along the velocity, as the static path's heading), and the matched
heading (``heading = "matching"``) is for vehicles that crab or when the window has
manoeuvres.

The antenna's velocity is v_a = v + C_b^n (omega_nb^b x l^b); a second pass removes the
lever-arm term with the first pass's attitude before matching again. The filter then refines
the attitude (fine alignment): its P0 takes the tilt sigma
sqrt(sigma_tilt^2 + 2 sigma_v^2 / (gamma T)^2) and the heading sigma of the chosen source.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navsofe import earth
from navsofe.frames import dcm_from_rotation_vector
from navsofe.ins.alignment import body_heading
from navsofe.ins.imu_data import ImuData
from navsofe.ins.point import earth_rate_plus_transport, euler_from_dcm_bn

__all__ = ["MotionAlignment", "body_rotations", "wahba", "velocity_matching"]


@dataclass
class MotionAlignment:
    """Result of :func:`velocity_matching`: C_b^n at ``t0`` [s], Euler angles [rad], the sigmas
    [rad] the filter starts from, the matched heading [rad] and the window length [s]."""

    t0: float
    c_bn: np.ndarray
    roll: float
    pitch: float
    heading: float
    heading_matched: float
    sigma_tilt: float
    sigma_heading: float
    window: float
    heading_source: str


def body_rotations(imu: ImuData, t0: float, t1: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times (m+1,), C_b(t)^b0 (m+1, 3, 3), alpha (m+1, 3)) on a grid of step about ``dt`` [s]
    from ``t0`` to ``t1``: the gyro increments chained (C <- C exp([dtheta x])) and
    alpha = sum C_(j-1) (I + [dtheta_j x] / 2) dv_j (first-order rotation of each dv)."""
    m = max(1, int(np.ceil((t1 - t0) / dt - 1e-9)))
    times = np.linspace(t0, t1, m + 1)
    dth, dv = imu.increments(times)
    C = np.empty((m + 1, 3, 3))
    C[0] = np.eye(3)
    alpha = np.zeros((m + 1, 3))
    for j in range(m):
        alpha[j + 1] = alpha[j] + C[j] @ (dv[j] + 0.5 * np.cross(dth[j], dv[j]))
        C[j + 1] = C[j] @ dcm_from_rotation_vector(dth[j])
    return times, C, alpha


def wahba(alpha: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotation C minimising sum_k |beta_k - C alpha_k|^2 (SVD solution, module docstring),
    and the singular values of B = sum_k beta_k alpha_k^T."""
    B = np.einsum("ki,kj->ij", beta, alpha)
    U, s, Vt = np.linalg.svd(B)
    d = np.linalg.det(U) * np.linalg.det(Vt)
    return U @ np.diag([1.0, 1.0, d]) @ Vt, s


def _beta(t: np.ndarray, vel: np.ndarray, lat: float, alt: float) -> np.ndarray:
    """beta at the GNSS epochs (module docstring; trapezoid integral of the Coriolis term)."""
    g_n = np.array([0.0, 0.0, -float(earth.normal_gravity(lat, alt))])
    w_ie = earth_rate_plus_transport(lat, alt, np.zeros(3))
    cor = np.array([np.cross(w_ie + earth_rate_plus_transport(lat, alt, v), v) for v in vel])  # (2 w_ie + w_en) x v
    integ = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (cor[1:] + cor[:-1]) * np.diff(t)[:, None], axis=0)])
    return vel - vel[0] - np.outer(t - t[0], g_n) + integ


def velocity_matching(imu: ImuData, t: np.ndarray, vel: np.ndarray, sigma_vel: np.ndarray, lat: float, alt: float,
                      lever: np.ndarray, *, dt: float = 0.01, heading: str = "track", tilt_sigma: float = 0.0,
                      heading_sigma_extra: float = 0.0) -> MotionAlignment:
    """Attitude at ``t[0]`` from the GNSS velocities ``vel`` (k, 3) ENU [m/s] of the antenna at
    times ``t`` (k,) [s, the IMU's time], module docstring.

    Parameters
    ----------
    imu : ImuData
        Body-frame IMU samples covering ``t``.
    t, vel, sigma_vel : numpy.ndarray
        The window's GNSS epochs [s], ENU velocities [m/s] and their 1-sigma [m/s] (k,) (k >= 3).
    lat, alt : float
        Position of the window [rad, m] (gravity, Earth rate).
    lever : numpy.ndarray
        Antenna in body axes [m].
    dt : float
        Integration step of the gyro chain [s].
    heading : {"track", "matching"}
        Heading from the GNSS course at t[0], or the matched one.
    tilt_sigma, heading_sigma_extra : float
        Added in quadrature to the tilt and heading sigmas [rad] (accelerometer bias, crab).

    Returns
    -------
    MotionAlignment
        C_b^n at t[0], its Euler angles and the sigmas for P0.
    """
    t = np.asarray(t, dtype=float)
    vel = np.asarray(vel, dtype=float)
    tt, C, alpha = body_rotations(imu, float(t[0]), float(t[-1]), dt)
    k = np.clip(np.searchsorted(tt, t - 1e-9), 0, len(tt) - 1)
    a_k, C_k = alpha[k], C[k]
    lever = np.asarray(lever, dtype=float)
    gamma = float(earth.normal_gravity(lat, alt))
    sv = float(np.max(sigma_vel))
    T = float(t[-1] - t[0])
    v_imu = vel.copy()
    c0 = np.eye(3)
    source = heading
    for it in range(2 if lever.any() else 1):
        if it:  # remove the lever-arm velocity C_b^n (omega x l) with the first attitude
            dth, _ = imu.increments(np.stack([t - 0.5 * dt, t + 0.5 * dt], axis=1).ravel())
            w_b = dth[0::2] / dt
            v_imu = vel - np.einsum("ij,kjl,kl->ki", c0, C_k, np.cross(w_b, lever))
        beta = _beta(t, v_imu, lat, alt)
        w_ab = 1.0 / (np.sqrt(2.0) * sv)  # sqrt of the Wahba weights: 1 / sigma of each pair's error
        a, b = [a_k[1:] * w_ab], [beta[1:] * w_ab]
        _, s = wahba(a[0], b[0])
        if heading == "matching" and s[1] < 1e-3 * s[0]:
            source = "track"  # one direction only (constant specific force): not observable
        if source == "track":
            speed = np.linalg.norm(v_imu, axis=1)
            ok = speed > 1e-3
            w_t = 1.0 / np.hypot(sv / speed[ok], heading_sigma_extra + 1e-6)
            a.append(C_k[ok][:, :, 0] * w_t[:, None])  # body x at t_k in the t_0 body frame
            b.append(v_imu[ok] / speed[ok][:, None] * w_t[:, None])  # along the velocity
        c0, _ = wahba(np.concatenate(a), np.concatenate(b))
    matched = body_heading(c0) if source == "matching" else body_heading(wahba(a[0], b[0])[0])
    sig_tilt = float(np.hypot(tilt_sigma, np.sqrt(2.0) * sv / (gamma * T)))
    if source == "track":
        speed0 = float(np.hypot(v_imu[0, 0], v_imu[0, 1]))
        sig_h = float(np.hypot(sv / max(speed0, 1e-3), heading_sigma_extra))
    else:  # the heading comes from the horizontal change of beta
        dh = np.max(np.hypot(beta[:, 0], beta[:, 1]))
        sig_h = float(np.hypot(np.sqrt(2.0) * sv / max(dh, 1e-3), heading_sigma_extra))
    roll, pitch, yaw = euler_from_dcm_bn(c0)
    return MotionAlignment(float(t[0]), c0, roll, pitch, float(np.mod(yaw, 2 * np.pi)), matched, sig_tilt, sig_h, T,
                           source)

