"""Reference frames and direction cosine matrices (seed §2.2–2.3, eqs 2.5–2.10).

Frames:
  * GPS ECEF (g): X to the Greenwich meridian on the equator, Z along the spin axis.
  * Litton ECEF (l) (seed §2.2.1): Y along the spin axis, Z to Greenwich/equator,
    X 90 deg east of Z. Hence X_g = Z_l, Y_g = X_l, Z_g = Y_l.
  * Navigation (n): east, north, up (seed §2.2.2).
  * True (t): wander-azimuth frame, the navigation frame rotated counter-clockwise
    about up by the wander angle alpha (seed §2.2.3, eq 2.8).
  * Body (b): x nose, y right wing, z down (seed §2.2.6).

A DCM named ``dcm_a_from_b`` is C_b^a: x^a = C_b^a x^b. Every function accepts
arrays of angles and returns matrices of shape (..., 3, 3).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

#: C_l^g: GPS ECEF components from Litton ECEF components (seed §2.2.1).
DCM_GPS_FROM_LITTON = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: C_g^l = (C_l^g)^T.
DCM_LITTON_FROM_GPS = DCM_GPS_FROM_LITTON.T.copy()


def _stack(rows: list[list[np.ndarray]]) -> np.ndarray:
    """Matrices (..., m, k) from m x k broadcastable entries (held (m, k, ...) in memory)."""
    shapes = [np.shape(x) for row in rows for x in row]
    shape = () if not any(shapes) else np.broadcast_shapes(*shapes)
    arr = np.empty((len(rows), len(rows[0])) + shape)
    for i, row in enumerate(rows):
        for j, x in enumerate(row):
            arr[i, j] = x
    return np.moveaxis(arr, (0, 1), (-2, -1)) if shape else arr


def dcm_litton_from_nav(lat: ArrayLike, lon: ArrayLike) -> np.ndarray:
    """C_n^l of seed eq 2.6: Litton ECEF components from east-north-up components."""
    lat = np.asarray(lat, dtype=float)
    lon = np.asarray(lon, dtype=float)
    sl, cl = np.sin(lon), np.cos(lon)
    sp, cp = np.sin(lat), np.cos(lat)
    z = np.zeros(np.broadcast(lat, lon).shape)
    return _stack([[cl + z, -sl * sp, sl * cp], [z, cp + z, sp + z], [-sl + z, -cl * sp, cl * cp]])


def dcm_gps_from_nav(lat: ArrayLike, lon: ArrayLike) -> np.ndarray:
    """C_n^g: GPS ECEF components from east-north-up components (= C_l^g C_n^l)."""
    return DCM_GPS_FROM_LITTON @ dcm_litton_from_nav(lat, lon)


def dcm_nav_from_gps(lat: ArrayLike, lon: ArrayLike) -> np.ndarray:
    """C_g^n = (C_n^g)^T: east-north-up components from GPS ECEF components; its rows are the
    east, north and up unit vectors in GPS ECEF."""
    return np.ascontiguousarray(np.swapaxes(dcm_gps_from_nav(lat, lon), -1, -2))


def dcm_nav_from_true(wander_angle: ArrayLike) -> np.ndarray:
    """C_t^n of seed eq 2.8: the true frame is the navigation frame rotated by +alpha about up."""
    a = np.asarray(wander_angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    z = np.zeros_like(a)
    o = np.ones_like(a)
    return _stack([[c, -s, z], [s, c, z], [z, z, o]])


def dcm_litton_from_true(lat: ArrayLike, lon: ArrayLike, wander_angle: ArrayLike) -> np.ndarray:
    """C_t^l = C_n^l C_t^n. Its second row is the spin axis in true-frame components (eq 3.3)."""
    return dcm_litton_from_nav(lat, lon) @ dcm_nav_from_true(wander_angle)


def dcm_body_from_true(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> np.ndarray:
    """C_t^b of seed eq 2.10 (roll phi, pitch theta, yaw psi).

    C_t^b = R1(phi) R2(theta) R3(psi) M with M = [[0,1,0],[1,0,0],[0,0,-1]], which maps the
    true (x, y, up) axes to a (y, x, down) "north-east-down" triad. Yaw is measured from the
    true y axis toward the true x axis, so the true heading is yaw - alpha.

    OCR resolution: the seed prints element (3,2) as cos(phi) sin(theta) cos(psi) + sin(phi) cos(psi);
    orthogonality of the rows requires + sin(phi) sin(psi), which is what this product gives
    (tests/test_frames.py checks orthogonality and the printed elements that are legible).
    """
    r = np.asarray(roll, dtype=float)
    p = np.asarray(pitch, dtype=float)
    y = np.asarray(yaw, dtype=float)
    sr, cr = np.sin(r), np.cos(r)
    sp, cp = np.sin(p), np.cos(p)
    sy, cy = np.sin(y), np.cos(y)
    return _stack([
        [cp * sy, cp * cy, sp + 0 * r],
        [sr * sp * sy + cr * cy, sr * sp * cy - cr * sy, -sr * cp],
        [cr * sp * sy - sr * cy, cr * sp * cy + sr * sy, -cr * cp],
    ])


def euler_from_dcm_body_from_true(c_tb: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll, pitch, yaw [rad] from C_t^b (inverse of :func:`dcm_body_from_true`)."""
    c = np.asarray(c_tb, dtype=float)
    pitch = np.arcsin(np.clip(c[..., 0, 2], -1.0, 1.0))
    roll = np.arctan2(-c[..., 1, 2], -c[..., 2, 2])
    yaw = np.arctan2(c[..., 0, 0], c[..., 0, 1])
    return roll, pitch, yaw


