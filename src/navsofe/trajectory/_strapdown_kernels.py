"""Compiled strapdown mechanisation: the scheme of :mod:`navsofe.trajectory.strapdown`, step by step.

The same equations as the NumPy implementation there (coning and sculling corrections, the
true-frame rotation zeta by the trapezoid rule, velocity and position by the trapezoid rule),
solved sequentially: the implicit trapezoid terms of step k -> k+1 by fixed-point iteration on
the state at k+1, starting from the linear extrapolation of the last two states, until the
velocity changes by less than ``tol_vel`` and the position by less than ``tol_pos`` (the
iteration contracts by about dt |d f / d x| ~ 1e-6 per pass: 1.4 to 1.7 passes on average on
the fighter flight); the rates at the new point are those of the last pass. The
NumPy implementation solves the same implicit scheme over windows by waveform iteration; the
two agree to the tolerances (tests/trajectory/test_strapdown.py).

Vertical modes 0 (``"free"``) and 1 (``"reference"``: altitude and vertical velocity from the
reference at every point). Quaternions [w, x, y, z] (Hamilton), q = q_b^t.
"""

from __future__ import annotations

import math

import numpy as np

from navsofe import earth
from navsofe._numba import jit

_A = earth.A
_E2 = earth.E2
_F = earth.F
_OMEGA = earth.OMEGA
_GE = earth.GAMMA_EQUATOR
_K = earth.SOMIGLIANA_K
_M = earth.M_RATIO

__all__ = ["mechanise", "geo", "quat_rotvec", "qmul4"]


@jit
def geo(lat, alt, alpha):  # pragma: no cover - compiled
    """Position-only terms at a point: (sin L, cos L, sin alpha, cos alpha, R_N + h, R_E + h, gamma)."""
    s = math.sin(lat)
    c = math.cos(lat)
    s2 = s * s
    den = 1.0 - _E2 * s2
    sq = math.sqrt(den)
    rm = _A * (1.0 - _E2) / (den * sq) + alt
    rt = _A / sq + alt
    g0 = _GE * (1.0 + _K * s2) / sq
    grav = g0 * (1.0 - 2.0 / _A * (1.0 + _F + _M - 2.0 * _F * s2) * alt + 3.0 * alt * alt / _A ** 2)
    return s, c, math.sin(alpha), math.cos(alpha), rm, rt, grav


@jit
def _geo_terms(s, c, sa, ca, alt):  # pragma: no cover - compiled
    """geo() from the sines and cosines of L and alpha."""
    s2 = s * s
    den = 1.0 - _E2 * s2
    sq = math.sqrt(den)
    rm = _A * (1.0 - _E2) / (den * sq) + alt
    rt = _A / sq + alt
    g0 = _GE * (1.0 + _K * s2) / sq
    grav = g0 * (1.0 - 2.0 / _A * (1.0 + _F + _M - 2.0 * _F * s2) * alt + 3.0 * alt * alt / _A ** 2)
    return s, c, sa, ca, rm, rt, grav


@jit
def _sin_cos_near(s0, c0, d):  # pragma: no cover - compiled
    """sin and cos of x0 + d from those of x0, |d| < 1e-3 rad: the angle sum with the series
    of sin d and cos d to d^5 (the remainder below 2e-22)."""
    d2 = d * d
    cd = 1.0 - d2 * (0.5 - d2 / 24.0)
    sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 / 120.0))
    return s0 * cd + c0 * sd, c0 * cd - s0 * sd


@jit
def geo_near(g0, lat0, alpha0, lat, alt, alpha):  # pragma: no cover - compiled
    """geo(lat, alt, alpha) using the terms g0 at (lat0, alpha0) for the sines and cosines
    when the point is within 1e-3 rad (one mechanisation step is ~1e-6 rad)."""
    dl = lat - lat0
    da = alpha - alpha0
    if abs(dl) > 1e-3 or abs(da) > 1e-3:
        return geo(lat, alt, alpha)
    s, c = _sin_cos_near(g0[0], g0[1], dl)
    sa, ca = _sin_cos_near(g0[2], g0[3], da)
    return _geo_terms(s, c, sa, ca, alt)


