"""LN-93 F along the filter's own trajectory (seed §2.6.1, §4.4.1, eqs 4.7-4.18).

MSOFE's extended Kalman filter evaluates F at the filter's estimate of the trajectory, not at
the true one. The INS indicates the true trajectory corrupted by its errors and the filter
corrects it by its estimates. The LN-93 states are "computed minus true" (Appendix A), so
indicated = true + x and the filter's trajectory is indicated - x_hat = true + e, with
e = x - x_hat the estimation error. To first order in e (eqs 4.8, 4.12, 4.14 with the reference
latitude and wander angle):

    (dPhi, dlambda, dalpha) = A(Phi, alpha) (dtheta_x, dtheta_y, dtheta_z),
    Phi_hat = Phi + dPhi,  alpha_hat = alpha + dalpha,  h_hat = h + e_h,
    V_hat = V + e_V (eq 4.18, true-frame components).

The specific force and the attitude stay the true trajectory's (eq 4.18's note: "the specific
force vector utilized in the filter is obtained from the true trajectory data"), as do the
vertical-channel gains k1-k4 and the gravity-error correlation rate beta_dg. What changes is
the navigation block F[0:9, 0:9] of Table C.1: Omega^t = Omega (cos Phi sin alpha,
cos Phi cos alpha, sin Phi) (eq 3.3), the inverse radii C_RX, C_RY (eqs 3.5-3.6), the
transport rate rho = (-V_y C_RY, V_x C_RX) (eq 3.4) and the V terms. ``nav_block`` computes
that block for a batch of trajectories with plain arithmetic, so the sensitivity dF/de_k is
exact by a complex step (Squire & Trapp 1998).
"""

from __future__ import annotations

import numpy as np

from . import parameters as par

#: Model indices of the states whose errors move the filter's trajectory:
#: dtheta_x, dtheta_y, dtheta_z, dV_x, dV_y, dV_z, dh.
TRAJECTORY_STATES = np.array([0, 1, 2, 6, 7, 8, 9])
#: Model indices of the attitude errors dphi_x, dphi_y, dphi_z (second-order terms,
#: :func:`attitude_sensitivity`).
ATTITUDE_STATES = np.array([3, 4, 5])
_ATT = slice(3, 6)
_VEL = slice(6, 9)
_NAV = slice(0, 9)
# term-table columns (model.py's layout)
_AT = slice(16, 19)
_CRX, _CRY = 27, 28
_V = slice(19, 22)
_LAT, _ALPHA = 34, 35
_COMPLEX_STEP = 1e-30


def trajectory_offsets(v: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, ...]:
    """(dPhi, dalpha, dh, dV (..., 3)) of the filter's trajectory from the errors e (..., 93).

    ``v`` is the reference (true) term row at t. Eqs 4.8, 4.12, 4.14 to first order in e, with
    the reference latitude and wander angle: dPhi = -cos(alpha) e_x + sin(alpha) e_y,
    dalpha = e_z - tan(Phi) (sin(alpha) e_x + cos(alpha) e_y)  (= dtheta_z - dlambda sin Phi).
    """
    lat, alpha = v[_LAT], v[_ALPHA]
    ca, sa, tl = np.cos(alpha), np.sin(alpha), np.tan(lat)
    ex, ey, ez = e[..., 0], e[..., 1], e[..., 2]
    dlat = -ca * ex + sa * ey
    dalpha = ez - tl * (sa * ex + ca * ey)
    return dlat, dalpha, e[..., 9], e[..., 6:9]


