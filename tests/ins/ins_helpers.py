"""Helpers for the INS tests (synthetic aided-INS set-ups)."""

from __future__ import annotations

import numpy as np


def nav_from_truth(ds, i: int):
    """NavState at output index i of a generated trajectory (exact attitude and velocity)."""
    from navsofe import frames
    from navsofe.ins.navstate import NavState
    from navsofe.trajectory.strapdown import quat_from_dcm

    d = ds.isel(time=i)
    q = quat_from_dcm(frames.dcm_body_from_true(float(d["roll"]), float(d["pitch"]), float(d["yaw"])).T)
    return NavState(float(d["time"]), float(d["lat"]), float(d["lon"]), float(d["alt"]), float(d["wander_angle"]),
                    d["vel_t"].values.copy(), q)


def imu_from_trajectory(ds, bg=None, ba=None, noise=(0.0, 0.0), seed=0):
    """ImuData from a trajectory's ideal increments, optionally with biases and white noise."""
    from navsofe.ins.imu_data import ImuData

    ti = ds["time_imu"].values
    dt = float(ti[1] - ti[0])
    w = ds["dtheta"].values / dt
    f = ds["dv"].values / dt
    rng = np.random.default_rng(seed)
    if bg is not None:
        w = w + bg
    if ba is not None:
        f = f + ba
    w = w + rng.normal(size=w.shape) * noise[0] / np.sqrt(dt)
    f = f + rng.normal(size=f.shape) * noise[1] / np.sqrt(dt)
    return ImuData(ti - dt / 2, w, f)
