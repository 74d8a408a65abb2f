"""One-point forms of the frame and Earth formulas that the recorded-data filter evaluates at
every epoch: the equations of :mod:`navsofe.frames`, :mod:`navsofe.earth` and
:mod:`navsofe.trajectory.strapdown`, for a single point in Python floats.

The array versions broadcast over any shape, which costs microseconds of set-up per call;
the filter calls these tens of thousands of times with scalars. Each function names the
array function whose equation it evaluates (tests/ins/test_point.py checks they agree).
"""

from __future__ import annotations

import math

import numpy as np

from navsofe import earth

__all__ = ["radii", "dcm_nav_from_true", "dcm_body_to_nav", "rotate_wander", "llh_offset", "enu_offset", "skew",
           "dcm_from_rotation_vector", "quat_from_dcm", "rotate_quat", "euler_from_dcm_bn", "earth_rate_plus_transport"]

_A, _E2 = earth.A, earth.E2


def radii(lat: float) -> tuple[float, float]:
    """(R_N, R_E) of :func:`navsofe.earth.meridian_radius`, :func:`~navsofe.earth.transverse_radius` [m]."""
    s = math.sin(lat)
    den = 1.0 - _E2 * s * s
    return _A * (1.0 - _E2) / den ** 1.5, _A / math.sqrt(den)


def dcm_nav_from_true(wander: float) -> np.ndarray:
    """C_t^n (:func:`navsofe.frames.dcm_nav_from_true`)."""
    c, s = math.cos(wander), math.sin(wander)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def dcm_body_to_nav(quat: np.ndarray, wander: float) -> np.ndarray:
    """C_b^n = C_t^n C_b^t from q_b^t (:func:`navsofe.trajectory.strapdown.dcm_from_quat`)."""
    w, x, y, z = quat.tolist()
    b00 = w * w + x * x - y * y - z * z
    b01 = 2 * (x * y - w * z)
    b02 = 2 * (x * z + w * y)
    b10 = 2 * (x * y + w * z)
    b11 = w * w - x * x + y * y - z * z
    b12 = 2 * (y * z - w * x)
    c, s = math.cos(wander), math.sin(wander)
    return np.array([[c * b00 - s * b10, c * b01 - s * b11, c * b02 - s * b12],
                     [s * b00 + c * b10, s * b01 + c * b11, s * b02 + c * b12],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])


def rotate_wander(v: np.ndarray, wander: float) -> np.ndarray:
    """C_t^n v: true-frame components to east-north-up."""
    c, s = math.cos(wander), math.sin(wander)
    a, b, u = v.tolist()
    return np.array([c * a - s * b, s * a + c * b, u])


def llh_offset(lat: float, lon: float, alt: float, d: np.ndarray) -> tuple[float, float, float]:
    """:func:`navsofe.earth.llh_offset` for one point."""
    de, dn, du = d.tolist()
    rm, rt = radii(lat)
    return lat + dn / (rm + alt), lon + de / ((rt + alt) * math.cos(lat)), alt + du


def enu_offset(lat: float, lon: float, alt: float, lat0: float, lon0: float, alt0: float) -> np.ndarray:
    """:func:`navsofe.earth.enu_offset` for one point."""
    rm, rt = radii(lat0)
    dlon = lon - lon0
    dlon = dlon - 2.0 * math.pi * round(dlon / (2.0 * math.pi))
    return np.array([dlon * (rt + alt0) * math.cos(lat0), (lat - lat0) * (rm + alt0), alt - alt0])


def skew(v: np.ndarray) -> np.ndarray:
    """[v x] (:func:`navsofe.frames.skew`) of one vector."""
    a, b, c = v.tolist()
    return np.array([[0.0, -c, b], [c, 0.0, -a], [-b, a, 0.0]])


def dcm_from_rotation_vector(phi: np.ndarray) -> np.ndarray:
    """exp([phi x]) (:func:`navsofe.frames.dcm_from_rotation_vector`)."""
    k = skew(phi)
    a = math.sqrt(float(phi @ phi))
    kk = k @ k
    if a < 1e-8:
        return np.eye(3) + k + 0.5 * kk
    return np.eye(3) + math.sin(a) / a * k + (1 - math.cos(a)) / a**2 * kk


def quat_from_dcm(c: np.ndarray) -> np.ndarray:
    """:func:`navsofe.trajectory.strapdown.quat_from_dcm` (Shepperd's method) in floats."""
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = c.tolist()
    tr = c00 + c11 + c22
    i = max(range(4), key=(tr, c00, c11, c22).__getitem__)
    if i == 0:
        w = 0.5 * math.sqrt(1 + tr)
        q = (w, (c21 - c12) / (4 * w), (c02 - c20) / (4 * w), (c10 - c01) / (4 * w))
    elif i == 1:
        x = 0.5 * math.sqrt(1 + 2 * c00 - tr)
        q = ((c21 - c12) / (4 * x), x, (c01 + c10) / (4 * x), (c02 + c20) / (4 * x))
    elif i == 2:
        y = 0.5 * math.sqrt(1 + 2 * c11 - tr)
        q = ((c02 - c20) / (4 * y), (c01 + c10) / (4 * y), y, (c12 + c21) / (4 * y))
    else:
        z = 0.5 * math.sqrt(1 + 2 * c22 - tr)
        q = ((c10 - c01) / (4 * z), (c02 + c20) / (4 * z), (c12 + c21) / (4 * z), z)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return np.array([q[0] / n, q[1] / n, q[2] / n, q[3] / n])


def rotate_quat(q: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """q(phi) (x) q, normalised: the attitude q_b^t turned by the rotation vector phi (true-frame
    components), C_b^t <- exp([phi x]) C_b^t (quaternion of phi as
    :func:`navsofe.trajectory.strapdown.quat_from_rotvec`)."""
    p0, p1, p2 = phi.tolist()
    a2 = p0 * p0 + p1 * p1 + p2 * p2
    if a2 < 1e-6:
        s, c = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0, 1.0 - a2 / 8.0 + a2 * a2 / 384.0
    else:
        a = math.sqrt(a2)
        s, c = math.sin(0.5 * a) / a, math.cos(0.5 * a)
    aw, ax, ay, az = c, s * p0, s * p1, s * p2
    bw, bx, by, bz = q.tolist()
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return np.array([w / n, x / n, y / n, z / n])


def euler_from_dcm_bn(c_bn: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw of C_n^b = c_bn^T (:func:`navsofe.frames.euler_from_dcm_body_from_true`)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = c_bn.tolist()
    # C_n^b[i, j] = c_bn[j, i]
    pitch = math.asin(min(1.0, max(-1.0, a20)))
    roll = math.atan2(-a21, -a22)
    yaw = math.atan2(a00, a10)
    return roll, pitch, yaw


def earth_rate_plus_transport(lat: float, alt: float, v: np.ndarray) -> np.ndarray:
    """omega_ie^n + omega_en^n (:func:`navsofe.earth.earth_rate_nav` + :func:`~navsofe.earth.transport_rate_nav`)."""
    ve, vn, _ = v.tolist()
    rm, rt = radii(lat)
    rm += alt
    rt += alt
    return np.array([0.0 - vn / rm, earth.OMEGA * math.cos(lat) + ve / rt,
                     earth.OMEGA * math.sin(lat) + ve * math.tan(lat) / rt])
