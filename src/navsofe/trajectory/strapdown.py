"""Strapdown INS mechanisation in the LN-93 true (wander-azimuth) frame.

Inputs are gyro angle increments dtheta_k and accelerometer velocity increments dv_k over
intervals of length dt (``time_imu`` ends), and an initial state. Per interval k
(Savage, *Strapdown Analytics* (2000) §7.1.1, §7.2.2; Titterton & Weston (2004) §11.2):

* body attitude increment: rotation vector phi_k = dtheta_k + (1/12) dtheta_{k-1} x dtheta_k
  (two-sample coning correction, exact for a linearly varying rate);
* true-frame increment: zeta_k = int omega_it^t dt by the trapezoid rule, where
  omega_it^t = C_n^t (omega_ie^n + omega_en^n) + (0, 0, alpha') and alpha' = -lambda' sin L so
  that omega_it,z^t = Omega_z (seed eq 3.4);
* attitude: q_b^t(k+1) = q_t(k)^t(k+1) (x) q_b^t(k) (x) q_b(k+1)^b(k) (quaternions);
* velocity, seed eq 2.11 / Groves eq 5.54 in true-frame axes:
  v^t(k+1) = v^t(k) + C_b^t(k) [dv + 1/2 dtheta x dv + 1/12 (dtheta_{k-1} x dv + dv_{k-1} x dtheta)]
  - 1/2 zeta x C_b^t(k) dv + int [g^t - (2 Omega_ie^t + omega_et^t) x v^t] dt,
  with the sculling/rotation terms of Savage eq 7.2.2.2-22 and the last integral by the
  trapezoid rule; g^t = (0, 0, -gamma(L, h)) normal gravity;
* position, seed eqs 2.12-2.15: L' = v_N/(R_N + h), lambda' = v_E/((R_E + h) cos L),
  alpha' = -lambda' sin L, h' = v_U, all by the trapezoid rule.

The trapezoid terms make the scheme implicit. With numba (the ``"free"`` and ``"reference"``
modes) it is solved step by step, each step's implicit terms by fixed-point iteration
(:mod:`navsofe.trajectory._strapdown_kernels`). Without numba (``NAVSOFE_NO_NUMBA=1``), and
for ``"baro"``, it is solved over windows of ``window`` steps by fixed-point (waveform)
iteration, every step of a window at once in NumPy: the quaternion products are cumulative
products computed by a parallel prefix scan, the velocity and position updates cumulative
sums. Both converge to the sequential solution of the implicit scheme to the tolerances
(``tol_vel``, ``tol_pos``).

Vertical channel (``vertical``): ``"free"`` (unaided, unstable with time constant
sqrt(R/2g)), ``"reference"`` (altitude and vertical velocity set to a reference, e.g. truth),
or ``"baro"``, the LN-93 baro-damped third-order loop of seed §3.1.2 (eqs 3.13-3.19 and the
rows 9-13 of the error-model dynamics, Table C.1): with e = h_L - h_B - S_4,

  h' = v_U - k1 e - S4,  v_U' = a_U - k2 e - S3,  h_L' = h - h_L,  S3' = k3 e,
  S4' = k4 (h_L' - h_B') - (1 - k4) S4,

where h_L is the inertial altitude lagged by 1 s, h_B the barometric altitude (the reference
passed through a first-order lag of ``baro_lag`` seconds, the pneumatic lag h_L is built to
match), and the gains follow eqs 3.13-3.19 from |v_U| in ft/s with Delta_0 updated once a
second. The Litton equations carry implied unit time constants (the "1" in F(10,13) = k1 - 1,
F(11,11) = -1, F(13,13) = k4 - 1); they are 1 s here, so S4 is in metres and S3 in m/s^2.
The loop is linear given a_U and the gains, and is propagated exactly (for the
trapezoid rule) by a prefix scan of its affine step maps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from navsofe import earth, frames
from navsofe.ln93_vertical import DELTA0_INITIAL_FPS, loop_gains, next_delta0

# -- quaternions [w, x, y, z], Hamilton convention -----------------------------------------


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion product a (x) b, broadcasting over leading axes."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_from_rotvec(phi: np.ndarray) -> np.ndarray:
    """Quaternion of rotation vector phi (series near zero for full precision)."""
    phi = np.asarray(phi, dtype=float)
    a2 = np.sum(phi * phi, axis=-1)
    a = np.sqrt(a2)
    small = a < 1e-3
    half = 0.5 * a
    s = np.where(small, 0.5 - a2 / 48.0 + a2 * a2 / 3840.0,
                 np.sin(half) / np.where(small, 1.0, a))
    c = np.where(small, 1.0 - a2 / 8.0 + a2 * a2 / 384.0, np.cos(half))
    return np.concatenate([c[..., None], s[..., None] * phi], axis=-1)


def dcm_from_quat(q: np.ndarray) -> np.ndarray:
    """C such that x^t = C x^b for q = q_b^t."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z], -1),
    ], axis=-2)