def dcm_euler321(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> np.ndarray:
    """C = R1(roll) R2(pitch) R3(yaw): components in a frame rotated from a reference frame by the
    aerospace 3-2-1 Euler angles (yaw about z, pitch about y, roll about x) from the reference
    components (Titterton & Weston eq 3.47).

    :func:`dcm_body_from_true` is this product times M, and M is its own inverse, so C is C_t^b
    with its columns taken in the order (y, x, -z): the same closed form, not a second one.
    """
    c = dcm_body_from_true(roll, pitch, yaw)
    return np.stack([c[..., 1], c[..., 0], -c[..., 2]], axis=-1)


def dcm_from_rotation_vector(phi: ArrayLike) -> np.ndarray:
    """exp([phi x]) for one rotation vector phi (3,) [rad] (Rodrigues' formula; series below 1e-8 rad)."""
    phi = np.asarray(phi, dtype=float)
    a = float(np.linalg.norm(phi))
    k = skew(phi)
    if a < 1e-8:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + np.sin(a) / a * k + (1 - np.cos(a)) / a**2 * k @ k


def dcm_body_from_nav(roll: ArrayLike, pitch: ArrayLike, heading: ArrayLike) -> np.ndarray:
    """C_n^b for the east-north-up navigation frame (wander angle zero, heading = yaw)."""
    return dcm_body_from_true(roll, pitch, heading)


def skew(v: ArrayLike) -> np.ndarray:
    """Skew-symmetric cross-product matrix [v x], shape (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    return _stack([[z, -v[..., 2], v[..., 1]], [v[..., 2], z, -v[..., 0]], [-v[..., 1], v[..., 0], z]])


def small_angle_matrix(angles: ArrayLike) -> np.ndarray:
    """The skew matrix of seed eqs 2.2 and 2.4 for small angles (x, y, z): I + this = C_t^p.

    Read from the physics, the matrix is -[angles x]:
    [[0, z, -y], [-z, 0, x], [y, -x, 0]]. The seed's (2,1) and (2,3) entries as printed,
    -x and x, are OCR errors for -z and x (a skew-symmetric matrix must have (2,1) = -(1,2)).
    """
    return -skew(angles)
