"""Elevation-dependent error sigmas of a GPS channel: ionosphere, troposphere, code multipath
(docs/gps-ins.md §11–§12).

Each error is a first-order Markov state per channel, the *zenith-equivalent* value z_k
(stationary σ_z, time constant τ), seen in the pseudorange through the channel's elevation E:

    slant error = g(E) z_k,   σ_slant(E) = g(E) σ_z,   E[s(t1) s(t2)] = g(E1) g(E2) σ_z² e^{−|t1−t2|/τ}

with g the mapping function of the error (g(90°) = 1):

* ionosphere: the thin-shell obliquity factor F_pp(E) = [1 − (R_e cos E/(R_e + h_I))²]^{−1/2},
  h_I = 350 km, R_e = 6378.1363 km (RTCA DO-229, the single-frequency ionospheric model; also
  Klobuchar's shell). The residual of a single-frequency user after the broadcast (Klobuchar)
  correction has the vertical σ of DO-229, τ_vert = 9 m for a geomagnetic latitude
  |φ_m| ≤ 20°, 4.5 m for 20° < |φ_m| ≤ 55°, 6 m beyond (:func:`klobuchar_residual_sigma`);
* troposphere: Black & Eisner (1984), m(E) = 1.001/√(0.002001 + sin²E) (the mapping of the
  DO-229 tropospheric residual σ_tropo = 0.12 m · m(E)), or the Niell (1996) wet mapping
  (:func:`navsofe.gnss.atmosphere.niell_mapping`);
* code multipath: the DO-229 airborne multipath σ_mp(E) = 0.13 m + 0.53 m · e^{−E/10°};
  g(E) = σ_mp(E)/σ_mp(90°), σ_z = σ_mp(90°).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

#: Earth radius [m] and ionospheric shell height [m] of the obliquity factor (DO-229)
RE_SHELL = 6378136.3
IONO_SHELL_HEIGHT = 350e3
#: DO-229 vertical ionospheric residual after the Klobuchar correction [m], by |φ_m| band
KLOBUCHAR_TAU_VERT = ((np.deg2rad(20.0), 9.0), (np.deg2rad(55.0), 4.5), (np.pi / 2, 6.0))
#: DO-229 residual zenith tropospheric delay sigma [m]
TROPO_SIGMA_ZENITH = 0.12
#: DO-229 airborne multipath: a + b e^{-E/E0}
MULTIPATH_A, MULTIPATH_B, MULTIPATH_E0 = 0.13, 0.53, np.deg2rad(10.0)


def iono_obliquity(el: ArrayLike, shell_height: float = IONO_SHELL_HEIGHT) -> np.ndarray:
    """Thin-shell obliquity factor F_pp(E) = [1 − (R_e cos E/(R_e + h_I))²]^{−1/2} (E in rad)."""
    c = RE_SHELL * np.cos(np.asarray(el, dtype=float)) / (RE_SHELL + shell_height)
    return 1.0 / np.sqrt(1.0 - c * c)


def geomagnetic_latitude(lat: float, lon: float) -> float:
    """Geomagnetic latitude [rad] of the IS-GPS-200 ionospheric model, φ_m = φ + 0.064 cos(λ − 1.617)
    in semicircles (evaluated at the receiver)."""
    return float(np.pi * (lat / np.pi + 0.064 * np.cos(np.pi * (lon / np.pi - 1.617))))


def klobuchar_residual_sigma(lat: float, lon: float) -> float:
    """DO-229 vertical σ [m] of the ionospheric delay left after the broadcast (Klobuchar)
    correction, for the receiver's geomagnetic latitude band."""
    pm = abs(geomagnetic_latitude(lat, lon))
    for edge, sigma in KLOBUCHAR_TAU_VERT:
        if pm <= edge:
            return sigma
    return KLOBUCHAR_TAU_VERT[-1][1]


def black_eisner(el: ArrayLike) -> np.ndarray:
    """Black & Eisner (1984) tropospheric mapping m(E) = 1.001/√(0.002001 + sin²E)."""
    s = np.sin(np.asarray(el, dtype=float))
    return 1.001 / np.sqrt(0.002001 + s * s)


def multipath_sigma(el: ArrayLike) -> np.ndarray:
    """DO-229 airborne code multipath σ_mp(E) = 0.13 + 0.53 e^{−E/10°} [m]."""
    return MULTIPATH_A + MULTIPATH_B * np.exp(-np.asarray(el, dtype=float) / MULTIPATH_E0)


def multipath_mapping(el: ArrayLike) -> np.ndarray:
    """σ_mp(E)/σ_mp(90°): the multipath state's mapping (zenith-equivalent state)."""
    return multipath_sigma(el) / multipath_sigma(np.pi / 2)