def quat_from_dcm(c: np.ndarray) -> np.ndarray:
    """Quaternion q_b^t of a single DCM C_b^t (Shepperd's method)."""
    c = np.asarray(c, dtype=float)
    tr = np.trace(c)
    cands = np.array([tr, c[0, 0], c[1, 1], c[2, 2]])
    i = int(np.argmax(cands))
    if i == 0:
        w = 0.5 * np.sqrt(1 + tr)
        q = [w, (c[2, 1] - c[1, 2]) / (4 * w), (c[0, 2] - c[2, 0]) / (4 * w),
             (c[1, 0] - c[0, 1]) / (4 * w)]
    elif i == 1:
        x = 0.5 * np.sqrt(1 + 2 * c[0, 0] - tr)
        q = [(c[2, 1] - c[1, 2]) / (4 * x), x, (c[0, 1] + c[1, 0]) / (4 * x),
             (c[0, 2] + c[2, 0]) / (4 * x)]
    elif i == 2:
        y = 0.5 * np.sqrt(1 + 2 * c[1, 1] - tr)
        q = [(c[0, 2] - c[2, 0]) / (4 * y), (c[0, 1] + c[1, 0]) / (4 * y), y,
             (c[1, 2] + c[2, 1]) / (4 * y)]
    else:
        z = 0.5 * np.sqrt(1 + 2 * c[2, 2] - tr)
        q = [(c[1, 0] - c[0, 1]) / (4 * z), (c[0, 2] + c[2, 0]) / (4 * z),
             (c[1, 2] + c[2, 1]) / (4 * z), z]
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _prefix(x: np.ndarray, op) -> np.ndarray:
    """Inclusive prefix scan out[k] = x[0] op x[1] op ... op x[k] (Hillis-Steele)."""
    out = x
    d = 1
    n = len(x)
    while d < n:
        out = np.concatenate([out[:d], op(out[:-d], out[d:])])
        d *= 2
    return out


# -- sensor errors -----------------------------------------------------------------------------


