"""The solution of the recorded-data filter as an xarray Dataset, and the antenna track along it.

:func:`solution_dataset` turns an :class:`~navsofe.ins.integration.IntegrationEngine` run into
the ``navsofe_kind = "solution"`` Dataset (variables in docs/real-data.md, "Output"): forward
filter and, when the engine smooths, the RTS-smoothed solution with the suffix ``_smoothed``.
:func:`antenna_track` moves a solution by its lever arm, r_a = r + C_b^n l^b (Groves eq 14.103).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from navsofe import frames
from navsofe.analysis.evaluation import outage_mask
from navsofe.earth import llh_offset
from navsofe.gpstime import gps_seconds_to_datetime64
from navsofe.ins.integration import IntegrationEngine
from navsofe.ins.navstate import NavTrack

__all__ = ["solution_dataset", "antenna_track"]


def solution_dataset(eng: IntegrationEngine, t_ref: float, outages: list, lever: np.ndarray, *, name: str = "",
                     config: str = "", mode: str = "loose") -> xr.Dataset:
    """The solution as an xarray Dataset (forward filter, and ``*_smoothed`` when smoothed).

    ``t_ref`` [GPS s] is the engine's time origin, ``outages`` the simulated GNSS outages
    [(start, end), engine time], ``lever`` the antenna in body axes [m]; ``name``, ``config``
    (the configuration file it came from) and ``mode`` label the attributes.
    """
    lay = eng.layout
    t = np.array([e.t for e in eng.epochs])
    ds = xr.Dataset(coords={"time": ("time", gps_seconds_to_datetime64(t + t_ref), {"time_system": "GPS"}),
                            "axis": ("axis", ["x", "y", "z"]), "enu": ("enu", ["E", "N", "U"])})
    ds["t"] = ("time", t, {"units": "s", "long_name": f"time since GPS second {t_ref:.3f} (first GNSS epoch)"})
    passes = [("", NavTrack.from_states([e.nav_plus for e in eng.epochs]), np.array([e.P for e in eng.epochs]))]
    if eng.s.smoother:
        xs, Ps = eng.smoothed_corrections()
        passes.append(("_smoothed", NavTrack.from_states([e.nav_minus for e in eng.epochs]).corrected(xs, lay), Ps))
    for suf, tr, Ps in passes:
        label = "smoothed" if suf else "forward filter"
        eul = tr.euler()
        esig = euler_sigmas_track(tr, eul, Ps[:, 6:9, 6:9])
        vel = tr.vel_n
        sd = np.sqrt(np.maximum(np.diagonal(Ps, axis1=1, axis2=2), 0.0))
        items = {
            "lat": (tr.lat, "rad", "geodetic latitude of the IMU"),
            "lon": (tr.lon, "rad", "longitude of the IMU"),
            "alt": (tr.alt, "m", "height of the IMU above the WGS-84 ellipsoid"),
            "vel_east": (vel[:, 0], "m/s", "east velocity"), "vel_north": (vel[:, 1], "m/s", "north velocity"),
            "vel_up": (vel[:, 2], "m/s", "up velocity"),
            "roll": (eul[:, 0], "rad", "roll"), "pitch": (eul[:, 1], "rad", "pitch"),
            "heading": (eul[:, 2], "rad", "heading of the body x axis from north"),
            "sigma_roll": (esig[:, 0], "rad", "1-sigma roll"), "sigma_pitch": (esig[:, 1], "rad", "1-sigma pitch"),
            "sigma_heading": (esig[:, 2], "rad", "1-sigma heading"),
        }
        for k, (v, u, ln) in items.items():
            ds[k + suf] = ("time", v, {"units": u, "long_name": f"{ln} ({label})"})
        ds["sigma_pos" + suf] = (("time", "enu"), sd[:, 0:3], {"units": "m", "long_name": f"1-sigma position error ({label})"})
        ds["sigma_vel" + suf] = (("time", "enu"), sd[:, 3:6], {"units": "m/s", "long_name": f"1-sigma velocity error ({label})"})
        ds["gyro_bias" + suf] = (("time", "axis"), tr.bg,
                                 {"units": "rad/s", "long_name": f"gyro bias estimate, body axes ({label})"})
        ds["accel_bias" + suf] = (("time", "axis"), tr.ba,
                                  {"units": "m/s^2", "long_name": f"accelerometer bias estimate, body axes ({label})"})
        ds["sigma_gyro_bias" + suf] = (("time", "axis"), sd[:, 9:12], {"units": "rad/s"})
        ds["sigma_accel_bias" + suf] = (("time", "axis"), sd[:, 12:15], {"units": "m/s^2"})
        if lay.scale_factors:
            ds["gyro_scale" + suf] = (("time", "axis"), tr.sg, {"units": "1"})
            ds["accel_scale" + suf] = (("time", "axis"), tr.sa, {"units": "1"})
        if lay.clock:
            ds["clock_bias" + suf] = ("time", tr.clk[:, 0], {"units": "m", "long_name": "receiver clock bias c dt"})
            ds["clock_drift" + suf] = ("time", tr.clk[:, 1], {"units": "m/s"})
            for j, c in enumerate(lay.isb_systems):
                ds[f"isb_{c}" + suf] = ("time", tr.clk[:, 2 + j], {"units": "m", "long_name": f"inter-system bias "
                                        f"of system {c}: receiver clock against its time minus clock_bias ({label})"})
    ds["in_outage"] = ("time", outage_mask(t, outages).astype(np.int8), {"units": "1", "long_name": "inside a simulated GNSS outage"})
    ds["aided"] = ("time", [",".join(sorted(set(e.aided))) for e in eng.epochs], {"units": "1", "long_name": "aiding applied"})
    inn = eng.innovations
    ds["innov_t"] = ("innovation", np.array([i.t for i in inn]), {"units": "s", "long_name": "innovation time (as t)"})
    ds["innov_kind"] = ("innovation", np.array([i.kind for i in inn], dtype=str), {"units": "1"})
    ds["innov_component"] = ("innovation", np.array([i.component for i in inn], dtype=str), {"units": "1"})
    ds["innov_value"] = ("innovation", np.array([i.value for i in inn]), {"units": "SI (m, m/s, rad/s)", "long_name": "innovation z - h(x)"})
    ds["innov_sigma"] = ("innovation", np.array([i.sigma for i in inn]), {"units": "SI (m, m/s, rad/s)", "long_name": "predicted 1-sigma of the innovation"})
    ds["innov_accepted"] = ("innovation", np.array([i.accepted for i in inn], dtype=np.int8), {"units": "1"})
    ds.attrs.update(navsofe_kind="solution", title=f"navsofe solution: {name}", config=config, mode=mode,
                    lever_arm_b=lever.tolist(), state_names=",".join(lay.names), t_ref_gps_s=t_ref,
                    n_outages=len(outages), outages=str([(round(a, 3), round(b, 3)) for a, b in outages]),
                    best="_smoothed" if eng.s.smoother else "", frames="ENU navigation frame; body forward-right-down")
    return ds


def euler_sigmas_track(tr: NavTrack, euler: np.ndarray, P_att: np.ndarray) -> np.ndarray:
    """1-sigma roll, pitch, heading (N, 3) [rad] from the ENU attitude-error covariances (N, 3, 3):
    :func:`navsofe.ins.integration.euler_sigmas` (the numeric Jacobian of the Euler angles
    in the attitude error, step 1e-6 rad) at every epoch at once."""
    h = 1e-6
    J = np.empty(P_att.shape)
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        c = frames.dcm_from_rotation_vector(d) @ tr.c_bn
        e = np.stack(frames.euler_from_dcm_body_from_true(np.swapaxes(c, -1, -2)), axis=-1)
        J[:, :, i] = ((e - euler + np.pi) % (2 * np.pi) - np.pi) / h
    return np.sqrt(np.maximum(np.einsum("kij,kjl,kil->ki", J, P_att, J), 0.0))


def antenna_track(ds: xr.Dataset, suffix: str = "") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Antenna (lever arm ``lever_arm_b``) lat, lon, alt along a solution."""
    lever = np.asarray(ds.attrs.get("lever_arm_b", [0, 0, 0]), dtype=float)
    la, lo, al, r, p, h = (ds[k + suffix].values for k in ("lat", "lon", "alt", "roll", "pitch", "heading"))
    c_bn = np.swapaxes(frames.dcm_body_from_nav(r, p, h), -1, -2)
    return llh_offset(la, lo, al, c_bn @ lever)
