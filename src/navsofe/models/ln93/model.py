"""Dynamics F(t), noise Qc(t), P0 and post-processing of the LN-93 93-state truth model.

Units: SI states (m, m/s, rad, ...); derived outputs in the seed's ft, ft/s and arcsec.
F has the block form of seed eq 3.2 (F11, F12, F13, F14, F15, F16 in the first 13 rows,
F22 and F55 on the diagonal); its entries are those of Appendix C with the OCR resolutions
and Appendix F errata listed in docs/ln93-model.md. The time-varying terms are those of
§3.1.2 (eqs 3.3-3.19): they are computed once, vectorised over the trajectory's time grid,
and :meth:`LN93Dynamics.matrices` interpolates them linearly and fills the fixed sparsity
pattern.

Conventions: C = C_b^t (the seed's C_s^t, sensor = body axes), A^b the body specific force
(A_z' of eq 3.10 with gravity removed), A^t = C A^b, ω = ω_ib^b, V = V^t (true frame).
Gyro errors enter as dφ/dt = +C ε (the measured rate is ω - ε) and accelerometer errors as
dδV/dt = +C ∇ (the measured specific force is A + ∇), the signs of the seed's F12-F16.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from navsofe import frames
from navsofe.estimation.system import Dynamics, MatrixEntries, StateSpace
from navsofe.ln93_vertical import DELTA0_INITIAL_FPS, loop_gains, next_delta0

from . import linearize
from . import parameters as par
from .states import N_STATES, budget_groups, state_space

# Column layout of the per-time term table.
_C = slice(0, 9)  # C_b^t row-major
_W = slice(9, 12)  # ω_ib^b
_AB = slice(12, 15)  # A^b
_AZP = 15  # A_z'
_AT = slice(16, 19)  # A^t
_V = slice(19, 22)  # V^t
_OM = slice(22, 25)  # Ω^t
_RHO = slice(25, 27)  # ρ_x, ρ_y (ρ_z = 0, wander azimuth)
_CRX, _CRY = 27, 28
_K = slice(29, 33)  # k1..k4
_BDG = 33  # β_δg
_LAT, _ALPHA = 34, 35
_NTERMS = 36

# Gyro-driven columns (rows 4-6): 0-based column index and the gyro axis (C column) it uses.
_GYRO_COLS = np.array(
    [13, 14, 15, 23, 24, 25] + list(range(29, 47)) + [72, 73, 74] + list(range(75, 93))
)
_GYRO_AXIS = np.array(
    [0, 1, 2, 0, 1, 2]  # b_c, b_t
    + [0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2]  # b, S_g, χ1-3, ν1-3, D, SQb
    + [0, 1, 2]  # b_q
    + [0] * 6 + [1] * 6 + [2] * 6  # compliance
)
# The trend columns (b_t, nabla_t, Table C.2: C_ij t), the only t-dependence of F.
_TREND_GYRO = np.array([23, 24, 25])
_TREND_ACCEL = np.array([26, 27, 28])
# Accelerometer-driven columns (rows 7-9).
_ACC_COLS = np.array([16, 17, 18, 26, 27, 28] + list(range(47, 69)) + [69, 70, 71])
_ACC_AXIS = np.array(
    [0, 1, 2, 0, 1, 2]  # ∇_c, ∇_t
    + [0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2]  # ∇_b, S_A, SQA, f_xx..f_zz
    + [0, 0, 1, 1, 2, 2]  # f_xy, f_xz, f_yx, f_yz, f_zx, f_zy
    + [0, 1, 2, 2]  # μ1, μ2, μ3, σ3
    + [0, 1, 2]  # ∇_q
)


def gyro_terms(w: np.ndarray, a: np.ndarray, t: float) -> np.ndarray:
    """Multipliers of the gyro-error columns (F12, F13, F15, F16 rows 4-6 divided by C).

    ``w`` = ω_ib^b, ``a`` = A^b (with gravity), ``t`` time [s] for the trends.
    """
    wx, wy, wz = w
    ax, ay, az = a
    return _stack([
        1.0, 1.0, 1.0, t, t, t,  # b_c (Table C.2), b_t (C.2: C_ij t)
        1.0, 1.0, 1.0,  # b (C.3)
        wx, wy, wz,  # S_g
        wz, -wz, wy,  # χ1, χ2, χ3
        -wy, wx, -wx,  # ν1, ν2, ν3
        wx * wx, wy * wy, wz * wz,  # D
        0.5 * abs(wx), 0.5 * abs(wy), 0.5 * abs(wz),  # SQb
        1.0, 1.0, 1.0,  # b_q (C.5)
        ay * wx, ay * wy, ay * wz, az * wy, az * wx, az * wz,  # X gyro compliance (C.6)
        ax * wx, ax * wz, ax * wy, az * wx, az * wz, az * wy,  # Y gyro
        ax * wy, ax * wz, ax * wx, ay * wx, ay * wy, ay * wz,  # Z gyro
    ])


def accel_terms(a: np.ndarray, azp: float, t: float) -> np.ndarray:
    """Multipliers of the accelerometer-error columns (F12, F14, F15 rows 7-9 divided by C)."""
    ax, ay, az = a
    return _stack([
        1.0, 1.0, 1.0, t, t, t,  # ∇_c, ∇_t (C.2)
        1.0, 1.0, 1.0,  # ∇_b (C.4)
        ax, ay, azp,  # S_A (z on A_z', erratum p. 24)
        abs(ax), abs(ay), abs(azp),  # SQA
        ax * ax, ay * ay, azp * azp,  # f_xx, f_yy, f_zz
        ax * ay, ax * az, ay * ax, ay * az, az * ax, az * ay,  # f_xy..f_zy
        ay, -ax, ay, ax,  # μ1, μ2, μ3, σ3
        1.0, 1.0, 1.0,  # ∇_q (C.5)
    ])


def _stack(values: list) -> np.ndarray:
    """np.array(values) for scalars, or the values broadcast to one shape and stacked on a
    new first axis (terms given at many times)."""
    shapes = [x.shape for x in values if isinstance(x, np.ndarray) and x.ndim]
    if not shapes:
        return np.array(values)
    shape = np.broadcast_shapes(*shapes)
    return np.stack([np.broadcast_to(x, shape) for x in values])


# ----- time-varying terms of §3.1.2 --------------------------------------------------------
def inverse_radii(c_tl: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """C_RX, C_RY [1/m] of seed eqs 3.5-3.6 (with the Appendix F p. 9 erratum), h [m]."""
    a, f = par.A, par.FLATTENING
    c21, c22, c23 = c_tl[..., 1, 0], c_tl[..., 1, 1], c_tl[..., 1, 2]
    crx = (1.0 - h / a - f * (c23**2 - 2.0 * c21**2)) / a
    cry = (1.0 - h / a - f * (c23**2 - 2.0 * c22**2)) / a
    return crx, cry


def seed_gravity(h: np.ndarray, c23: np.ndarray) -> np.ndarray:
    """G [m/s^2] of seed eqs 3.11-3.12, h [m]."""
    return par.G0 * (1.0 - par.GRAVITY_K_H * h / par.A + par.GRAVITY_K_L * c23**2)


def vertical_gains(t: np.ndarray, vz: np.ndarray, cycle: float = 1.0) -> np.ndarray:
    """k1..k4 (T, 4) of seed eqs 3.13-3.19 with the Δ0 algorithm run every ``cycle`` s.

    Δ = |V_z| (``vz`` in m/s); Δ0 starts at 30 ft/s and moves by 8 ft/s per cycle (eq 3.14).
    The rule and the gains are those of :mod:`navsofe.ln93_vertical` (shared with the strapdown).
    """
    t = np.asarray(t, dtype=float)
    delta = np.abs(np.asarray(vz, dtype=float)) / par.FT  # ft/s, the algorithm's unit
    if len(t) > 1:
        tc = np.arange(t[0], t[-1] + 0.5 * cycle, cycle)
        dc = np.interp(tc, t, delta)
    else:
        tc, dc = t, delta
    d0 = np.empty_like(dc)
    cur = DELTA0_INITIAL_FPS
    for i, d in enumerate(dc):
        cur = next_delta0(cur, d)
        d0[i] = cur
    k = np.stack(loop_gains(dc, d0), axis=-1)
    if len(t) > 1:
        return np.stack([np.interp(t, tc, k[:, j]) for j in range(4)], axis=-1)
    return k


def _var(ds: xr.Dataset, name: str, n: int, vector: bool = False) -> np.ndarray | None:
    if name not in ds:
        return None
    v = ds[name]
    arr = np.asarray(v.transpose(*(d for d in ("time", "axis") if d in v.dims)).values, dtype=float)
    if "time" not in v.dims:
        arr = np.broadcast_to(arr, (n,) + arr.shape).copy()
    if vector and arr.shape != (n, 3):
        raise ValueError(f"trajectory variable {name!r} must have dims (time, axis=3), got {arr.shape}")
    return arr


def trajectory_terms(ds: xr.Dataset, vertical_cycle: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The trajectory terms of seed §3.1.2 from a trajectory Dataset (SI in and out).

    Uses ``omega_ib_b`` and ``f_b``/``f_t`` when present (exact); otherwise eqs 3.7-3.9
    from the Euler angle rates. ``gravity`` (the trajectory's own) removes gravity in
    eq 3.10, so that A_z' is exactly zero on a static trajectory; eq 3.11 otherwise.

    Parameters
    ----------
    ds : xarray.Dataset
        A trajectory.
    vertical_cycle : float
        Period of the vertical-channel Delta_0 algorithm [s] (eq 3.14).

    Returns
    -------
    tuple of numpy.ndarray
        (time [s] (T,), terms (T, 36)).
    """
    time = ds["time"].values
    if np.issubdtype(time.dtype, np.timedelta64):
        time = time / np.timedelta64(1, "s")
    t = np.atleast_1d(np.asarray(time, dtype=float))
    n = len(t)
    lat = _var(ds, "lat", n)
    lon = _var(ds, "lon", n)
    if lat is None or lon is None:
        raise ValueError("trajectory needs 'lat' and 'lon' [rad]")
    alt = _var(ds, "alt", n)
    h = np.zeros(n) if alt is None else alt
    alpha = _var(ds, "wander_angle", n)
    alpha = np.zeros(n) if alpha is None else alpha
    c_tl = frames.dcm_litton_from_true(lat, lon, alpha)
    c_nt = np.swapaxes(frames.dcm_nav_from_true(alpha), -1, -2)
    v = _var(ds, "vel_t", n, vector=True)
    if v is None:
        ve, vn, vu = (_var(ds, k, n) for k in ("vel_east", "vel_north", "vel_up"))
        if ve is None or vn is None:
            v = np.zeros((n, 3))
        else:
            enu = np.stack([ve, vn, np.zeros(n) if vu is None else vu], axis=-1)
            v = np.einsum("tij,tj->ti", c_nt, enu)
    roll, pitch, yaw = (_var(ds, k, n) for k in ("roll", "pitch", "yaw"))
    roll = np.zeros(n) if roll is None else roll
    pitch = np.zeros(n) if pitch is None else pitch
    yaw = np.zeros(n) if yaw is None else yaw
    c_tb = frames.dcm_body_from_true(roll, pitch, yaw)
    c_bt = np.swapaxes(c_tb, -1, -2)
    omega_t = par.OMEGA * c_tl[:, 1, :]  # eq 3.3
    crx, cry = inverse_radii(c_tl, h)  # eqs 3.5-3.6
    rho = np.stack([-v[:, 1] * cry, v[:, 0] * crx], axis=-1)
    w_it = omega_t + np.concatenate([rho, np.zeros((n, 1))], axis=-1)  # eq 3.4
    w = _var(ds, "omega_ib_b", n, vector=True)
    if w is None:  # eqs 3.7-3.8
        rates = [_var(ds, k, n) for k in ("roll_rate", "pitch_rate", "yaw_rate")]
        rates = np.stack([np.zeros(n) if r is None else r for r in rates], axis=-1)
        w = np.einsum("tij,tj->ti", c_tb, w_it + np.einsum("tij,tj->ti", c_bt, rates))
    g_traj = _var(ds, "gravity", n)
    g = seed_gravity(h, c_tl[:, 1, 2]) if g_traj is None else g_traj
    a_b = _var(ds, "f_b", n, vector=True)
    a_t = _var(ds, "f_t", n, vector=True)
    if a_b is not None:
        a_t = np.einsum("tij,tj->ti", c_bt, a_b) if a_t is None else a_t
    elif a_t is not None:
        a_b = np.einsum("tij,tj->ti", c_tb, a_t)
    else:  # no specific force given: unaccelerated, f^t = (0, 0, G)
        a_t = np.stack([np.zeros(n), np.zeros(n), g], axis=-1)
        a_b = np.einsum("tij,tj->ti", c_tb, a_t)
    azp = c_bt[:, 0, 2] * a_t[:, 0] + c_bt[:, 1, 2] * a_t[:, 1] + c_bt[:, 2, 2] * (a_t[:, 2] - g)
    k = vertical_gains(t, v[:, 2], vertical_cycle)
    speed = np.sqrt(np.sum(v * v, axis=-1))
    terms = np.empty((n, _NTERMS))
    terms[:, _C] = c_bt.reshape(n, 9)
    terms[:, _W] = w
    terms[:, _AB] = a_b
    terms[:, _AZP] = azp
    terms[:, _AT] = a_t
    terms[:, _V] = v
    terms[:, _OM] = omega_t
    terms[:, _RHO] = rho
    terms[:, _CRX] = crx
    terms[:, _CRY] = cry
    terms[:, _K] = k
    terms[:, _BDG] = speed / par.DG_CORRELATION_DISTANCE
    terms[:, _LAT] = lat
    terms[:, _ALPHA] = alpha
    return t, terms