@jit
def quat_rotvec(p0, p1, p2):  # pragma: no cover - compiled
    """Quaternion of a rotation vector (series below 1e-3 rad, as strapdown.quat_from_rotvec)."""
    a2 = p0 * p0 + p1 * p1 + p2 * p2
    if a2 < 1e-6:
        s = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0
        c = 1.0 - a2 / 8.0 + a2 * a2 / 384.0
    else:
        a = math.sqrt(a2)
        s = math.sin(0.5 * a) / a
        c = math.cos(0.5 * a)
    return c, s * p0, s * p1, s * p2


@jit
def qmul4(aw, ax, ay, az, bw, bx, by, bz):  # pragma: no cover - compiled
    """Quaternion product a (x) b."""
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@jit
def _rates(g, v0, v1, v2):  # pragma: no cover - compiled
    """omega_it^t, omega_ie^t and (L', lambda', alpha') at a point with geo terms g and v^t."""
    sl, cl, sa, ca, rm, rt, _ = g
    ve = ca * v0 - sa * v1
    vn = sa * v0 + ca * v1
    lat_dot = vn / rm
    lon_dot = ve / (rt * cl)
    alpha_dot = -lon_dot * sl
    wx = -lat_dot
    wy = _OMEGA * cl + ve / rt
    wz = _OMEGA * sl
    return (ca * wx + sa * wy, -sa * wx + ca * wy, wz, sa * _OMEGA * cl, ca * _OMEGA * cl, _OMEGA * sl,
            lat_dot, lon_dot, alpha_dot)


@jit
def _accel(r, grav, v0, v1, v2):  # pragma: no cover - compiled
    """-(2 omega_ie + omega_et) x v - gamma z (omega_et = omega_it - omega_ie)."""
    w0 = r[3] + r[0]
    w1 = r[4] + r[1]
    w2 = r[5] + r[2]
    return -(w1 * v2 - w2 * v1), -(w2 * v0 - w0 * v2), -(w0 * v1 - w1 * v0) - grav


