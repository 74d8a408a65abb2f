"""Single-frequency atmospheric delay models: Klobuchar ionosphere and Saastamoinen troposphere.

* Ionosphere: the GPS broadcast (Klobuchar) model, IS-GPS-200N §20.3.3.5.2.5 and Figure 20-4,
  with the eight ``ion_alpha``/``ion_beta`` coefficients of the navigation message (RINEX
  header ION ALPHA/ION BETA). Returns the L1 group delay in metres (scale by (f1/f)^2 for
  another frequency).
* Troposphere: Saastamoinen zenith delays -- hydrostatic in the Davis et al. (1985) form
  ``ZHD = 0.0022768 P / (1 - 0.00266 cos 2phi - 0.28e-6 h)``, wet
  ``ZWD = 0.002277 (1255/T + 0.05) e`` (Saastamoinen 1972) -- mapped with the Niell (1996)
  hydrostatic and wet mapping functions (J. Geophys. Res. 101(B2), Table 3, with the height
  correction). Surface meteorology from the caller or a standard atmosphere
  (``P = 1013.25 (1 - 2.2557e-5 h)^5.2568`` hPa, ``T = 15 - 6.5e-3 h`` deg C, 50 % RH;
  Berg 1948 as used by RTKLIB); water-vapour pressure by the Magnus-Tetens formula.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from navsofe.earth import C_LIGHT

__all__ = [
    "klobuchar_delay",
    "standard_atmosphere",
    "saastamoinen_zenith",
    "niell_mapping",
    "tropo_delay",
]


def klobuchar_delay(alpha: ArrayLike, beta: ArrayLike, lat: float, lon: float, el: ArrayLike,
                    az: ArrayLike, t_gps: float) -> np.ndarray:
    """Klobuchar L1 ionospheric group delay (IS-GPS-200 §20.3.3.5.2.5).

    Parameters
    ----------
    alpha, beta : array_like
        The four broadcast coefficients each (s, s/semicircle^n).
    lat, lon : float
        Geodetic receiver position [rad].
    el, az : array_like
        Satellite elevation and azimuth [rad].
    t_gps : float
        Receiver GPS time [s since the GPS epoch] (only its time of day is used).

    Returns
    -------
    numpy.ndarray
        The slant delay [m], shape of ``el``.
    """
    a = np.asarray(alpha, dtype=float)
    b = np.asarray(beta, dtype=float)
    e = np.asarray(el, dtype=float) / np.pi  # semicircles
    az = np.asarray(az, dtype=float)
    phi_u = lat / np.pi
    lam_u = lon / np.pi
    psi = 0.0137 / (e + 0.11) - 0.022
    phi_i = np.clip(phi_u + psi * np.cos(az), -0.416, 0.416)
    lam_i = lam_u + psi * np.sin(az) / np.cos(phi_i * np.pi)
    phi_m = phi_i + 0.064 * np.cos((lam_i - 1.617) * np.pi)
    t = np.mod(4.32e4 * lam_i + np.mod(t_gps, 86400.0), 86400.0)
    f = 1.0 + 16.0 * (0.53 - e) ** 3
    per = b[0] + b[1] * phi_m + b[2] * phi_m**2 + b[3] * phi_m**3
    per = np.maximum(per, 72000.0)
    amp = a[0] + a[1] * phi_m + a[2] * phi_m**2 + a[3] * phi_m**3
    amp = np.maximum(amp, 0.0)
    x = 2.0 * np.pi * (t - 50400.0) / per
    delay = np.where(np.abs(x) < 1.57, f * (5e-9 + amp * (1.0 - x**2 / 2.0 + x**4 / 24.0)), f * 5e-9)
    return C_LIGHT * delay


def standard_atmosphere(height: float, rh: float = 50.0) -> tuple[float, float, float]:
    """(temperature [deg C], pressure [hPa], relative humidity [%]) of a standard atmosphere at ``height`` [m]."""
    h = float(np.clip(height, -500.0, 11000.0))
    p = 1013.25 * (1.0 - 2.2557e-5 * h) ** 5.2568
    t = 15.0 - 6.5e-3 * h
    return t, p, rh


def saastamoinen_zenith(temp_c: float, pressure: float, rh: float, lat: float, height: float) -> tuple[float, float]:
    """Zenith hydrostatic and wet delays [m] from surface temperature [deg C], pressure [hPa], RH [%]."""
    t_k = temp_c + 273.15
    e = rh / 100.0 * 6.1078 * np.exp(17.27 * temp_c / (temp_c + 237.3))  # hPa (Magnus-Tetens)
    zhd = 0.0022768 * pressure / (1.0 - 0.00266 * np.cos(2.0 * lat) - 0.28e-6 * height)
    zwd = 0.002277 * (1255.0 / t_k + 0.05) * e
    return float(zhd), float(zwd)


# Niell (1996) Table 3: latitudes 15, 30, 45, 60, 75 deg
_NIELL_LAT = np.array([15.0, 30.0, 45.0, 60.0, 75.0])
_NIELL_H_AVG = np.array([
    [1.2769934e-3, 1.2683230e-3, 1.2465397e-3, 1.2196049e-3, 1.2045996e-3],
    [2.9153695e-3, 2.9152299e-3, 2.9288445e-3, 2.9022565e-3, 2.9024912e-3],
    [62.610505e-3, 62.837393e-3, 63.721774e-3, 63.824265e-3, 64.258455e-3],
])
_NIELL_H_AMP = np.array([
    [0.0, 1.2709626e-5, 2.6523662e-5, 3.4000452e-5, 4.1202191e-5],
    [0.0, 2.1414979e-5, 3.0160779e-5, 7.2562722e-5, 11.723375e-5],
    [0.0, 9.0128400e-5, 4.3497037e-5, 84.795348e-5, 170.37206e-5],
])
_NIELL_HT = (2.53e-5, 5.49e-3, 1.14e-3)
_NIELL_W = np.array([
    [5.8021897e-4, 5.6794847e-4, 5.8118019e-4, 5.9727542e-4, 6.1641693e-4],
    [1.4275268e-3, 1.5138625e-3, 1.4572752e-3, 1.5007428e-3, 1.7599082e-3],
    [4.3472961e-2, 4.6729510e-2, 4.3908931e-2, 4.4626982e-2, 5.4736038e-2],
])


def _marini(s: np.ndarray, a: float, b: float, c: float) -> np.ndarray:
    """Continued-fraction mapping (Marini 1972, normalised to 1 at zenith)."""
    return (1.0 + a / (1.0 + b / (1.0 + c))) / (s + a / (s + b / (s + c)))


def niell_mapping(el: ArrayLike, lat: float, height: float, doy: float) -> tuple[np.ndarray, np.ndarray]:
    """Niell hydrostatic and wet mapping functions at elevation ``el`` [rad].

    ``lat`` geodetic latitude [rad], ``height`` [m], ``doy`` day of year (fractional). The
    seasonal term peaks at doy 28 in the northern hemisphere; half a year later in the southern.
    """
    s = np.sin(np.maximum(np.asarray(el, dtype=float), np.deg2rad(1.0)))
    la = abs(np.rad2deg(lat))
    t0 = 28.0 if lat >= 0 else 28.0 + 365.25 / 2.0
    cosd = np.cos(2.0 * np.pi * (doy - t0) / 365.25)

    def interp(tab: np.ndarray) -> np.ndarray:
        return np.array([np.interp(la, _NIELL_LAT, row) for row in tab])

    ah, bh, ch = interp(_NIELL_H_AVG) - interp(_NIELL_H_AMP) * cosd
    mh = _marini(s, ah, bh, ch)
    mh = mh + (1.0 / s - _marini(s, *_NIELL_HT)) * height * 1e-3
    aw, bw, cw = interp(_NIELL_W)
    mw = _marini(s, aw, bw, cw)
    return mh, mw


def tropo_delay(el: ArrayLike, lat: float, height: float, doy: float,
                met: tuple[float, float, float] | None = None) -> np.ndarray:
    """Slant tropospheric delay: Saastamoinen zenith delays x Niell mapping.

    Parameters
    ----------
    el : array_like
        Satellite elevation [rad].
    lat : float
        Geodetic receiver latitude [rad].
    height : float
        Receiver height [m].
    doy : float
        Day of year (Niell's seasonal term).
    met : tuple of float, optional
        (temperature deg C, pressure hPa, RH %) at the receiver; default the standard
        atmosphere at ``height``.

    Returns
    -------
    numpy.ndarray
        The slant delay [m], shape of ``el``.
    """
    t_c, p, rh = met if met is not None else standard_atmosphere(height)
    zhd, zwd = saastamoinen_zenith(t_c, p, rh, lat, height)
    mh, mw = niell_mapping(el, lat, height, doy)
    return zhd * mh + zwd * mw
