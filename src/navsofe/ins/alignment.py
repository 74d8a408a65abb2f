"""Coarse alignment of a strapdown IMU (Groves 2013 §5.6, Titterton & Weston §10.3).

* Levelling from the mean specific force of a static segment, body axes forward-right-down
  (f^b = (g sin theta, -g sin phi cos theta, -g cos phi cos theta)):
  theta = atan2(f_x, sqrt(f_y^2 + f_z^2)), phi = atan2(-f_y, -f_z)   (Groves eq 5.101).
* Gyrocompassing (tactical and better gyros, bias << Omega cos L): with the mean rate omega,
  psi = atan2(-omega_y cos phi + omega_z sin phi,
              omega_x cos theta + (omega_y sin phi + omega_z cos phi) sin theta)  (Groves eq 5.103).
* Consumer MEMS gyros cannot see the Earth rate (their biases are ~1e3 x larger), so the
  heading comes from the GNSS velocity once the vehicle moves: psi = atan2(v_E, v_N) of the
  body x axis (forward), with sigma_psi ~ sigma_v / |v| plus the crab/mounting allowance.
* Static calibration: the mean gyro output minus the vertical Earth rate (known once levelled)
  is the gyro bias, to within the unknown horizontal Earth rate Omega cos L; the accelerometer
  bias along the vertical is |f| - gamma (the horizontal components are indistinguishable
  from tilt and stay in the levelling).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navsofe import earth, frames

__all__ = ["level", "gyrocompass", "heading_from_velocity", "StaticAlignment", "static_alignment",
           "rotate_heading"]


def level(f_b: np.ndarray) -> tuple[float, float]:
    """(roll, pitch) [rad] from a mean specific force f^b [m/s^2] (forward-right-down body)."""
    fx, fy, fz = np.asarray(f_b, dtype=float)
    return float(np.arctan2(-fy, -fz)), float(np.arctan2(fx, np.hypot(fy, fz)))


def gyrocompass(omega_b: np.ndarray, roll: float, pitch: float) -> float:
    """Heading [rad, 0..2 pi) from a mean body rate [rad/s] once levelled (module docstring)."""
    wx, wy, wz = np.asarray(omega_b, dtype=float)
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    y = -wy * cr + wz * sr
    x = wx * cp + (wy * sr + wz * cr) * sp
    return float(np.mod(np.arctan2(y, x), 2 * np.pi))


def heading_from_velocity(v_enu: np.ndarray) -> float:
    """Course over ground atan2(v_E, v_N) [rad, 0..2 pi)."""
    return float(np.mod(np.arctan2(v_enu[0], v_enu[1]), 2 * np.pi))


def rotate_heading(c_bn: np.ndarray, delta: float) -> np.ndarray:
    """C_b^n turned by ``delta`` [rad] about the vertical (heading + delta)."""
    c, s = np.cos(delta), np.sin(delta)
    r = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return r @ c_bn


def body_heading(c_bn: np.ndarray) -> float:
    """Heading of the body x axis [rad]."""
    x = c_bn[:, 0]
    return float(np.mod(np.arctan2(x[0], x[1]), 2 * np.pi))


@dataclass
class StaticAlignment:
    """Result of :func:`static_alignment` (angles rad, biases SI, sigmas 1-sigma)."""

    roll: float
    pitch: float
    heading: float | None
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    sigma_roll_pitch: float
    sigma_heading: float | None
    f_mean: np.ndarray
    omega_mean: np.ndarray
    duration: float


def static_alignment(gyro: np.ndarray, accel: np.ndarray, lat: float, alt: float, fs: float,
                     accel_noise: float, gyro_noise: float, accel_bias_sigma: float,
                     gyrocompassing: bool = False) -> StaticAlignment:
    """Level (and optionally gyrocompass) from static samples; calibrate the biases that can be.

    sigma of roll/pitch: the horizontal accelerometer bias over g (not separable from tilt) and
    the mean's noise N_a / sqrt(T) / g. Heading from gyrocompassing: its sigma is
    (gyro bias noise N_g / sqrt(T)) / (Omega cos L) (Groves 2013 §14.2).

    Parameters
    ----------
    gyro, accel : numpy.ndarray
        (n, 3) static body-frame rates [rad/s] and specific forces [m/s^2].
    lat : float
        Latitude [rad].
    alt : float
        Height [m] (normal gravity).
    fs : float
        Sample rate [Hz].
    accel_noise, gyro_noise : float
        White-noise densities [m/s^2/sqrt(Hz)], [rad/s/sqrt(Hz)].
    accel_bias_sigma : float
        Accelerometer bias sigma [m/s^2].
    gyrocompassing : bool
        Also find the heading from the Earth's rate.

    Returns
    -------
    StaticAlignment
        Roll, pitch (and heading) [rad], the gyro and accelerometer biases [SI], their sigmas.
    """
    gyro = np.asarray(gyro, dtype=float)
    accel = np.asarray(accel, dtype=float)
    T = len(gyro) / fs
    f = accel.mean(axis=0)
    w = gyro.mean(axis=0)
    roll, pitch = level(f)
    gamma = float(earth.normal_gravity(lat, alt))
    up_b = f / np.linalg.norm(f)  # specific force at rest points up (reaction to gravity)
    heading = None
    sig_h = None
    wie = earth.OMEGA
    if gyrocompassing:
        heading = gyrocompass(w, roll, pitch)
        c_bn = frames.dcm_body_from_true(roll, pitch, heading).T
        bg = w - c_bn.T @ earth.earth_rate_nav(lat)
        sig_h = float(gyro_noise / np.sqrt(T) / (wie * np.cos(lat)))
    else:
        bg = w - up_b * wie * np.sin(lat)
    ba = (np.linalg.norm(f) - gamma) * up_b
    sig_rp = float(np.hypot(accel_bias_sigma, accel_noise / np.sqrt(T)) / gamma)
    return StaticAlignment(roll, pitch, heading, bg, ba, sig_rp, sig_h, f, w, T)


def levelling_covariance(P0: np.ndarray, c_bn: np.ndarray, gamma: float, att: slice = slice(6, 8),
                         ba: slice = slice(12, 15)) -> np.ndarray:
    """Correlate the levelling tilt errors with the accelerometer biases in P0.

    Levelling makes the computed specific force at rest exact, so the tilt errors absorb the
    horizontal accelerometer bias: with f^n = (0, 0, g), -[f^n x] psi + C_b^n b_a = 0 gives
    psi_E = (C_b^n b_a)_N / g and psi_N = -(C_b^n b_a)_E / g (Groves §14.2.? / Titterton &
    Weston §10.3.1: alignment accuracy limited by the accelerometer bias). With
    psi_tilt = T b_a + e (e the independent levelling noise already in P0), the joint
    covariance is P_tt = T P_bb T^T + P_ee, P_tb = T P_bb.
    """
    P = np.array(P0, dtype=float)
    T = np.zeros((2, 3))
    T[0] = c_bn[1] / gamma
    T[1] = -c_bn[0] / gamma
    Pbb = P[ba, ba]
    P[att, att] = T @ Pbb @ T.T + P[att, att]
    P[att, ba] = T @ Pbb
    P[ba, att] = (T @ Pbb).T
    return P