@jit
def mechanise(dth, dv, dt, pth0, pdv0, lat0, lon0, alt0, alpha0, vel0, quat0, mode, alt_ref, vu_ref,
              tol_vel, tol_pos, max_iter, lat, lon, alt, alpha, vel, quat, iters):  # pragma: no cover
    """Mechanise the increments dth, dv (n, 3) of length dt from the initial state.

    ``pth0``, ``pdv0``: the increments before the first (the coning/sculling terms of step 0;
    pass the first increments themselves at the start of a run). Outputs (n+1 points, index 0
    the initial state): ``lat``, ``lon``, ``alt``, ``alpha``, ``vel`` (n+1, 3) v^t, ``quat``
    (n+1, 4); ``iters`` (n,) the passes each step took. Returns 0, or k+1 when step k did not
    converge in ``max_iter`` passes.
    """
    n = dth.shape[0]
    lat[0] = lat0
    lon[0] = lon0
    alt[0] = alt0
    alpha[0] = alpha0
    for i in range(3):
        vel[0, i] = vel0[i]
    qw, qx, qy, qz = quat0[0], quat0[1], quat0[2], quat0[3]
    quat[0, 0], quat[0, 1], quat[0, 2], quat[0, 3] = qw, qx, qy, qz
    g_k = geo(lat0, alt0, alpha0)
    r_k = _rates(g_k, vel0[0], vel0[1], vel0[2])
    a_k = _accel(r_k, g_k[6], vel0[0], vel0[1], vel0[2])
    p0, p1, p2 = pth0[0], pth0[1], pth0[2]
    u0, u1, u2 = pdv0[0], pdv0[1], pdv0[2]
    half = 0.5 * dt
    failed = 0
    for k in range(n):
        t0, t1, t2 = dth[k, 0], dth[k, 1], dth[k, 2]
        d0, d1, d2 = dv[k, 0], dv[k, 1], dv[k, 2]
        # body rotation with the two-sample coning correction; sculling and rotation terms
        ph0 = t0 + (p1 * t2 - p2 * t1) / 12.0
        ph1 = t1 + (p2 * t0 - p0 * t2) / 12.0
        ph2 = t2 + (p0 * t1 - p1 * t0) / 12.0
        b = quat_rotvec(ph0, ph1, ph2)
        e0 = d0 + 0.5 * (t1 * d2 - t2 * d1) + ((p1 * d2 - p2 * d1) + (u1 * t2 - u2 * t1)) / 12.0
        e1 = d1 + 0.5 * (t2 * d0 - t0 * d2) + ((p2 * d0 - p0 * d2) + (u2 * t0 - u0 * t2)) / 12.0
        e2 = d2 + 0.5 * (t0 * d1 - t1 * d0) + ((p0 * d1 - p1 * d0) + (u0 * t1 - u1 * t0)) / 12.0
        # C_b^t at the start of the step
        c00 = qw * qw + qx * qx - qy * qy - qz * qz
        c01 = 2.0 * (qx * qy - qw * qz)
        c02 = 2.0 * (qx * qz + qw * qy)
        c10 = 2.0 * (qx * qy + qw * qz)
        c11 = qw * qw - qx * qx + qy * qy - qz * qz
        c12 = 2.0 * (qy * qz - qw * qx)
        c20 = 2.0 * (qx * qz - qw * qy)
        c21 = 2.0 * (qy * qz + qw * qx)
        c22 = qw * qw - qx * qx - qy * qy + qz * qz
        cd0 = c00 * d0 + c01 * d1 + c02 * d2
        cd1 = c10 * d0 + c11 * d1 + c12 * d2
        cd2 = c20 * d0 + c21 * d1 + c22 * d2
        ce0 = c00 * e0 + c01 * e1 + c02 * e2
        ce1 = c10 * e0 + c11 * e1 + c12 * e2
        ce2 = c20 * e0 + c21 * e1 + c22 * e2
        la, ha, al = lat[k], alt[k], alpha[k]
        v0, v1, v2 = vel[k, 0], vel[k, 1], vel[k, 2]
        # first guess of the point k+1: linear extrapolation
        if k > 0:
            gl = 2.0 * la - lat[k - 1]
            gh = 2.0 * ha - alt[k - 1]
            ga = 2.0 * al - alpha[k - 1]
            gv0 = 2.0 * v0 - vel[k - 1, 0]
            gv1 = 2.0 * v1 - vel[k - 1, 1]
            gv2 = 2.0 * v2 - vel[k - 1, 2]
        else:
            gl, gh, ga, gv0, gv1, gv2 = la, ha, al, v0, v1, v2
        if mode == 1:
            gh = alt_ref[k + 1]
            gv2 = vu_ref[k + 1]
        z0 = z1 = z2 = 0.0
        nlon = lon[k]
        it = 0
        g1 = g_k
        rn = r_k
        while True:
            g1 = geo_near(g_k, la, al, gl, gh, ga)
            r1 = _rates(g1, gv0, gv1, gv2)
            z0 = half * (r_k[0] + r1[0])
            z1 = half * (r_k[1] + r1[1])
            z2 = half * (r_k[2] + r1[2])
            a1 = _accel(r1, g1[6], gv0, gv1, gv2)
            n0 = v0 + ce0 - 0.5 * (z1 * cd2 - z2 * cd1) + half * (a_k[0] + a1[0])
            n1 = v1 + ce1 - 0.5 * (z2 * cd0 - z0 * cd2) + half * (a_k[1] + a1[1])
            if mode == 1:
                n2 = vu_ref[k + 1]
            else:
                n2 = v2 + ce2 - 0.5 * (z0 * cd1 - z1 * cd0) + half * (a_k[2] + a1[2])
            rn = _rates(g1, n0, n1, n2)
            nl = la + half * (r_k[6] + rn[6])
            nlon = lon[k] + half * (r_k[7] + rn[7])
            na = al + half * (r_k[8] + rn[8])
            if mode == 1:
                nh = alt_ref[k + 1]
            else:
                nh = ha + half * (v2 + n2)
            ch = max(abs(n0 - gv0), abs(n1 - gv1), abs(n2 - gv2)) / tol_vel
            ch = max(ch, abs(nl - gl) * _A / tol_pos, abs(nh - gh) / tol_pos, abs(na - ga) * _A / tol_pos)
            gl, gh, ga, gv0, gv1, gv2 = nl, nh, na, n0, n1, n2
            it += 1
            if ch < 1.0:
                break
            if it >= max_iter:
                if failed == 0:
                    failed = k + 1
                break
        iters[k] = it
        # q(k+1) = conj(q(zeta)) (x) q(k) (x) b
        zq = quat_rotvec(z0, z1, z2)
        m = qmul4(qw, qx, qy, qz, b[0], b[1], b[2], b[3])
        qw, qx, qy, qz = qmul4(zq[0], -zq[1], -zq[2], -zq[3], m[0], m[1], m[2], m[3])
        nrm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / nrm, qx / nrm, qy / nrm, qz / nrm
        quat[k + 1, 0], quat[k + 1, 1], quat[k + 1, 2], quat[k + 1, 3] = qw, qx, qy, qz
        lat[k + 1] = gl
        lon[k + 1] = nlon
        alt[k + 1] = gh
        alpha[k + 1] = ga
        vel[k + 1, 0], vel[k + 1, 1], vel[k + 1, 2] = gv0, gv1, gv2
        # the terms at the new point: from the last pass (its position moved by < tol_pos since);
        # the sines and cosines exactly every 256 steps, by the angle sums in between
        if (k & 255) == 255:
            g_k = geo(gl, gh, ga)
            r_k = _rates(g_k, gv0, gv1, gv2)
        else:
            g_k = g1
            r_k = rn
        a_k = _accel(r_k, g_k[6], gv0, gv1, gv2)
        p0, p1, p2 = t0, t1, t2
        u0, u1, u2 = d0, d1, d2
    return failed