@dataclass
class ImuErrors:
    """Deterministic sensor errors to inject (SI units; body axes).

    Measured increments: dtheta' = (I + S_g) dtheta + b_g dt, dv' = (I + S_a) dv + b_a dt,
    where S is diag(scale) or a full 3x3 scale-factor/misalignment matrix.
    """

    gyro_bias: np.ndarray | list | None = None  # rad/s
    accel_bias: np.ndarray | list | None = None  # m/s^2
    gyro_scale: np.ndarray | list | None = None  # dimensionless (3,) or (3, 3)
    accel_scale: np.ndarray | list | None = None

    def apply(self, dtheta: np.ndarray, dv: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        return corrupt_increments(dtheta, dv, dt, self.gyro_bias, self.accel_bias,
                                  self.gyro_scale, self.accel_scale)


def _scale_matrix(s) -> np.ndarray:
    s = np.asarray(s, dtype=float)
    return np.diag(s) if s.shape == (3,) else s.reshape(3, 3)


def corrupt_increments(dtheta: np.ndarray, dv: np.ndarray, dt: float, gyro_bias=None,
                       accel_bias=None, gyro_scale=None,
                       accel_scale=None) -> tuple[np.ndarray, np.ndarray]:
    """Apply biases [rad/s, m/s^2] and scale factors to ideal increments (see ImuErrors)."""
    dth = np.array(dtheta, dtype=float)
    dvv = np.array(dv, dtype=float)
    if gyro_scale is not None:
        dth = dth + dth @ _scale_matrix(gyro_scale).T
    if accel_scale is not None:
        dvv = dvv + dvv @ _scale_matrix(accel_scale).T
    if gyro_bias is not None:
        dth = dth + np.asarray(gyro_bias, dtype=float) * dt
    if accel_bias is not None:
        dvv = dvv + np.asarray(accel_bias, dtype=float) * dt
    return dth, dvv


# -- navigation-frame helpers --------------------------------------------------------------------


def _nav_rates(lat, alt, alpha, v_t):
    """omega_it^t, omega_ie^t, v^n and position rates for states along a window."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    # v^n = C_t^n v^t (seed eq 2.8)
    ve = ca * v_t[:, 0] - sa * v_t[:, 1]
    vn = sa * v_t[:, 0] + ca * v_t[:, 1]
    vu = v_t[:, 2]
    rm = earth.meridian_radius(lat) + alt
    rt = earth.transverse_radius(lat) + alt
    cl, sl = np.cos(lat), np.sin(lat)
    lat_dot = vn / rm
    lon_dot = ve / (rt * cl)
    alpha_dot = -lon_dot * sl
    # omega_in^n + omega_nt^n in ENU: (-vN/rm, Omega cL + vE/rt, Omega sL + 0)
    wx_n = -lat_dot
    wy_n = earth.OMEGA * cl + ve / rt
    wz_n = earth.OMEGA * sl
    w_it = np.stack([ca * wx_n + sa * wy_n, -sa * wx_n + ca * wy_n, wz_n], axis=-1)
    w_ie = np.stack([sa * earth.OMEGA * cl, ca * earth.OMEGA * cl, earth.OMEGA * sl], axis=-1)
    return w_it, w_ie, lat_dot, lon_dot, alpha_dot, vu


@dataclass
class StrapdownResult:
    """Navigation solution at the IMU interval boundaries (index 0 = initial state)."""

    time: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    wander_angle: np.ndarray
    vel_t: np.ndarray
    quat: np.ndarray
    extra: dict = field(default_factory=dict)
    #: fixed-point iterations used by each window
    iterations: list = field(default_factory=list)

    @property
    def dcm_body_to_true(self) -> np.ndarray:
        return dcm_from_quat(self.quat)

    def euler(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Roll, pitch, yaw [rad] (seed eq 2.10) from C_t^b = (C_b^t)^T."""
        c_tb = np.swapaxes(self.dcm_body_to_true, -1, -2)
        return frames.euler_from_dcm_body_from_true(c_tb)

    @property
    def vel_nav(self) -> np.ndarray:
        a = self.wander_angle
        v = self.vel_t
        return np.stack([np.cos(a) * v[:, 0] - np.sin(a) * v[:, 1],
                         np.sin(a) * v[:, 0] + np.cos(a) * v[:, 1], v[:, 2]], axis=-1)

    def to_dataset(self) -> xr.Dataset:
        """The solution with the trajectory variable names (time = IMU boundaries)."""
        roll, pitch, yaw = self.euler()
        vn = self.vel_nav
        heading = np.mod(yaw - self.wander_angle, 2 * np.pi)
        ds = xr.Dataset(coords={"time": ("time", self.time, {"units": "s", "long_name": "time"}),
                                "axis": ("axis", np.array(["x", "y", "z"]))})
        items = {
            "lat": (self.lat, "rad"), "lon": (self.lon, "rad"), "alt": (self.alt, "m"),
            "wander_angle": (self.wander_angle, "rad"), "vel_east": (vn[:, 0], "m/s"),
            "vel_north": (vn[:, 1], "m/s"), "vel_up": (vn[:, 2], "m/s"),
            "roll": (roll, "rad"), "pitch": (pitch, "rad"), "yaw": (yaw, "rad"),
            "heading": (heading, "rad"),
        }
        for k, (v, u) in items.items():
            ds[k] = ("time", v, {"units": u, "long_name": f"strapdown {k}"})
        ds["vel_t"] = (("time", "axis"), self.vel_t, {"units": "m/s", "long_name": "strapdown v^t"})
        for k, v in self.extra.items():
            ds[k] = ("time", v, {"units": "m" if k != "S3" else "m/s^2", "long_name": k})
        return ds


# -- LN-93 vertical loop (gains and the Delta_0 rule: navsofe.ln93_vertical) -------------------


def ln93_gains(vz: np.ndarray, delta0: np.ndarray) -> tuple[np.ndarray, ...]:
    """k1..k4 of seed eqs 3.15-3.19 from v_z [m/s] and Delta_0 [ft/s] (:func:`navsofe.ln93_vertical.loop_gains`)."""
    return loop_gains(np.abs(vz) / earth.FOOT, delta0)


def ln93_delta0(times: np.ndarray, vz: np.ndarray, start: float, t_next: float,
                period: float = 1.0) -> tuple[np.ndarray, float, float]:
    """Delta_0 [ft/s] of seed eq 3.14 along ``times``, updated every ``period`` seconds.

    Delta_0 starts at 30 ft/s; at each update it steps +8 ft/s if Delta_0 <= Delta = |v_z|,
    -8 ft/s if Delta_0 > Delta and Delta_0 > 38, else resets to 30
    (:func:`navsofe.ln93_vertical.next_delta0`). ``t_next`` is the time of the next update. Returns the values along ``times`` and the state (Delta_0, next update
    time) after the last time.
    """
    n = len(times)
    out = np.empty(n)
    d0 = start
    i = 0
    while True:
        j = int(np.searchsorted(times, t_next - 1e-9, side="left"))
        if j >= n:
            out[i:] = d0
            break
        out[i:j] = d0
        d0 = next_delta0(d0, abs(vz[j]) / earth.FOOT)
        i = j
        t_next += period
    return out, d0, t_next


def _affine_step_maps(A0, A1, b, h):
    """Trapezoid step maps z_{k+1} = Phi_k z_k + u_k of z' = A(t) z + b_k (b_k per step)."""
    n, m, _ = A0.shape
    eye = np.eye(m)
    x = 0.5 * h * A1
    rhs = eye + 0.5 * h * A0
    if np.max(np.abs(x)) * m < 0.1:
        # (I - X)^-1 by its Neumann series, to rounding (faster than batched solves)
        inv = eye + x
        term = x
        for _ in range(40):
            term = term @ x
            inv = inv + term
            if np.max(np.abs(term)) < 1e-18:
                break
    else:
        inv = np.linalg.inv(eye - x)
    phi = inv @ rhs
    u = np.einsum("nij,nj->ni", inv, h * b)
    return phi, u


def _compose_affine(first, second):
    p1, u1 = first
    p2, u2 = second
    return p2 @ p1, np.einsum("nij,nj->ni", p2, u1) + u2


def _prefix_affine(phi, u):
    out_p, out_u = phi, u
    d = 1
    n = len(phi)
    while d < n:
        p_new, u_new = _compose_affine((out_p[:-d], out_u[:-d]), (out_p[d:], out_u[d:]))
        out_p = np.concatenate([out_p[:d], p_new])
        out_u = np.concatenate([out_u[:d], u_new])
        d *= 2
    return out_p, out_u


# -- the mechanisation ------------------------------------------------------------------------


def strapdown(dtheta: np.ndarray, dv: np.ndarray, dt: float, lat0: float, lon0: float,
              alt0: float, wander0: float, vel_t0: np.ndarray, roll0: float, pitch0: float,
              yaw0: float, vertical: str = "free", alt_ref: np.ndarray | None = None,
              vel_up_ref: np.ndarray | None = None, errors: ImuErrors | None = None,
              baro_lag: float = 1.0, t0: float = 0.0, window: int = 2000, tol_vel: float = 1e-10,
              tol_pos: float = 1e-8, max_iter: int = 40) -> StrapdownResult:
    """Run the mechanisation (module docstring) over N increments of length dt.

    Parameters: increments dtheta, dv (N, 3) [rad, m/s]; initial latitude, longitude, wander
    angle [rad], altitude [m], true-frame velocity (3,) [m/s] and Euler angles of seed eq 2.10
    [rad]. ``alt_ref`` (N+1,) [m] at the interval boundaries is required for the
    ``"reference"`` and ``"baro"`` vertical modes (``vel_up_ref`` optional for
    ``"reference"``: by default the centred difference of alt_ref). ``errors`` are injected
    into the increments first. Each window iterates until the velocity changes by less than
    ``tol_vel`` [m/s] and the position by less than ``tol_pos`` [m].
    """
    dtheta = np.asarray(dtheta, dtype=float)
    dv = np.asarray(dv, dtype=float)
    n = len(dtheta)
    if dv.shape != (n, 3) or dtheta.shape != (n, 3):
        raise ValueError("dtheta and dv must both have shape (N, 3)")
    if errors is not None:
        dtheta, dv = errors.apply(dtheta, dv, dt)
    if vertical not in ("free", "reference", "baro"):
        raise ValueError(f"vertical must be 'free', 'reference' or 'baro', got {vertical!r}")
    if vertical != "free":
        if alt_ref is None or len(alt_ref) != n + 1:
            raise ValueError(f"vertical={vertical!r} needs alt_ref of length N+1 = {n + 1}")
        alt_ref = np.asarray(alt_ref, dtype=float)
    if vertical == "reference":
        if vel_up_ref is None:
            vel_up_ref = np.gradient(alt_ref, dt)
        vel_up_ref = np.asarray(vel_up_ref, dtype=float)

    c_tb0 = frames.dcm_body_from_true(roll0, pitch0, yaw0)
    quat0 = quat_from_dcm(c_tb0.T)
    if _compiled() and vertical != "baro":
        from navsofe.trajectory._strapdown_kernels import run_mechanise

        lat, lon, alt, alpha, vel, quat, steps, failed = run_mechanise(
            dtheta, dv, dt, lat0, lon0, alt0, wander0, vel_t0, quat0, 0 if vertical == "free" else 1,
            alt_ref, vel_up_ref, tol_vel, tol_pos, max_iter)
        if failed:
            raise RuntimeError(f"strapdown iteration did not converge at step {failed - 1}")
        iters = [int(steps[k:k + window].max()) for k in range(0, n, window)]
        return StrapdownResult(t0 + dt * np.arange(n + 1), lat, lon, alt, alpha, vel, quat, {}, iters)
    return _strapdown_waveform(dtheta, dv, dt, lat0, lon0, alt0, wander0, vel_t0, quat0, vertical, alt_ref,
                               vel_up_ref, baro_lag, t0, window, tol_vel, tol_pos, max_iter)


def _compiled() -> bool:
    """Whether the compiled mechanisation is available (numba, not NAVSOFE_NO_NUMBA)."""
    from navsofe._numba import HAVE_NUMBA

    return HAVE_NUMBA


def _strapdown_waveform(dtheta, dv, dt, lat0, lon0, alt0, wander0, vel_t0, quat0, vertical, alt_ref, vel_up_ref,
                        baro_lag, t0, window, tol_vel, tol_pos, max_iter) -> StrapdownResult:
    """The NumPy implementation: every step of a window at once, by waveform iteration (module docstring)."""
    n = len(dtheta)
    # body-frame increments (vectorised over all steps)
    prev_th = np.concatenate([dtheta[:1], dtheta[:-1]])
    prev_dv = np.concatenate([dv[:1], dv[:-1]])
    phi = dtheta + np.cross(prev_th, dtheta) / 12.0
    bq = quat_from_rotvec(phi)
    dv_b = dv + 0.5 * np.cross(dtheta, dv) + (np.cross(prev_th, dv) + np.cross(prev_dv, dtheta)) / 12.0

    time = t0 + dt * np.arange(n + 1)
    lat = np.empty(n + 1)
    lon = np.empty(n + 1)
    alt = np.empty(n + 1)
    alpha = np.empty(n + 1)
    vel = np.empty((n + 1, 3))
    quat = np.empty((n + 1, 4))
    lat[0], lon[0], alt[0], alpha[0] = lat0, lon0, alt0, wander0
    vel[0] = vel_t0
    quat[0] = quat0
    extra = {}
    if vertical == "baro":
        # z = [h, v_U, h_L, S3, S4, h_B]
        loop = np.array([alt0, vel_t0[2], alt0, 0.0, 0.0, alt_ref[0]])
        loop_hist = np.empty((n + 1, 6))
        loop_hist[0] = loop
        d0_state, d0_next = DELTA0_INITIAL_FPS, t0
    iters = []
    for k0 in range(0, n, window):
        k1 = min(n, k0 + window)
        m = k1 - k0
        sl = slice(k0, k1)
        qb_cum = _prefix(bq[sl], qmul)  # b_0 ... b_k
        qbody = np.concatenate([[np.array([1.0, 0.0, 0.0, 0.0])], qb_cum[:-1]])  # Q_k, k=0..m-1
        # guesses at the m+1 points of the window
        g_lat = np.full(m + 1, lat[k0])
        g_alt = np.full(m + 1, alt[k0])
        g_alpha = np.full(m + 1, alpha[k0])
        g_vel = np.tile(vel[k0], (m + 1, 1))
        if vertical == "reference":
            g_alt = alt_ref[k0:k1 + 1].copy()
            g_vel[:, 2] = vel_up_ref[k0:k1 + 1]
        for it in range(max_iter):
            w_it, w_ie, lat_dot, lon_dot, alpha_dot, vu = _nav_rates(g_lat, g_alt, g_alpha, g_vel)
            zeta = 0.5 * (w_it[:-1] + w_it[1:]) * dt
            pq = _prefix(quat_from_rotvec(zeta), qmul)  # p_0 ... p_k
            pnav = np.concatenate([[np.array([1.0, 0.0, 0.0, 0.0])], pq[:-1]])
            q = qmul(qconj(pnav), qmul(np.broadcast_to(quat[k0], (m, 4)), qbody))
            c = dcm_from_quat(q)  # C_b^t at the start of each step
            cdv = np.einsum("nij,nj->ni", c, dv[sl])
            dv_sf = np.einsum("nij,nj->ni", c, dv_b[sl]) - 0.5 * np.cross(zeta, cdv)
            grav = earth.normal_gravity(g_lat, g_alt)
            w_et = w_it - w_ie
            acc = -np.cross(2.0 * w_ie + w_et, g_vel)
            acc[:, 2] -= grav
            dv_gc = 0.5 * (acc[:-1] + acc[1:]) * dt
            step = dv_sf + dv_gc
            n_vel = np.concatenate([vel[k0][None, :], vel[k0] + np.cumsum(step, axis=0)])
            if vertical == "reference":
                n_vel[:, 2] = vel_up_ref[k0:k1 + 1]
            # position rates with the new velocity (trapezoid)
            _, _, lat_dot, lon_dot, alpha_dot, vu = _nav_rates(g_lat, g_alt, g_alpha, n_vel)
            n_lat = lat[k0] + np.concatenate([[0.0], np.cumsum(0.5 * (lat_dot[:-1] + lat_dot[1:]) * dt)])
            n_lon = lon[k0] + np.concatenate([[0.0], np.cumsum(0.5 * (lon_dot[:-1] + lon_dot[1:]) * dt)])
            n_alpha = alpha[k0] + np.concatenate(
                [[0.0], np.cumsum(0.5 * (alpha_dot[:-1] + alpha_dot[1:]) * dt)])
            if vertical == "free":
                n_alt = alt[k0] + np.concatenate([[0.0], np.cumsum(0.5 * (vu[:-1] + vu[1:]) * dt)])
            elif vertical == "reference":
                n_alt = alt_ref[k0:k1 + 1].copy()
            else:
                d0_vals, d0_end, d0_next_end = ln93_delta0(time[k0:k1 + 1], g_vel[:, 2], d0_state,
                                                           d0_next)
                a_up = step[:, 2] / dt  # mean vertical acceleration over each step
                z, _ = _baro_window(loop, g_vel[:, 2], d0_vals, a_up, alt_ref[k0:k1 + 1],
                                    baro_lag, dt)
                n_alt = z[:, 0]
                n_vel[:, 2] = z[:, 1]
            change = max(np.max(np.abs(n_vel - g_vel)) / tol_vel,
                         np.max(np.abs(n_lat - g_lat)) * earth.A / tol_pos,
                         np.max(np.abs(n_alt - g_alt)) / tol_pos,
                         np.max(np.abs(n_alpha - g_alpha)) * earth.A / tol_pos)
            g_lat, g_alt, g_alpha, g_vel = n_lat, n_alt, n_alpha, n_vel
            if change < 1.0:
                iters.append(it + 1)
                break
        else:
            raise RuntimeError(f"strapdown iteration did not converge in window at step {k0} "
                               f"(change {change:.3g})")
        q_end = qmul(qconj(pq[-1]), qmul(quat[k0], qb_cum[-1]))
        quat[k0 + 1:k1 + 1] = np.concatenate([q[1:], q_end[None]])
        quat[k0 + 1:k1 + 1] /= np.linalg.norm(quat[k0 + 1:k1 + 1], axis=1, keepdims=True)
        lat[k0 + 1:k1 + 1] = g_lat[1:]
        lon[k0 + 1:k1 + 1] = n_lon[1:]
        alt[k0 + 1:k1 + 1] = g_alt[1:]
        alpha[k0 + 1:k1 + 1] = g_alpha[1:]
        vel[k0 + 1:k1 + 1] = g_vel[1:]
        if vertical == "baro":
            loop_hist[k0 + 1:k1 + 1] = z[1:]
            loop = z[-1]
            d0_state, d0_next = d0_end, d0_next_end
    if vertical == "baro":
        extra = {"alt_lagged": loop_hist[:, 2], "S3": loop_hist[:, 3], "S4": loop_hist[:, 4],
                 "alt_baro": loop_hist[:, 5]}
    return StrapdownResult(time, lat, lon, alt, alpha, vel, quat, extra, iters)


def _baro_window(z0, vz_guess, delta0, a_up, h_ref, baro_lag, dt):
    """Propagate the LN-93 loop state z = [h, v_U, h_L, S3, S4, h_B] over a window.

    a_up (m,) is the mean vertical acceleration of each step without the loop terms; the
    gains use the current guess of v_U at the points (m+1,).
    """
    k1, k2, k3, k4 = ln93_gains(vz_guess, delta0)
    m1 = len(vz_guess)
    A = np.zeros((m1, 6, 6))
    tau_l = 1.0
    cb = 1.0 / baro_lag if baro_lag > 0 else 0.0
    # e = hL - hB - S4
    A[:, 0, 1] = 1.0
    A[:, 0, 2] = -k1
    A[:, 0, 5] = k1
    A[:, 0, 4] = k1 - 1.0
    A[:, 1, 2] = -k2
    A[:, 1, 5] = k2
    A[:, 1, 4] = k2
    A[:, 1, 3] = -1.0
    A[:, 2, 0] = 1.0 / tau_l
    A[:, 2, 2] = -1.0 / tau_l
    A[:, 3, 2] = k3
    A[:, 3, 5] = -k3
    A[:, 3, 4] = -k3
    # S4' = k4 (h - hL)/tau_l - k4 hB' - (1 - k4) S4, hB' = cb (h_ref - hB)
    A[:, 4, 0] = k4 / tau_l
    A[:, 4, 2] = -k4 / tau_l
    A[:, 4, 4] = -(1.0 - k4)
    A[:, 4, 5] = k4 * cb
    A[:, 5, 5] = -cb
    b_pt = np.zeros((m1, 6))
    b_pt[:, 4] = -k4 * cb * h_ref
    b_pt[:, 5] = cb * h_ref
    if baro_lag <= 0:
        # h_B = h_ref exactly: treat as an algebraic input; hB' from differences
        hb_dot = np.gradient(h_ref, dt)
        b_pt[:, 4] = -k4 * hb_dot
        A[:, 5, :] = 0.0
        b_pt[:, 5] = hb_dot
    b = 0.5 * (b_pt[:-1] + b_pt[1:])
    b[:, 1] += a_up
    phi, u = _affine_step_maps(A[:-1], A[1:], b, dt)
    cp, cu = _prefix_affine(phi, u)
    z = np.concatenate([z0[None, :], np.einsum("nij,j->ni", cp, z0) + cu])
    return z, None


def mechanize_trajectory(ds: xr.Dataset, vertical: str = "reference",
                         errors: ImuErrors | None = None, alt_ref: np.ndarray | None = None,
                         **kwargs) -> StrapdownResult:
    """Run :func:`strapdown` on a generated trajectory's increments from its initial state.

    For the ``"reference"`` and ``"baro"`` modes the reference altitude defaults to the
    trajectory's true altitude at the IMU interval boundaries: taken directly when the
    trajectory rate equals the IMU rate, otherwise by cubic Hermite interpolation of ``alt``
    with its derivative ``vel_up`` (vertical velocity likewise from ``vel_up``).

    Parameters
    ----------
    ds : xarray.Dataset
        A trajectory with increments (:func:`navsofe.trajectory.generate_profile`).
    vertical : {"reference", "baro", "free"}
        The vertical channel: reference altitude, the LN-93 baro loop (seed eqs 3.12-3.14), or
        free (unstable).
    errors : ImuErrors, optional
        Sensor errors added to the increments.
    alt_ref : numpy.ndarray, optional
        Reference altitude [m] at the IMU interval boundaries.
    **kwargs
        Passed to :func:`strapdown`.

    Returns
    -------
    StrapdownResult
        The navigation solution at the IMU rate (SI).
    """
    from scipy.interpolate import CubicHermiteSpline

    t_imu = ds["time_imu"].values
    dt = float(t_imu[1] - t_imu[0]) if len(t_imu) > 1 else 1.0 / float(ds.attrs["imu_rate_hz"])
    bounds = np.concatenate([[t_imu[0] - dt], t_imu])
    d0 = ds.isel(time=0)
    vel_up_ref = kwargs.pop("vel_up_ref", None)
    if vertical != "free" and alt_ref is None:
        t = ds["time"].values
        if len(t) == len(bounds) and np.allclose(t, bounds, atol=1e-9):
            alt_ref = ds["alt"].values
            vel_up_ref = ds["vel_up"].values if vel_up_ref is None else vel_up_ref
        else:
            spline = CubicHermiteSpline(t, ds["alt"].values, ds["vel_up"].values)
            alt_ref = spline(bounds)
            if vel_up_ref is None:
                vel_up_ref = CubicHermiteSpline(
                    t, ds["vel_up"].values, np.gradient(ds["vel_up"].values, t))(bounds)
    return strapdown(
        ds["dtheta"].values, ds["dv"].values, dt, float(d0["lat"]), float(d0["lon"]),
        float(d0["alt"]), float(d0["wander_angle"]), d0["vel_t"].values, float(d0["roll"]),
        float(d0["pitch"]), float(d0["yaw"]), vertical=vertical, alt_ref=alt_ref,
        vel_up_ref=vel_up_ref if vertical == "reference" else None, errors=errors,
        t0=float(bounds[0]), **kwargs)
