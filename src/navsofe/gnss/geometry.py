"""Receiver-satellite geometry: line of sight, elevation/azimuth, visibility, Sagnac, DOPs, frames.

ECEF is WGS-84 ("GPS ECEF", seed §2.2.1: X_g towards the Greenwich meridian on the equator, Z_g
along the spin axis). :func:`gps_to_litton` maps vectors to the Litton ECEF frame of the seed
(Y_l along the spin axis, Z_l towards Greenwich) with :data:`navsofe.frames.DCM_LITTON_FROM_GPS`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from navsofe.earth import C_LIGHT, ecef_to_geodetic
from navsofe.frames import DCM_LITTON_FROM_GPS, dcm_nav_from_gps
from navsofe.gnss.ephemeris import OMEGA_E_GPS

__all__ = [
    "line_of_sight",
    "elevation_azimuth",
    "visible",
    "sagnac_rotate",
    "sagnac_range_correction",
    "dops",
    "gps_to_litton",
    "litton_to_gps",
]


def line_of_sight(r_rx: ArrayLike, r_sat: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Unit vector from receiver to satellite (..., 3) and the range (...) [m]."""
    d = np.asarray(r_sat, dtype=float) - np.asarray(r_rx, dtype=float)
    rng = np.linalg.norm(d, axis=-1)
    return d / rng[..., None], rng


def elevation_azimuth(r_rx: ArrayLike, r_sat: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Elevation and azimuth of satellites seen from a receiver.

    Geodetic (ellipsoid-normal) local level; azimuth clockwise from north in [0, 2 pi).

    Parameters
    ----------
    r_rx : array_like
        Receiver ECEF position (3,) or (..., 3) [m].
    r_sat : array_like
        Satellite ECEF positions (..., 3) [m].

    Returns
    -------
    tuple of numpy.ndarray
        (elevation, azimuth) [rad], shape (...).
    """
    r_rx = np.asarray(r_rx, dtype=float)
    lat, lon, _ = ecef_to_geodetic(r_rx)
    u, _ = line_of_sight(r_rx, r_sat)
    c = dcm_nav_from_gps(lat, lon)
    enu = np.einsum("...ij,...j->...i", c, u)
    el = np.arcsin(np.clip(enu[..., 2], -1.0, 1.0))
    az = np.mod(np.arctan2(enu[..., 0], enu[..., 1]), 2.0 * np.pi)
    return el, az


def visible(r_rx: ArrayLike, r_sat: ArrayLike, mask_angle: float = np.deg2rad(5.0)) -> np.ndarray:
    """True where the satellite is above the elevation mask [rad] (NaN positions are not visible)."""
    el, _ = elevation_azimuth(r_rx, r_sat)
    return np.nan_to_num(el, nan=-np.pi) > mask_angle


def sagnac_rotate(r_sat: ArrayLike, tau: ArrayLike) -> np.ndarray:
    """Satellite ECEF position at transmission, expressed in the ECEF frame of reception.

    The Earth turns by omega_e tau during the signal travel time tau [s]: r' = R_z(omega_e tau) r
    (IS-GPS-200 §20.3.3.4.3.4, Earth-rotation correction; Kaplan & Hegarty 3rd ed. §2.5.2).
    """
    r = np.asarray(r_sat, dtype=float)
    th = OMEGA_E_GPS * np.asarray(tau, dtype=float)
    c, s = np.cos(th), np.sin(th)
    return np.stack([c * r[..., 0] + s * r[..., 1], -s * r[..., 0] + c * r[..., 1], r[..., 2]], axis=-1)


def sagnac_range_correction(r_rx: ArrayLike, r_sat: ArrayLike) -> np.ndarray:
    """First-order Sagnac range term omega_e (x_s y_r - y_s x_r)/c [m] (RTCA DO-229 A.4.4.10)."""
    r_rx = np.asarray(r_rx, dtype=float)
    r_sat = np.asarray(r_sat, dtype=float)
    return OMEGA_E_GPS * (r_sat[..., 0] * r_rx[..., 1] - r_sat[..., 1] * r_rx[..., 0]) / C_LIGHT


def dops(los: ArrayLike, r_rx: ArrayLike | None = None, weights: ArrayLike | None = None) -> dict[str, float]:
    """Dilution of precision from the receiver-to-satellite unit vectors.

    G = [-los, 1]; Q = (G^T W G)^-1 (W = I unless ``weights``); GDOP = sqrt(tr Q),
    PDOP = sqrt(Q_xx+Q_yy+Q_zz), TDOP = sqrt(Q_tt); with the receiver position ``r_rx`` also
    HDOP and VDOP from Q rotated to east-north-up (Misra & Enge 2nd ed. §6.1.4).

    Parameters
    ----------
    los : array_like
        (n, 3) unit vectors in ECEF.
    r_rx : array_like, optional
        Receiver ECEF position [m] (for HDOP and VDOP).
    weights : array_like, optional
        (n,) measurement weights [1/m^2].

    Returns
    -------
    dict of str to float
        ``gdop``, ``pdop``, ``tdop`` (and ``hdop``, ``vdop``); NaN where fewer than 4
        satellites or the geometry is singular.
    """
    u = np.asarray(los, dtype=float)
    n = u.shape[0]
    out = dict.fromkeys(("gdop", "pdop", "hdop", "vdop", "tdop"), np.nan)
    if n < 4:
        return out
    g = np.hstack([-u, np.ones((n, 1))])
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    try:
        q = np.linalg.inv(g.T @ (g * w[:, None]))
    except np.linalg.LinAlgError:
        return out
    if not np.all(np.isfinite(q)) or np.any(np.diag(q) < 0):
        return out
    out["gdop"] = float(np.sqrt(np.trace(q)))
    out["pdop"] = float(np.sqrt(np.trace(q[:3, :3])))
    out["tdop"] = float(np.sqrt(q[3, 3]))
    if r_rx is not None:
        lat, lon, _ = ecef_to_geodetic(np.asarray(r_rx, dtype=float))
        c = dcm_nav_from_gps(lat, lon)
        qn = c @ q[:3, :3] @ c.T
        out["hdop"] = float(np.sqrt(qn[0, 0] + qn[1, 1]))
        out["vdop"] = float(np.sqrt(qn[2, 2]))
    return out


def gps_to_litton(v: ArrayLike) -> np.ndarray:
    """GPS-ECEF components (..., 3) to Litton-ECEF components: v_l = C_g^l v_g (seed §2.2.1)."""
    return np.einsum("ij,...j->...i", DCM_LITTON_FROM_GPS, np.asarray(v, dtype=float))


def litton_to_gps(v: ArrayLike) -> np.ndarray:
    """Litton-ECEF components (..., 3) to GPS-ECEF components."""
    return np.einsum("ji,...j->...i", DCM_LITTON_FROM_GPS, np.asarray(v, dtype=float))