def run_mechanise(dtheta: np.ndarray, dv: np.ndarray, dt: float, lat0: float, lon0: float, alt0: float,
                  alpha0: float, vel0: np.ndarray, quat0: np.ndarray, mode: int, alt_ref: np.ndarray | None,
                  vu_ref: np.ndarray | None, tol_vel: float, tol_pos: float, max_iter: int):
    """:func:`mechanise` on fresh output arrays; returns (lat, lon, alt, alpha, vel, quat, iters, failed)."""
    n = len(dtheta)
    lat, lon, alt, alpha = (np.empty(n + 1) for _ in range(4))
    vel = np.empty((n + 1, 3))
    quat = np.empty((n + 1, 4))
    iters = np.zeros(n, dtype=np.int64)
    dth, dvv = _arr(dtheta), _arr(dv)
    empty = np.zeros(1)
    first_th = dth[0] if n else np.zeros(3)
    first_dv = dvv[0] if n else np.zeros(3)
    failed = mechanise(dth, dvv, float(dt), first_th, first_dv, float(lat0), float(lon0), float(alt0),
                       float(alpha0), _arr(vel0), _arr(quat0), int(mode), empty if alt_ref is None else _arr(alt_ref),
                       empty if vu_ref is None else _arr(vu_ref), float(tol_vel), float(tol_pos), int(max_iter),
                       lat, lon, alt, alpha, vel, quat, iters)
    return lat, lon, alt, alpha, vel, quat, iters, int(failed)


def _arr(a) -> np.ndarray:
    """A writable C-contiguous float64 array (one compiled signature for every caller)."""
    return np.require(a, np.float64, ("C", "W"))
