"""Nominal trajectory and the INS-indicated position and velocity as functions of the LN-93 states.

Frames (seed §2.2): GPS ECEF g (X to Greenwich on the equator, Z spin axis), Litton ECEF l
(Y spin axis, Z Greenwich, X = Y x Z), navigation n (east, north, up), true frame t (n rotated
+α about up). C_t^g = C_l^g C_n^l(Φ, λ) C_t^n(α) (eqs 2.6, 2.8; ``navsofe.frames``).

Error convention (LN-93, docs/ln93-model.md §1): every INS state is *computed minus true*.
δθ is the small rotation from the true frame to the computer frame (the true frame at the
INS-indicated position), so with the true-frame components δθ_x, δθ_y, δθ_z (seed eqs 4.8,
4.12, 4.14; signs derived in docs/gps-ins.md §3):

    δΦ = δθ_y sin α − δθ_x cos α                      (eq 4.12)
    δλ = (δθ_y cos α + δθ_x sin α) sec Φ              (eq 4.14)
    δα = δθ_z − δλ sin Φ                              (eq 4.8)

and the INS indicates Φ_c = Φ + δΦ, λ_c = λ + δλ, h_c = h + δh, α_c = α + δα. Its ECEF
position is the exact WGS-84 point r_ins = r(Φ_c, λ_c, h_c); its ECEF velocity is its own
true-frame velocity V^c = V^t + δV rotated with its own direction cosines,
v_ins = C_t^g(Φ_c, λ_c, α_c) (V^t + δV). To first order r_ins − r = C_t^g [(R+h) δθ_y,
−(R+h) δθ_x, δh]^T (eq 4.25, whose X/Y interchange the seed points out) and
v_ins − v = C_t^g (δV + δθ × V^t) (the seed's eq 4.31 keeps C_t^g δV only).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from navsofe import earth, frames

#: Order of the INS states this module reads (local names of the LN-93 model).
INS_LOCAL = ("dtheta_x", "dtheta_y", "dtheta_z", "dV_x", "dV_y", "dV_z", "dh")


class NominalTrajectory:
    """The true trajectory, interpolated linearly in time (held outside its span).

    Reads ``lat``, ``lon``, ``alt``, ``wander_angle`` and ``vel_t`` (or ``vel_east/north/up``)
    of a trajectory Dataset (SI: rad, m, m/s). Longitude and wander angle are unwrapped
    before interpolation.
    """

    def __init__(self, ds: xr.Dataset) -> None:
        time = np.asarray(ds["time"].values)
        if np.issubdtype(time.dtype, np.timedelta64):
            time = time / np.timedelta64(1, "s")
        self.t = np.atleast_1d(np.asarray(time, dtype=float))
        n = len(self.t)

        def var(name: str, default: float | None = None) -> np.ndarray:
            if name not in ds:
                if default is None:
                    raise KeyError(f"trajectory needs {name!r}")
                return np.full(n, default)
            return np.broadcast_to(np.asarray(ds[name].values, dtype=float), (n,)).copy()

        self.lat = var("lat")
        self.lon = np.unwrap(var("lon"))
        self.alt = var("alt", 0.0)
        self.alpha = np.unwrap(var("wander_angle", 0.0))
        if "vel_t" in ds:
            v = ds["vel_t"]
            v = np.asarray(v.transpose(*(d for d in ("time", "axis") if d in v.dims)).values, dtype=float)
            self.vel_t = np.broadcast_to(v, (n, 3)).copy()
        else:
            enu = np.stack([var("vel_east", 0.0), var("vel_north", 0.0), var("vel_up", 0.0)], axis=-1)
            c_nt = np.swapaxes(frames.dcm_nav_from_true(self.alpha), -1, -2)
            self.vel_t = np.einsum("tij,tj->ti", c_nt, enu)
        self._cols = np.column_stack([self.lat, self.lon, self.alt, self.alpha, self.vel_t])
        self._cache: dict[float, np.ndarray] = {}
        self._ecef_cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def start(self) -> float:
        return float(self.t[0])

    @property
    def end(self) -> float:
        return float(self.t[-1])

    def at(self, t: float) -> np.ndarray:
        """(lat, lon, alt, alpha, Vx, Vy, Vz) at time t (true frame velocity)."""
        t = float(t)
        hit = self._cache.get(t)
        if hit is not None:
            return hit
        if len(self.t) == 1 or t <= self.t[0]:
            row = self._cols[0]
        elif t >= self.t[-1]:
            row = self._cols[-1]
        else:
            i = int(np.searchsorted(self.t, t, side="right")) - 1
            w = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
            row = self._cols[i] if w == 0.0 else (1.0 - w) * self._cols[i] + w * self._cols[i + 1]
        if len(self._cache) > 4096:
            self._cache.clear()
        self._cache[t] = row
        return row

    def at_many(self, times) -> np.ndarray:
        """:meth:`at` at many times at once, (k, 7): the same values (the same interpolation,
        elementwise), without filling :meth:`at`'s cache.

        Parameters
        ----------
        times : array_like
            Times [s].

        Returns
        -------
        numpy.ndarray
            (lat, lon, alt, alpha, Vx, Vy, Vz) per time.
        """
        t = np.asarray(times, dtype=float).reshape(-1)
        if len(self.t) == 1:
            return np.repeat(self._cols[:1], len(t), axis=0)
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
        w = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
        rows = (1.0 - w)[:, None] * self._cols[i] + w[:, None] * self._cols[i + 1]
        rows = np.where((w == 0.0)[:, None], self._cols[i], rows)
        rows[t <= self.t[0]] = self._cols[0]
        rows[t >= self.t[-1]] = self._cols[-1]
        return rows

    def ecef(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """True receiver position and Earth-relative velocity in GPS ECEF at t [m, m/s]."""
        row = self.at(t)
        key = row.tobytes()
        hit = self._ecef_cache.get(key)  # a static or slow trajectory repeats rows
        if hit is None:
            r = earth.geodetic_to_ecef(row[0], row[1], row[2])
            c = dcm_gps_from_true(row[0], row[1], row[3])
            hit = (r, c @ row[4:7])
            for a in hit:
                a.setflags(write=False)
            if len(self._ecef_cache) > 4096:
                self._ecef_cache.clear()
            self._ecef_cache[key] = hit
        return hit

    def ecef_many(self, times) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`ecef` at many times at once, (r (k, 3), v (k, 3)) [m, m/s]: the same values
        (elementwise and stacked 3x3 products), and the rows enter :meth:`ecef`'s cache."""
        return self.ecef_of_rows(self.at_many(times))

    def ecef_of_rows(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`ecef_many` of nominal rows (k, 7) (:meth:`at` or :meth:`at_many`), the rows
        entering :meth:`ecef`'s cache alike.

        Parameters
        ----------
        rows : numpy.ndarray
            (lat, lon, alt, alpha, Vx, Vy, Vz) per time.

        Returns
        -------
        tuple of numpy.ndarray
            r (k, 3) [m], v (k, 3) [m/s], read-only.
        """
        rows = np.asarray(rows, dtype=float).reshape(-1, 7)
        r = earth.geodetic_to_ecef(rows[:, 0], rows[:, 1], rows[:, 2])
        v = (dcm_gps_from_true(rows[:, 0], rows[:, 1], rows[:, 3]) @ rows[:, 4:7, None])[:, :, 0]
        r.setflags(write=False)
        v.setflags(write=False)
        if len(self._ecef_cache) + len(rows) > 4096:
            self._ecef_cache.clear()
        for k, row in enumerate(rows[:4096]):
            self._ecef_cache.setdefault(row.tobytes(), (r[k], v[k]))
        return r, v

    def ecef_grid(self, times: np.ndarray) -> np.ndarray:
        """True receiver positions (nt, 3) in GPS ECEF at ``times``."""
        rows = self.at_many(times)
        return earth.geodetic_to_ecef(rows[:, 0], rows[:, 1], rows[:, 2])


def dcm_gps_from_true(lat, lon, alpha) -> np.ndarray:
    """C_t^g = C_l^g C_t^l (seed §2.2.1, eqs 2.6, 2.8)."""
    return frames.DCM_GPS_FROM_LITTON @ frames.dcm_litton_from_true(lat, lon, alpha)


def angle_map(lat: float, alpha: float) -> np.ndarray:
    """A = ∂(δΦ, δλ, δα)/∂(δθ_x, δθ_y, δθ_z) (3, 3) of eqs 4.8, 4.12, 4.14 (nominal Φ, α)."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    sec = 1.0 / np.cos(lat)
    tl = np.tan(lat)
    return np.array([
        [-ca, sa, 0.0],
        [sa * sec, ca * sec, 0.0],
        [-sa * tl, -ca * tl, 1.0],
    ])


def _enu_axes(lat, lon):
    """East, north and up unit vectors (..., 3) in GPS ECEF: the columns of C_n^g (eq 2.6)."""
    c_en = frames.dcm_nav_from_gps(lat, lon)  # rows: east, north, up in ECEF
    return c_en[..., 0, :], c_en[..., 1, :], c_en[..., 2, :], np.sin(lat), np.cos(lat)


def ins_indicated(nominal_row: np.ndarray, xi: np.ndarray | None, jacobian: bool = False):
    """INS-indicated GPS-ECEF position and velocity from the 7 INS states ``xi``.

    With E, N, U the east/north/up unit vectors at (Phi_c, lambda_c) and (V_e, V_n) the
    true-frame velocity rotated by alpha_c, v = V_e E + V_n N + V_z U (C_t^g = [E N U]
    C_t^n(alpha), seed eqs 2.6, 2.8), and dE/dlambda = s_Phi N - c_Phi U, dN/dPhi = -U,
    dN/dlambda = -s_Phi E, dU/dPhi = N, dU/dlambda = c_Phi E; dr/dPhi = (M + h) N,
    dr/dlambda = (N_e + h) c_Phi E, dr/dh = U (WGS-84 radii M, N_e).

    Parameters
    ----------
    nominal_row : numpy.ndarray
        (lat, lon [rad], alt [m], alpha [rad], Vx, Vy, Vz [m/s]): the true values.
    xi : numpy.ndarray or None
        (..., 7) INS errors in the order of :data:`INS_LOCAL` (None: zero errors).
    jacobian : bool
        Also return the exact derivatives.

    Returns
    -------
    tuple of numpy.ndarray
        (r (..., 3) [m], v (..., 3) [m/s]) and with ``jacobian`` also J_r = dr/dxi and
        J_v = dv/dxi (..., 3, 7).
    """
    lat, lon, alt, alpha = (float(v) for v in nominal_row[:4])
    vel = np.asarray(nominal_row[4:7], dtype=float)
    A = angle_map(lat, alpha)
    xi = np.zeros(7) if xi is None else np.asarray(xi, dtype=float)
    dq = xi[..., 0:3] @ A.T  # (δΦ, δλ, δα)
    return _indicated(lat + dq[..., 0], lon + dq[..., 1], alt + xi[..., 6], alpha + dq[..., 2],
                      vel[0] + xi[..., 3], vel[1] + xi[..., 4], vel[2] + xi[..., 5], A, jacobian)


def _indicated(lat_c, lon_c, h_c, alpha_c, vx, vy, vz, A, jacobian: bool):
    """r, v (and J_r, J_v) at the indicated (Φ_c, λ_c, h_c, α_c) and true-frame velocity
    (vx, vy, vz) (arrays of one shape), with the angle map A (3, 3) or (..., 3, 3):
    :func:`ins_indicated`'s equations."""
    r = earth.geodetic_to_ecef(lat_c, lon_c, h_c)
    east, north, up, sp, cp = _enu_axes(lat_c, lon_c)
    ca, sa = np.cos(alpha_c), np.sin(alpha_c)
    ve = ca * vx - sa * vy
    vn = sa * vx + ca * vy
    v = ve[..., None] * east + vn[..., None] * north + vz[..., None] * up
    if not jacobian:
        return r, v
    shape = np.shape(lat_c)
    m_r = earth.meridian_radius(lat_c) + h_c
    n_r = earth.transverse_radius(lat_c) + h_c
    dr_dq = np.stack([m_r[..., None] * north, (n_r * cp)[..., None] * east, np.zeros_like(up)], axis=-1)
    J_r = np.zeros(shape + (3, 7))
    J_r[..., :, 0:3] = dr_dq @ A
    J_r[..., :, 6] = up
    dv_lat = vz[..., None] * north - vn[..., None] * up
    dv_lon = (ve * sp)[..., None] * north - (ve * cp)[..., None] * up + ((vz * cp) - vn * sp)[..., None] * east
    dv_alpha = ve[..., None] * north - vn[..., None] * east
    J_v = np.zeros(shape + (3, 7))
    J_v[..., :, 0:3] = np.stack([dv_lat, dv_lon, dv_alpha], axis=-1) @ A
    x_t = ca[..., None] * east + sa[..., None] * north
    y_t = -sa[..., None] * east + ca[..., None] * north
    J_v[..., :, 3:6] = np.stack([x_t, y_t, up + 0.0 * x_t], axis=-1)
    return r, v, J_r, J_v


def ins_indicated_nominal_many(rows: np.ndarray) -> tuple:
    """:func:`ins_indicated` at zero INS error with the Jacobians for K nominal rows at once.

    Parameters
    ----------
    rows : numpy.ndarray, shape (K, 7)
        (lat, lon [rad], alt [m], alpha [rad], Vx, Vy, Vz [m/s]) per time.

    Returns
    -------
    tuple of numpy.ndarray
        r (K, 3) [m], v (K, 3) [m/s], J_r (K, 3, 7), J_v (K, 3, 7): the same values as
        :func:`ins_indicated_nominal` row by row (to round-off).
    """
    rows = np.asarray(rows, dtype=float).reshape(-1, 7)
    lat, lon, alt, alpha = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3]
    ca, sa = np.cos(alpha), np.sin(alpha)
    sec, tl = 1.0 / np.cos(lat), np.tan(lat)
    z = np.zeros_like(lat)
    A = np.stack([np.stack([-ca, sa, z], axis=-1), np.stack([sa * sec, ca * sec, z], axis=-1),
                  np.stack([-sa * tl, -ca * tl, z + 1.0], axis=-1)], axis=-2)  # angle_map per row
    return _indicated(lat, lon, alt, alpha, rows[:, 4], rows[:, 5], rows[:, 6], A, True)


_NOMINAL_CACHE: dict[bytes, tuple] = {}


def ins_indicated_nominal(nominal_row: np.ndarray) -> tuple:
    """:func:`ins_indicated` at zero INS error with the Jacobians, cached by nominal row (a
    static or slow trajectory repeats rows; the covariance analysis asks at every epoch).
    The arrays returned are read-only."""
    key = np.asarray(nominal_row, dtype=float).tobytes()
    hit = _NOMINAL_CACHE.get(key)
    if hit is None:
        hit = ins_indicated(nominal_row, None, jacobian=True)
        for a in hit:
            a.setflags(write=False)
        if len(_NOMINAL_CACHE) > 4096:
            _NOMINAL_CACHE.clear()
        _NOMINAL_CACHE[key] = hit
    return hit