def nav_block(v: np.ndarray, dlat, dalpha, dh, dV) -> np.ndarray:
    """F[0:9, 0:9] (..., 9, 9) of Table C.1 on the trajectory offset by (dlat, dalpha, dh, dV).

    ``v``: the reference term row (true trajectory); the offsets broadcast over a batch and may
    be complex (for the complex-step derivative). At zero offsets this is the block of
    ``model._fill_f`` up to rounding (Omega^t recomputed from Phi and alpha).
    """
    lat = v[_LAT] + dlat
    alpha = v[_ALPHA] + dalpha
    cl = np.cos(lat)
    s = (cl * np.sin(alpha), cl * np.cos(alpha), np.sin(lat))  # c_tl row 2 (eq 3.3)
    lat0, alpha0 = v[_LAT], v[_ALPHA]
    s0 = (np.cos(lat0) * np.sin(alpha0), np.cos(lat0) * np.cos(alpha0), np.sin(lat0))
    a, f = par.A, par.FLATTENING
    # eqs 3.5-3.6 as increments on the reference's C_RX, C_RY (which carry its altitude)
    crx = v[_CRX] + (-dh / a - f * ((s[2] ** 2 - s0[2] ** 2) - 2.0 * (s[0] ** 2 - s0[0] ** 2))) / a
    cry = v[_CRY] + (-dh / a - f * ((s[2] ** 2 - s0[2] ** 2) - 2.0 * (s[1] ** 2 - s0[1] ** 2))) / a
    Vx, Vy, Vz = (v[_V][i] + dV[..., i] for i in range(3))
    Ox, Oy, Oz = (par.OMEGA * si for si in s)
    rx, ry = -Vy * cry, Vx * crx
    Ax, Ay, Az = v[_AT]
    wx, wy, wz = Ox + rx, Oy + ry, Oz
    shape = np.broadcast(Vx, Ox, crx).shape
    dtype = np.result_type(Vx, Ox, crx, float)
    F = np.zeros(shape + (9, 9), dtype=dtype)

    def put(i, j, val):
        F[..., i, j] = val

    put(0, 2, -ry), put(0, 7, -cry)
    put(1, 2, rx), put(1, 6, crx)
    put(2, 0, ry), put(2, 1, -rx)
    put(3, 1, -Oz), put(3, 2, Oy), put(3, 4, wz), put(3, 5, -wy), put(3, 7, -cry)
    put(4, 0, Oz), put(4, 2, -Ox), put(4, 3, -wz), put(4, 5, wx), put(4, 6, crx)
    put(5, 0, -Oy), put(5, 1, Ox), put(5, 3, wy), put(5, 4, -wx)
    put(6, 0, -2.0 * Vy * Oy - 2.0 * Vz * Oz), put(6, 1, 2.0 * Vy * Ox), put(6, 2, 2.0 * Vz * Ox)
    put(6, 4, -Az), put(6, 5, Ay), put(6, 6, -Vz * crx), put(6, 7, 2.0 * Oz), put(6, 8, -ry - 2.0 * Oy)
    put(7, 0, 2.0 * Vx * Oy), put(7, 1, -2.0 * Vx * Ox - 2.0 * Vz * Oz), put(7, 2, 2.0 * Vz * Oy)
    put(7, 3, Az), put(7, 5, -Ax), put(7, 6, -2.0 * Oz), put(7, 7, -Vz * cry), put(7, 8, rx + 2.0 * Ox)
    put(8, 0, 2.0 * Vx * Oz), put(8, 1, 2.0 * Vy * Oz), put(8, 2, -2.0 * Vy * Oy - 2.0 * Vx * Ox)
    put(8, 3, -Ay), put(8, 4, Ax)
    put(8, 6, ry + 2.0 * Oy + Vx * crx), put(8, 7, -rx - 2.0 * Ox + Vy * cry)
    return F


def f_along(F0: np.ndarray, v: np.ndarray, e: np.ndarray) -> np.ndarray:
    """F (B, 93, 93) on the filter's trajectories true + e (e (B, 93), model order), exactly:
    the reference F0 with its navigation block replaced (as an increment, so that e = 0 gives
    F0 bit for bit)."""
    e = np.atleast_2d(np.asarray(e, dtype=float))
    F = np.broadcast_to(F0, (e.shape[0],) + F0.shape).copy()
    zero = np.zeros(e.shape[0])
    F[:, _NAV, _NAV] += nav_block(v, *trajectory_offsets(v, e)) - nav_block(v, zero, zero, zero, np.zeros((e.shape[0], 3)))
    return F


def f_sensitivity(v: np.ndarray) -> np.ndarray:
    """G (7, 93, 93): dF/de_k at the reference trajectory for k in :data:`TRAJECTORY_STATES`,
    by a complex step through :func:`trajectory_offsets` and :func:`nav_block` (exact to
    rounding, no subtraction)."""
    k = len(TRAJECTORY_STATES)
    e = np.zeros((k, 93), dtype=complex)
    e[np.arange(k), TRAJECTORY_STATES] = 1j * _COMPLEX_STEP
    G = np.zeros((k, 93, 93))
    G[:, _NAV, _NAV] = nav_block(v, *trajectory_offsets(v, e)).imag / _COMPLEX_STEP
    return G


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def attitude_sensitivity(v: np.ndarray) -> np.ndarray:
    """G (3, 93, 93): the second-order attitude terms of the velocity error equation.

    The INS resolves the specific force A (true frame, the term row's A_x, A_y, A_z) with its
    erroneous attitude E = exp(-[dphi x]) (dphi the rotation vector of the attitude error:
    with it the tilts' own dynamics dphi' = -omega x dphi is exact, the error DCM being
    conjugated by the frame rotation), so the velocity error is driven by

        (E - I) A = -[dphi x] A + (1/2) [dphi x]^2 A + O(dphi^3),

    whose first-order term is Table C.1's A x dphi and whose Hessian is
    d^2/(dphi_k dphi_j) = (1/2) ([e_k x][e_j x] + [e_j x][e_k x]) A, symmetric in (k, j):
    F(dphi) = F0 + sum_k dphi_k G_k is the Jacobian of the second-order model. With a 10-30 deg
    heading error (a coarse alignment) the tilt-driven velocity error is rotated by the heading
    error, (1/2) dphi_z dphi_x A_z in dV_x: 9-26 % of the first-order term (the third order,
    -(|dphi|^2/6) dphi x A, is 0.5-4.5 %). Sensor-error products (E - I) C eps, of the heading
    error with the gyro and accelerometer errors, are left out (docs/engine.md)."""
    A = np.asarray(v[_AT], dtype=float)
    e = np.eye(3)
    G = np.zeros((3, 93, 93))
    for k in range(3):
        for j in range(3):
            G[k, _VEL, 3 + j] = 0.5 * (_skew(e[k]) @ _skew(e[j]) + _skew(e[j]) @ _skew(e[k])) @ A
    return G
