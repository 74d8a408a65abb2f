"""PROFGEN: generate a trajectory and ideal IMU increments from a planned profile.

Method (``docs/profgen.md``):

1. The planned channels give speed V, flight-path angle gamma, course chi and extra roll as
   smooth piecewise polynomials, so the Earth-referenced velocity in east-north-up axes
   v^n = V (cos g sin chi, cos g cos chi, sin g) and its derivative are analytic.
2. Position on the WGS-84 ellipsoid integrates (Groves eqs 2.111, 5.56 in ENU form)
   dL/dt = v_N/(R_N+h), dlambda/dt = v_E/((R_E+h) cos L), dh/dt = v_U with 3-point
   Gauss-Legendre quadrature on the IMU grid (order 6); the weak dependence of the integrand
   on L is resolved by fixed-point iteration to 1e-15 rad.
3. The wander angle of the LN-93 true frame obeys d(alpha)/dt = -dlambda/dt sin L, which makes
   the true frame's transport rate vertical component zero, omega_it_z^t = Omega_z
   (seed eq 3.4; seed eqs 2.12-2.14 with omega_en,z^n = dlambda/dt sin L).
4. Attitude: zero angle of attack and sideslip, pitch = gamma, heading = chi, roll = the
   coordinated bank phi_c = atan(V chi' cos g / (g_ref cos g + V g')) plus the extra roll;
   yaw = heading + alpha (seed eq 2.10: yaw measured from the true y axis).
5. Body rate: omega_ib^b = omega_nb^b(Euler rates) + C_n^b (omega_ie^n + omega_en^n);
   specific force f^n = dv^n/dt + (2 omega_ie^n + omega_en^n) x v^n - g^n with
   g^n = (0, 0, -gamma(L, h)) normal gravity (Groves eq 5.54), f^b = C_n^b f^n.
6. Ideal increments dtheta = int omega_ib^b dt, dv = int f^b dt over each IMU interval by
   3-point Gauss-Legendre, with intervals split at every polynomial knot.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import xarray as xr

from navsofe import earth, frames
from navsofe.errors import ScenarioError
from navsofe.trajectory.kinematics import Channel
from navsofe.trajectory.profile import Plan, load_profile

GAUSS_X, GAUSS_W = np.polynomial.legendre.leggauss(3)

#: Dataset variable metadata: name -> (units, long_name).
VARIABLES: dict[str, tuple[str, str]] = {
    "lat": ("rad", "geodetic latitude (WGS-84)"),
    "lon": ("rad", "longitude"),
    "alt": ("m", "height above the WGS-84 ellipsoid"),
    "wander_angle": ("rad", "wander angle alpha: true frame = nav frame rotated +alpha about up"),
    "vel_east": ("m/s", "east velocity"),
    "vel_north": ("m/s", "north velocity"),
    "vel_up": ("m/s", "up velocity"),
    "vel_t": ("m/s", "Earth-referenced velocity in the true (wander-azimuth) frame"),
    "speed": ("m/s", "ground-referenced speed |v|"),
    "roll": ("rad", "roll phi (seed eq 2.10)"),
    "pitch": ("rad", "pitch theta (seed eq 2.10)"),
    "yaw": ("rad", "yaw psi from the true y axis (seed eq 2.10); heading = yaw - alpha"),
    "heading": ("rad", "true heading from north, in [0, 2 pi)"),
    "roll_rate": ("rad/s", "d(roll)/dt"),
    "pitch_rate": ("rad/s", "d(pitch)/dt"),
    "yaw_rate": ("rad/s", "d(yaw)/dt (includes d(alpha)/dt)"),
    "omega_ib_b": ("rad/s", "body angular rate relative to inertial space, body axes"),
    "f_b": ("m/s^2", "specific force, body axes (x nose, y right wing, z down)"),
    "f_t": ("m/s^2", "specific force, true-frame axes"),
    "gravity": ("m/s^2", "magnitude of WGS-84 normal gravity"),
    "dtheta": ("rad", "ideal gyro angle increment over the IMU interval ending at time_imu"),
    "dv": ("m/s", "ideal accelerometer velocity increment over the IMU interval ending at time_imu"),
}


def _wrap_pi(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2.0 * np.pi) - np.pi


def kinematics(plan: Plan, t: np.ndarray) -> dict[str, np.ndarray]:
    """Velocity (ENU), its derivative, Euler angles [rad] and Euler rates at times t.

    Euler angles are relative to the navigation (ENU) frame: roll, pitch, heading (the true
    frame adds alpha to the heading, see :func:`full_state`).
    """
    t = np.asarray(t, dtype=float)
    V, Vd = plan.speed.evaluate(t, 1)
    g, gd, gdd = plan.gamma.evaluate(t, 2)
    chi, chid, chidd = plan.course.evaluate(t, 2)
    rm, rmd = plan.roll_extra.evaluate(t, 1)
    sg, cg = np.sin(g), np.cos(g)
    sc, cc = np.sin(chi), np.cos(chi)
    u = np.stack([cg * sc, cg * cc, sg], axis=-1)
    du_dg = np.stack([-sg * sc, -sg * cc, cg], axis=-1)
    du_dc = np.stack([cg * cc, -cg * sc, np.zeros_like(g)], axis=-1)
    v_n = V[:, None] * u
    a_n = Vd[:, None] * u + V[:, None] * (du_dg * gd[:, None] + du_dc * chid[:, None])
    gr = plan.g_ref
    N = V * chid * cg
    D = gr * cg + V * gd
    Nd = Vd * chid * cg + V * chidd * cg - V * chid * sg * gd
    Dd = -gr * sg * gd + Vd * gd + V * gdd
    den = N * N + D * D
    phi_c = np.arctan2(N * np.sign(D), np.abs(D))  # = atan(N/D), continuous through D = 0
    phid_c = np.where(den > 0, (Nd * D - N * Dd) / np.where(den > 0, den, 1.0), 0.0)
    return {
        "t": t, "v_n": v_n, "a_n": a_n, "roll": phi_c + rm, "roll_rate": phid_c + rmd,
        "pitch": g, "pitch_rate": gd, "heading": chi, "heading_rate": chid,
    }


def velocity_nav(plan: Plan, t: np.ndarray) -> np.ndarray:
    """Earth-referenced velocity in east-north-up axes [m/s] at times t, shape (n, 3)."""
    V = plan.speed.evaluate(t, 0)[0]
    g = plan.gamma.evaluate(t, 0)[0]
    chi = plan.course.evaluate(t, 0)[0]
    vh = V * np.cos(g)
    return np.stack([vh * np.sin(chi), vh * np.cos(chi), V * np.sin(g)], axis=-1)


def euler_rates_to_body(roll, pitch, roll_rate, pitch_rate, yaw_rate) -> np.ndarray:
    """omega^b of the body relative to the Euler reference frame from Euler-angle rates.

    For C^b = R1(phi) R2(theta) R3(psi) M (seed eq 2.10, an NED-like z-y-x sequence):
    p = phi' - psi' sin(theta), q = theta' cos(phi) + psi' sin(phi) cos(theta),
    r = -theta' sin(phi) + psi' cos(phi) cos(theta) (Titterton & Weston eq 3.52 form).
    """
    sr, cr = np.sin(roll), np.cos(roll)
    sp, cp = np.sin(pitch), np.cos(pitch)
    return np.stack([
        roll_rate - yaw_rate * sp,
        pitch_rate * cr + yaw_rate * sr * cp,
        -pitch_rate * sr + yaw_rate * cr * cp,
    ], axis=-1)


def full_state(kin: dict[str, np.ndarray], lat, alt, alpha) -> dict[str, np.ndarray]:
    """All trajectory quantities at the kinematics' times, given the position there.

    With ``alpha`` None the true-frame quantities f_t and v_t are not computed.
    """
    lat = np.asarray(lat, dtype=float)
    alt = np.asarray(alt, dtype=float)
    v_n = kin["v_n"]
    rm = earth.meridian_radius(lat) + alt
    rt = earth.transverse_radius(lat) + alt
    lam_dot = v_n[:, 0] / (rt * np.cos(lat))
    alpha_dot = -lam_dot * np.sin(lat)
    w_ie = earth.earth_rate_nav(lat)
    w_en = np.stack([-v_n[:, 1] / rm, v_n[:, 0] / rt, v_n[:, 0] * np.tan(lat) / rt], axis=-1)
    grav = earth.normal_gravity(lat, alt)
    g_n = np.zeros_like(v_n)
    g_n[:, 2] = -grav
    f_n = kin["a_n"] + np.cross(2.0 * w_ie + w_en, v_n) - g_n
    roll, pitch, heading = kin["roll"], kin["pitch"], kin["heading"]
    c_nb = frames.dcm_body_from_nav(roll, pitch, heading)  # C_n^b
    w_nb_b = euler_rates_to_body(roll, pitch, kin["roll_rate"], kin["pitch_rate"],
                                 kin["heading_rate"])
    w_ib_b = w_nb_b + np.einsum("nij,nj->ni", c_nb, w_ie + w_en)
    f_b = np.einsum("nij,nj->ni", c_nb, f_n)
    f_t = v_t = None
    if alpha is not None:
        c_tn = frames.dcm_nav_from_true(alpha)  # C_t^n
        f_t = np.einsum("nji,nj->ni", c_tn, f_n)
        v_t = np.einsum("nji,nj->ni", c_tn, v_n)
    return {
        "omega_ib_b": w_ib_b, "f_b": f_b, "f_t": f_t, "f_n": f_n, "v_t": v_t,
        "gravity": grav, "alpha_dot": alpha_dot, "lam_dot": lam_dot,
    }


def _hermite(y0, y1, m0, m1, s, dt):
    """Cubic Hermite interpolation on [0, 1] (s) of an interval of length dt."""
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * dt * m0
            + (-2 * s3 + 3 * s2) * y1 + (s3 - s2) * dt * m1)


class _Position:
    """Position (lat, lon, alt, alpha) on the IMU grid and Hermite interpolation inside it."""

    def __init__(self, plan: Plan, t_grid: np.ndarray, dt: float):
        self.dt = dt
        self.t = t_grid
        n = len(t_grid) - 1
        s = 0.5 * (1.0 + GAUSS_X)
        tn = (t_grid[:-1, None] + dt * s[None, :]).ravel()
        vg = velocity_nav(plan, t_grid)
        vn = velocity_nav(plan, tn)
        w = 0.5 * dt * GAUSS_W
        # altitude: exact integral of v_up (independent of the horizontal position)
        h = plan.alt0 + np.concatenate([[0.0], np.cumsum((vn[:, 2].reshape(n, 3) * w).sum(1))])
        hn = self._interp(h, vg[:, 2], s)
        lat = np.full(n + 1, plan.lat0)
        for _ in range(50):
            fl = vg[:, 1] / (earth.meridian_radius(lat) + h)
            latn = self._interp(lat, fl, s)
            fln = vn[:, 1] / (earth.meridian_radius(latn) + hn)
            new = plan.lat0 + np.concatenate([[0.0], np.cumsum((fln.reshape(n, 3) * w).sum(1))])
            change = np.max(np.abs(new - lat))
            lat = new
            if change < 1e-15:
                break
        fl = vg[:, 1] / (earth.meridian_radius(lat) + h)
        latn = self._interp(lat, fl, s)
        self.node_lat, self.node_alt = latn, hn  # at the Gauss nodes of every grid interval
        lam_dot_n = vn[:, 0] / ((earth.transverse_radius(latn) + hn) * np.cos(latn))
        lon = plan.lon0 + np.concatenate([[0.0], np.cumsum((lam_dot_n.reshape(n, 3) * w).sum(1))])
        al = plan.wander0 + np.concatenate(
            [[0.0], np.cumsum((-(lam_dot_n * np.sin(latn)).reshape(n, 3) * w).sum(1))])
        if np.max(np.abs(lat)) > math.radians(89.0):
            raise ScenarioError(f"{plan.source}: the flight reaches latitude "
                                f"{math.degrees(np.max(np.abs(lat))):.2f} deg (limit 89)")
        self.lat, self.lon, self.alt, self.alpha = lat, lon, h, al
        rt = earth.transverse_radius(lat) + h
        lam_dot = vg[:, 0] / (rt * np.cos(lat))
        self.rates = (fl, lam_dot, vg[:, 2], -lam_dot * np.sin(lat))

    def _interp(self, y, m, s):
        y0, y1 = y[:-1, None], y[1:, None]
        m0, m1 = m[:-1, None], m[1:, None]
        return _hermite(y0, y1, m0, m1, s[None, :], self.dt).ravel()

    def at(self, t: np.ndarray, which: tuple[int, ...] = (0, 1, 2, 3)) -> tuple[np.ndarray, ...]:
        """(lat, lon, alt, alpha)[which] at arbitrary times inside the grid (cubic Hermite)."""
        k = np.clip(np.floor(t / self.dt + 1e-9).astype(int), 0, len(self.t) - 2)
        s = (t - self.t[k]) / self.dt
        ys = (self.lat, self.lon, self.alt, self.alpha)
        return tuple(_hermite(ys[i][k], ys[i][k + 1], self.rates[i][k], self.rates[i][k + 1], s,
                              self.dt) for i in which)


def _imu_increments(plan: Plan, pos: _Position, t_grid: np.ndarray, dt: float,
                    chunk: int = 100_000) -> tuple[np.ndarray, np.ndarray]:
    """dtheta, dv over each grid interval (Gauss-Legendre, split at the channel knots)."""
    n = len(t_grid) - 1
    a = t_grid[:-1].copy()
    b = t_grid[1:].copy()
    owner = np.arange(n)
    node_lat = pos.node_lat
    node_alt = pos.node_alt
    knots = plan.knots()
    k = np.floor(knots / dt).astype(int)
    inside = (k >= 0) & (k < n)
    knots, k = knots[inside], k[inside]
    interior = (knots - t_grid[k] > 1e-9) & (t_grid[np.minimum(k + 1, n)] - knots > 1e-9)
    knots, k = knots[interior], k[interior]
    if len(knots):
        keep = np.ones(n, dtype=bool)
        keep[k] = False
        extra_a, extra_b, extra_o = [], [], []
        for kk in np.unique(k):
            pts = np.concatenate([[t_grid[kk]], np.sort(knots[k == kk]), [t_grid[kk + 1]]])
            extra_a.append(pts[:-1])
            extra_b.append(pts[1:])
            extra_o.append(np.full(len(pts) - 1, kk))
        a = np.concatenate([a[keep]] + extra_a)
        b = np.concatenate([b[keep]] + extra_b)
        owner = np.concatenate([owner[keep]] + extra_o)
        ea, eb = np.concatenate(extra_a), np.concatenate(extra_b)
        te = (ea[:, None] + (eb - ea)[:, None] * (0.5 * (1.0 + GAUSS_X))[None, :]).ravel()
        lat_e, alt_e = pos.at(te, (0, 2))
        node_lat = np.concatenate([node_lat.reshape(n, 3)[keep].ravel(), lat_e])
        node_alt = np.concatenate([node_alt.reshape(n, 3)[keep].ravel(), alt_e])
    dtheta = np.zeros((n, 3))
    dv = np.zeros((n, 3))
    s = 0.5 * (1.0 + GAUSS_X)
    for i0 in range(0, len(a), chunk):
        aa, bb, oo = a[i0:i0 + chunk], b[i0:i0 + chunk], owner[i0:i0 + chunk]
        h = bb - aa
        tn = (aa[:, None] + h[:, None] * s[None, :]).ravel()
        kin = kinematics(plan, tn)
        st = full_state(kin, node_lat[3 * i0:3 * (i0 + len(aa))],
                        node_alt[3 * i0:3 * (i0 + len(aa))], None)
        w = (0.5 * h[:, None] * GAUSS_W[None, :]).ravel()
        oo3 = np.repeat(oo, 3)
        for j in range(3):
            dtheta[:, j] += np.bincount(oo3, weights=w * st["omega_ib_b"][:, j], minlength=n)
            dv[:, j] += np.bincount(oo3, weights=w * st["f_b"][:, j], minlength=n)
    return dtheta, dv


def generate_plan(plan: Plan, rate: float = 1.0, imu_rate: float = 100.0) -> xr.Dataset:
    """Generate the trajectory Dataset of a planned profile (see module docstring)."""
    if rate <= 0 or imu_rate <= 0:
        raise ValueError("rate and imu_rate must be positive")
    ratio = imu_rate / rate
    m = int(round(ratio))
    if m < 1 or abs(ratio - m) > 1e-9 * ratio:
        raise ValueError(f"imu_rate {imu_rate:g} Hz must be an integer multiple of the "
                         f"output rate {rate:g} Hz")
    n_out = int(math.ceil(plan.duration * rate - 1e-6))
    n = n_out * m
    dt = 1.0 / imu_rate
    t_grid = np.arange(n + 1) * dt
    pos = _Position(plan, t_grid, dt)
    dtheta, dv = _imu_increments(plan, pos, t_grid, dt)

    idx = np.arange(0, n + 1, m)
    t_out = t_grid[idx]
    kin = kinematics(plan, t_out)
    lat, lon, alt, alpha = pos.lat[idx], pos.lon[idx], pos.alt[idx], pos.alpha[idx]
    st = full_state(kin, lat, alt, alpha)
    v_n = kin["v_n"]
    yaw_rate = kin["heading_rate"] + st["alpha_dot"]
    data = {
        "lat": lat, "lon": lon, "alt": alt, "wander_angle": alpha,
        "vel_east": v_n[:, 0], "vel_north": v_n[:, 1], "vel_up": v_n[:, 2],
        "vel_t": st["v_t"], "speed": np.linalg.norm(v_n, axis=1),
        "roll": _wrap_pi(kin["roll"]), "pitch": kin["pitch"],
        "yaw": _wrap_pi(kin["heading"] + alpha), "heading": np.mod(kin["heading"], 2 * np.pi),
        "roll_rate": kin["roll_rate"], "pitch_rate": kin["pitch_rate"], "yaw_rate": yaw_rate,
        "omega_ib_b": st["omega_ib_b"], "f_b": st["f_b"], "f_t": st["f_t"],
        "gravity": st["gravity"],
    }
    ds = xr.Dataset(
        coords={"time": ("time", t_out, {"units": "s", "long_name": "time from profile start"}),
                "axis": ("axis", np.array(["x", "y", "z"]), {"long_name": "vector component"}),
                "time_imu": ("time_imu", t_grid[1:],
                             {"units": "s", "long_name": "end time of the IMU interval"})})
    for name, values in data.items():
        dims = ("time", "axis") if np.ndim(values) == 2 else ("time",)
        units, long_name = VARIABLES[name]
        ds[name] = (dims, np.asarray(values, dtype=float), {"units": units, "long_name": long_name})
    for name, values in (("dtheta", dtheta), ("dv", dv)):
        units, long_name = VARIABLES[name]
        ds[name] = (("time_imu", "axis"), values, {"units": units, "long_name": long_name})
    ds.attrs.update({
        "title": f"navsofe trajectory: {plan.name}",
        "profile": plan.name,
        "source": plan.source,
        "description": plan.description,
        "rate_hz": float(rate),
        "imu_rate_hz": float(imu_rate),
        "duration_s": float(t_out[-1]),
        "g_ref": plan.g_ref,
        "conventions": ("nav frame n = east-north-up; true frame t = n rotated +wander_angle about "
                        "up, d(alpha)/dt = -d(lon)/dt sin(lat); body x nose, y right wing, z down; "
                        "C_t^b per seed eq 2.10, yaw = heading + wander_angle; "
                        "dtheta/dv are integrals over (time_imu - 1/imu_rate, time_imu]"),
        "segments": json.dumps([{"index": s.index, "type": s.kind, "t_start": s.t_start,
                                 "t_end": s.t_end} for s in plan.segments]),
        "navsofe_kind": "trajectory",
    })
    return ds


def generate_profile(name_or_path: str | Path, rate: float = 1.0,
                     imu_rate: float = 100.0) -> xr.Dataset:
    """Generate a trajectory from a TOML profile (PROFGEN's successor, docs/profgen.md).

    Parameters
    ----------
    name_or_path : str or Path
        A profile file or the name of a shipped profile.
    rate : float
        Output rate of the trajectory variables [Hz].
    imu_rate : float
        Rate of the ideal IMU increments [Hz]; an integer multiple of ``rate``.

    Returns
    -------
    xarray.Dataset
        Position [rad, m], velocity [m/s], attitude [rad], specific force and angular rate, and
        the ideal increments ``dv``, ``dtheta`` on ``time_imu`` (SI).

    Raises
    ------
    navsofe.errors.ScenarioError
        A bad profile (one line naming the file, the segment and the key).
    """
    return generate_plan(load_profile(name_or_path), rate=rate, imu_rate=imu_rate)


# -- simple trajectories for verification ------------------------------------------------

def _simple_plan(name: str, lat: float, lon: float, alt: float, heading: float, speed: float,
                 duration: float, turn_rate: float = 0.0) -> Plan:
    if abs(lat) > math.radians(89.0):
        raise ValueError(f"lat must be in radians within +-89 deg, got {lat!r}")
    if duration <= 0:
        raise ValueError("duration must be positive")
    course = Channel("course")
    course.append(0.0, [heading, turn_rate])
    plan = Plan(
        name=name, source=f"<{name}>", lat0=float(lat), lon0=float(lon), alt0=float(alt),
        wander0=0.0, ground_alt=float(alt) - 1e4,
        g_ref=float(earth.normal_gravity(lat, 0.0)),
        speed=Channel.constant("speed", float(speed)), gamma=Channel.constant("gamma", 0.0),
        course=course, roll_extra=Channel.constant("roll_extra", 0.0), duration=float(duration),
    )
    return plan


def static_trajectory(lat: float, lon: float, alt: float, duration: float, rate: float = 1.0,
                      heading: float = 0.0, imu_rate: float | None = None) -> xr.Dataset:
    """A vehicle at rest.

    Parameters
    ----------
    lat, lon : float
        Position [rad].
    alt : float
        Height [m].
    duration : float
        Length [s].
    rate : float
        Output rate [Hz].
    heading : float
        True heading [rad].
    imu_rate : float, optional
        Increment rate [Hz]; default ``rate`` for these verification helpers (one increment per
        output interval keeps a 10-hour static run small); pass 100.0 for 100 Hz increments.

    Returns
    -------
    xarray.Dataset
        The trajectory, as :func:`generate_profile` returns it.
    """
    return generate_plan(_simple_plan("static", lat, lon, alt, heading, 0.0, duration),
                         rate=rate, imu_rate=rate if imu_rate is None else imu_rate)


def straight_trajectory(lat: float, lon: float, alt: float, heading: float, speed: float,
                        duration: float, rate: float = 1.0,
                        imu_rate: float | None = None) -> xr.Dataset:
    """Level flight at constant speed and constant true heading (a rhumb line).

    Parameters
    ----------
    lat, lon : float
        Start position [rad].
    alt : float
        Height [m].
    heading : float
        True heading [rad].
    speed : float
        Ground speed [m/s].
    duration : float
        Length [s].
    rate : float
        Output rate [Hz].
    imu_rate : float, optional
        Increment rate [Hz], default ``rate`` (see :func:`static_trajectory`).

    Returns
    -------
    xarray.Dataset
        The trajectory, as :func:`generate_profile` returns it.
    """
    return generate_plan(_simple_plan("straight", lat, lon, alt, heading, speed, duration),
                         rate=rate, imu_rate=rate if imu_rate is None else imu_rate)


def level_turn_trajectory(lat: float, lon: float, alt: float, speed: float, duration: float,
                          load_factor: float = 4.0, heading: float = 0.0,
                          direction: str = "right", rate: float = 1.0,
                          imu_rate: float | None = None) -> xr.Dataset:
    """A steady coordinated level turn from t = 0 at load factor n (bank = acos(1/n)).

    The turn rate is g_ref tan(bank) / V with g_ref the normal gravity at lat on the ellipsoid.

    Parameters
    ----------
    lat, lon : float
        Start position [rad].
    alt : float
        Height [m].
    speed : float
        Speed [m/s].
    duration : float
        Length [s].
    load_factor : float
        n [g], > 1.
    heading : float
        Initial true heading [rad].
    direction : {"right", "left"}
        Turn direction.
    rate : float
        Output rate [Hz].
    imu_rate : float, optional
        Increment rate [Hz], default ``rate`` (see :func:`static_trajectory`).

    Returns
    -------
    xarray.Dataset
        The trajectory, as :func:`generate_profile` returns it.
    """
    if load_factor < 1.0:
        raise ValueError("load_factor must be >= 1")
    sgn = {"right": 1.0, "left": -1.0}[direction]
    g = float(earth.normal_gravity(lat, 0.0))
    bank = math.acos(1.0 / load_factor)
    r = sgn * g * math.tan(bank) / speed
    return generate_plan(_simple_plan("level-turn", lat, lon, alt, heading, speed, duration, r),
                         rate=rate, imu_rate=rate if imu_rate is None else imu_rate)