# ----- the model ----------------------------------------------------------------------------
class LN93Dynamics(Dynamics):
    """The 93-state LN-93 error model along a trajectory (seed ch. III, Appendices A-D).

    ``p0``: Appendix B column, ``"static"`` or ``"fighter"``. ``vertical_cycle``: period [s]
    of the Δ0 algorithm (eq 3.14). F is time-varying even on a static trajectory because of
    the trend columns C_ij t of F12; ``static`` tells whether everything else is constant.
    """

    time_invariant = False

    #: Second-order attitude terms in :meth:`trajectory_sensitivity` (the specific force
    #: resolved by the erroneous attitude, :func:`.linearize.attitude_sensitivity`); option
    #: ``attitude_terms`` (for a nonlinear truth, ``[truth] dynamics = "nonlinear"``). Off:
    #: MSOFE's EKF, whose specific force is the true trajectory's.
    attitude_terms: bool = False

    def __init__(
        self,
        trajectory: xr.Dataset,
        p0: str = "static",
        vertical_cycle: float = 1.0,
        prefix: str = "ins",
    ) -> None:
        if p0 not in par.P0_SETS:
            raise ValueError(f"p0 must be one of {par.P0_SETS}, got {p0!r}")
        self.states: StateSpace = state_space(prefix)
        self.p0 = p0
        self.t, self.terms = trajectory_terms(trajectory, vertical_cycle)
        self.static = bool(
            np.all(self.terms[:, _V] == 0.0) and np.all(self.terms == self.terms[:1])
        )
        sig = par.initial_sigma(p0)
        self._P0 = np.diag(sig**2)
        q = np.zeros(N_STATES)
        q[3:6] = par.SIGMA_ETA_B**2  # Table D.1
        q[6:9] = par.SIGMA_ETA_A**2
        q[13:16] = 2.0 * par.BETA_B_C * par.SIGMA_B_C**2  # Table D.2
        q[16:19] = 2.0 * par.BETA_NABLA_C * par.SIGMA_NABLA_C**2
        q[22] = 2.0 * par.BETA_H_C * par.SIGMA_H_C**2
        self._q = q
        self._cache_t: float | None = None
        self._cache: tuple[np.ndarray, np.ndarray] | None = None
        self._base: tuple | None = None  # (terms bytes, F at t = 0, Qc, C) for those terms

    # -- interpolation of the term table --
    def terms_at(self, t: float) -> np.ndarray:
        """The 36 §3.1.2 terms at time t (linear interpolation, held outside the grid)."""
        if len(self.t) == 1 or t <= self.t[0]:
            return self.terms[0]
        if t >= self.t[-1]:
            return self.terms[-1]
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        w = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
        if w == 0.0:
            return self.terms[i]
        return (1.0 - w) * self.terms[i] + w * self.terms[i + 1]

    def coupled_states(self) -> list[int]:
        """δx1 rows always have off-diagonal entries somewhere along a trajectory."""
        return list(range(13))

    def matrices(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        t = float(t)
        if self._cache_t == t and self._cache is not None:
            return self._cache
        v = self.terms_at(t)
        key = v.tobytes()
        if self._base is None or self._base[0] != key:
            # everything but the trend columns C_ij t depends on the terms only
            q = self._q.copy()
            q[19:22] = 2.0 * v[_BDG] * par.SIGMA_DG**2  # Table D.2 (20,20)-(22,22)
            Qc = np.diag(q)
            Qc.setflags(write=False)
            self._base = (key, _fill_f(v, 0.0), Qc, v[_C].reshape(3, 3).copy())
        _, F0, Qc, C = self._base
        F = F0.copy()
        F[3:6, _TREND_GYRO] = C * t  # b_t (Table C.2): C[:, axis] t, axes x, y, z
        F[6:9, _TREND_ACCEL] = C * t  # nabla_t
        self._cache_t, self._cache = t, (F, Qc)
        return F, Qc

    def terms_many(self, times: np.ndarray) -> np.ndarray:
        """:meth:`terms_at` at each of the times (k,): (k, 36), the same values."""
        times = np.asarray(times, dtype=float)
        if len(self.t) == 1:
            return np.repeat(self.terms[:1], len(times), axis=0)
        i = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, len(self.t) - 2)
        w = ((times - self.t[i]) / (self.t[i + 1] - self.t[i]))[:, None]
        out = (1.0 - w) * self.terms[i] + w * self.terms[i + 1]
        exact = (w[:, 0] == 0.0) | (times <= self.t[0])
        out[exact] = self.terms[i[exact]]
        out[times <= self.t[0]] = self.terms[0]
        out[times >= self.t[-1]] = self.terms[-1]
        return out

    #: :meth:`entries_at` reads only the term table (no cache :meth:`matrices` writes), so the
    #: engine may call it in a background thread (``Dynamics.pure_entries``)
    pure_entries = True

    def entries_at(self, times: np.ndarray) -> MatrixEntries:
        """F and Qc at many times (vectorised :meth:`matrices`, the same values)."""
        times = np.asarray(times, dtype=float)
        v = self.terms_many(times)
        F = _fill_f(v.T, times, rows=_NAV_ROWS)  # (13, 93, k): the rows with off-diagonal entries
        rows, cols = np.nonzero(np.any(F != 0, axis=2))
        diag = _diagonal(v.T)  # (16, k): the other rows' diagonal, in row order after them
        keep = np.any(diag != 0, axis=1)
        vals = np.concatenate([F[rows, cols].T, diag[keep].T], axis=1)
        rows, cols = np.concatenate([rows, _DIAG[keep]]), np.concatenate([cols, _DIAG[keep]])
        q = np.repeat(self._q[None, :], len(times), axis=0)
        q[:, 19:22] = 2.0 * v[:, _BDG, None] * par.SIGMA_DG**2
        qi = np.flatnonzero(np.any(q != 0, axis=0))
        return MatrixEntries(times, rows, cols, vals, qi, qi, q[:, qi])

    def initial_covariance(self) -> np.ndarray:
        return self._P0.copy()

    def trajectory_sensitivity(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """dF/de of the navigation block at the reference trajectory (:mod:`.linearize`,
        seed §4.4.1): the position-angle, velocity and altitude errors move the trajectory."""
        v = self.terms_at(float(t))
        key = (v.tobytes(), self.attitude_terms)
        hit = getattr(self, "_sens", None)
        if hit is None or hit[0] != key:
            G = linearize.f_sensitivity(v)
            idx = linearize.TRAJECTORY_STATES
            if self.attitude_terms:
                G = np.concatenate([G, linearize.attitude_sensitivity(v)])
                idx = np.concatenate([idx, linearize.ATTITUDE_STATES])
            G.setflags(write=False)
            hit = self._sens = (key, (idx, G))
        return hit[1]

    @property
    def unmasked_sensitivity(self) -> tuple[int, ...]:
        """Directions whose G is used whole by the relinearisation (:mod:`navsofe.estimation.ekf`):
        the attitude terms' couplings lie where the reference F is zero (dV_x on dphi_x)."""
        return tuple(int(i) for i in linearize.ATTITUDE_STATES) if self.attitude_terms else ()

    def matrices_along(self, t: float, errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """F (B, 93, 93) on the filter trajectories true + e (eqs 4.7-4.18 to first order in e),
        Qc unchanged (the specific force, attitude, k1-k4 and beta_dg stay the true ones)."""
        F0, Qc = self.matrices(t)
        v = self.terms_at(float(t))
        F = linearize.f_along(F0, v, errors)
        if self.attitude_terms:  # the second-order model's Jacobian is linear in dphi
            F += np.einsum("bk,kij->bij", np.atleast_2d(errors)[:, linearize.ATTITUDE_STATES],
                           linearize.attitude_sensitivity(v))
        return F, Qc

    def error_sources(self) -> tuple[list[str], list[str]]:
        """Error-budget groups of the 93 states (:data:`~navsofe.models.ln93.states.BUDGET_GROUPS`):
        navigation initial errors, gyro drifts, accelerometer biases, gyro and accelerometer
        scale factors and misalignments, gyro compliance, gravity, the vertical channel, baro;
        the white noise on the tilts and velocities (seed Table D.1) is ``gyro_noise`` and
        ``accel_noise``."""
        return budget_groups(self.states.prefix)

    def derived_outputs(self, t: float) -> list[tuple[str, str, np.ndarray]]:
        """Seed §3.2.1 (eqs 3.26-3.38) as rows: positions in ft, velocities in ft/s,
        tilts and azimuth in arcsec (navigation frame east, north, up).

        The units are the seed's (its tables and Litton's plots): states are SI, rows convert.
        lat_error = -r_e δθ_E (north position error), lon_error = r_e δθ_N (east position
        error), r_e = a (1 - f sin^2 L) (eq 3.28); tilt_* and azimuth_error are the east,
        north, up components of δφ (eq 3.35); heading_error = δφ_z - δθ_z + tan L δθ_N is
        the error of the computed true heading.
        """
        v = self.terms_at(float(t))
        lat, alpha = v[_LAT], v[_ALPHA]
        ca, sa = np.cos(alpha), np.sin(alpha)
        r_e = par.A * (1.0 - par.FLATTENING * np.sin(lat) ** 2) / par.FT  # ft per rad
        n = N_STATES

        def row(entries: dict[int, float]) -> np.ndarray:
            r = np.zeros(n)
            for i, c in entries.items():
                r[i] = c
            return r

        asec = 1.0 / par.ARCSEC
        tl = np.tan(lat)
        return [
            ("lat_error", "ft", row({0: -r_e * ca, 1: r_e * sa})),
            ("lon_error", "ft", row({0: r_e * sa, 1: r_e * ca})),
            ("alt_error", "ft", row({9: 1.0 / par.FT})),
            ("vel_east_error", "ft/s", row({6: ca / par.FT, 7: -sa / par.FT})),
            ("vel_north_error", "ft/s", row({6: sa / par.FT, 7: ca / par.FT})),
            ("vel_up_error", "ft/s", row({8: 1.0 / par.FT})),
            ("tilt_east", "arcsec", row({3: ca * asec, 4: -sa * asec})),
            ("tilt_north", "arcsec", row({3: sa * asec, 4: ca * asec})),
            ("azimuth_error", "arcsec", row({5: asec})),
            ("heading_error", "arcsec", row({5: asec, 2: -asec, 0: tl * sa * asec, 1: tl * ca * asec})),
        ]


#: the rows of F with entries off the diagonal (the navigation states, F11-F16)
_NAV_ROWS = 13
#: the other states whose rows of F hold a diagonal entry (F22, Table C.7; F55, Table C.8)
_DIAG = np.concatenate([np.arange(13, 23), np.arange(69, 75)])


def _diagonal(v: np.ndarray) -> np.ndarray:
    """F_ii of the states :data:`_DIAG` (16,) from one row of the term table, or (16, k) from
    ``v`` (36, k): the Markov drifts and biases, beta_dg (a term), the baro bias and the
    quantisation states."""
    bdg = v[_BDG]
    one = np.ones_like(bdg)
    return np.stack([-par.BETA_B_C * one] * 3 + [-par.BETA_NABLA_C * one] * 3 + [-bdg] * 3
                    + [-par.BETA_H_C * one] + [-par.BETA_NABLA_Q * one] * 3 + [-par.BETA_B_Q * one] * 3)


def _fill_f(v: np.ndarray, t: float, rows: int = N_STATES) -> np.ndarray:
    """F (93, 93) from one row of the term table (Appendix C, resolved; 0-based indices).

    Also for many times at once: ``v`` (36, k) and ``t`` (k,) give F (93, 93, k). ``rows`` =
    :data:`_NAV_ROWS` gives only the navigation rows (13, 93[, k]) (the others are diagonal:
    :func:`_diagonal`).
    """
    F = np.zeros((rows, N_STATES) + v.shape[1:])
    C = v[_C].reshape((3, 3) + v.shape[1:])
    w = v[_W]
    ab = v[_AB]
    azp = v[_AZP]
    Ax, Ay, Az = v[_AT]
    Vx, Vy, Vz = v[_V]
    Ox, Oy, Oz = v[_OM]
    rx, ry = v[_RHO]
    crx, cry = v[_CRX], v[_CRY]
    k1, k2, k3, k4 = v[_K]
    wx, wy, wz = Ox + rx, Oy + ry, Oz  # ω_it^t (eq 3.4)
    # F11 (Table C.1)
    F[0, 2], F[0, 7] = -ry, -cry
    F[1, 2], F[1, 6] = rx, crx
    F[2, 0], F[2, 1] = ry, -rx
    F[3, 1], F[3, 2], F[3, 4], F[3, 5], F[3, 7] = -Oz, Oy, wz, -wy, -cry
    F[4, 0], F[4, 2], F[4, 3], F[4, 5], F[4, 6] = Oz, -Ox, -wz, wx, crx
    F[5, 0], F[5, 1], F[5, 3], F[5, 4] = -Oy, Ox, wy, -wx
    F[6, 0] = -2.0 * Vy * Oy - 2.0 * Vz * Oz
    F[6, 1] = 2.0 * Vy * Ox
    F[6, 2] = 2.0 * Vz * Ox
    F[6, 4], F[6, 5] = -Az, Ay
    F[6, 6] = -Vz * crx
    F[6, 7] = 2.0 * Oz
    F[6, 8] = -ry - 2.0 * Oy
    F[7, 0] = 2.0 * Vx * Oy
    F[7, 1] = -2.0 * Vx * Ox - 2.0 * Vz * Oz
    F[7, 2] = 2.0 * Vz * Oy
    F[7, 3], F[7, 5] = Az, -Ax
    F[7, 6] = -2.0 * Oz
    F[7, 7] = -Vz * cry
    F[7, 8] = rx + 2.0 * Ox
    F[8, 0] = 2.0 * Vx * Oz
    F[8, 1] = 2.0 * Vy * Oz
    F[8, 2] = -2.0 * Vy * Oy - 2.0 * Vx * Ox
    F[8, 3], F[8, 4] = -Ay, Ax
    F[8, 6] = ry + 2.0 * Oy + Vx * crx
    F[8, 7] = -rx - 2.0 * Ox + Vy * cry
    F[8, 9] = 2.0 * par.G0 / par.A
    F[8, 10], F[8, 11], F[8, 12] = -k2, -1.0, k2
    F[9, 8], F[9, 10], F[9, 12] = 1.0, -k1, k1 - 1.0
    F[10, 9], F[10, 10] = 1.0, -1.0
    F[11, 10], F[11, 12] = k3, -k3
    F[12, 9], F[12, 10], F[12, 12] = k4, -k4, k4 - 1.0
    # F12, F13, F15, F16 (gyro columns, rows 4-6) and F12, F14, F15 (accelerometer, rows 7-9)
    F[3:6, _GYRO_COLS] = C[:, _GYRO_AXIS] * gyro_terms(w, ab, t)
    F[6:9, _ACC_COLS] = C[:, _ACC_AXIS] * accel_terms(ab, azp, t)
    F[6, 19] = F[7, 20] = F[8, 21] = 1.0  # δg (true frame)
    F[8, 22], F[9, 22], F[11, 22] = k2, k1, -k3  # δh_c
    F[12, 22] = k4 * par.BETA_H_C  # k4/600 (erratum p. 21)
    if rows == N_STATES:  # F22 (Table C.7) and F55 (Table C.8)
        F[_DIAG, _DIAG] = _diagonal(v)
    return F
