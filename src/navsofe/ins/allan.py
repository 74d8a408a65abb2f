"""Allan deviation of inertial sensor data and a fit of its noise terms.

Overlapping Allan variance of a rate signal y sampled at f_s (IEEE Std 952-1997, Annex C;
El-Sheimy, Hou & Niu 2008): with the integrated signal theta_k = sum_{i<k} y_i / f_s and the
cluster time tau = m / f_s,

    sigma^2(tau) = 1 / (2 tau^2 (N - 2m)) * sum_k (theta_{k+2m} - 2 theta_{k+m} + theta_k)^2.

For the terms of the IEEE noise model (gyro units; accelerometers alike, with m/s^2 for rad/s):

* angle (velocity) random walk, PSD N^2:       sigma^2 = N^2 / tau          (slope -1/2)
* bias instability (flicker), coefficient B:    sigma^2 = (2 ln 2 / pi) B^2 (flat, 0.664 B)
* rate random walk, PSD K^2 / (2 pi f)^2:       sigma^2 = K^2 tau / 3         (slope +1/2)

:func:`fit_allan` fits these three to the measured curve by non-negative least squares on
sigma^2 with relative weights (each point's error is proportional to sigma^2, with the
confidence of an Allan variance estimate at tau falling as sqrt(tau f_s/N)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls

__all__ = ["allan_deviation", "AllanFit", "fit_allan", "log_taus"]

#: sigma(tau) at the flicker floor is sqrt(2 ln 2 / pi) B = 0.664 B
FLICKER = float(np.sqrt(2.0 * np.log(2.0) / np.pi))


def log_taus(n: int, fs: float, points_per_decade: int = 10, max_fraction: float = 0.25) -> np.ndarray:
    """Cluster times from 1/f_s to max_fraction of the record, log spaced (unique integer m)."""
    m_max = max(1, int(n * max_fraction))
    m = np.unique(np.round(np.logspace(0, np.log10(m_max), max(2, int(np.log10(m_max) * points_per_decade) + 1))))
    return m.astype(int) / fs


def allan_deviation(y: np.ndarray, fs: float, taus: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation of rate samples y (N,) or (N, k) at f_s [Hz].

    Returns (tau [s], adev) with adev of shape (len(tau),) or (len(tau), k), in the units of y.
    """
    y = np.asarray(y, dtype=float)
    one = y.ndim == 1
    if one:
        y = y[:, None]
    n = len(y)
    if taus is None:
        taus = log_taus(n, fs)
    m_all = np.round(np.asarray(taus) * fs).astype(int)
    keep = (m_all >= 1) & (2 * m_all < n)
    m_all = np.unique(m_all[keep])
    theta = np.concatenate([np.zeros((1, y.shape[1])), np.cumsum(y, axis=0)]) / fs
    out = np.empty((len(m_all), y.shape[1]))
    for i, m in enumerate(m_all):
        d = theta[2 * m:] - 2.0 * theta[m:-m] + theta[:-2 * m]
        tau = m / fs
        out[i] = np.sqrt(np.sum(d * d, axis=0) / (2.0 * tau * tau * (n - 2 * m)))
    t = m_all / fs
    return t, (out[:, 0] if one else out)


@dataclass
class AllanFit:
    """Noise terms fitted to an Allan deviation curve (units of the rate signal y).

    ``white`` N [y/sqrt(Hz)] (ARW or VRW), ``bias_instability`` B [y], ``rate_random_walk``
    K [y*sqrt(Hz)/s] (i.e. y/s/sqrt(Hz)), and ``tau_min`` the cluster time of the curve's
    minimum (a first-order Markov correlation time for the bias, when used as one).
    """

    white: float
    bias_instability: float
    rate_random_walk: float
    tau_min: float
    taus: np.ndarray
    adev: np.ndarray

    def model(self, tau: np.ndarray) -> np.ndarray:
        """sigma(tau) of the fitted terms."""
        tau = np.asarray(tau, dtype=float)
        return np.sqrt(self.white**2 / tau + (FLICKER * self.bias_instability) ** 2
                       + self.rate_random_walk**2 * tau / 3.0)


def fit_allan(taus: np.ndarray, adev: np.ndarray, n: int | None = None, fs: float | None = None) -> AllanFit:
    """Fit N, B, K (module docstring) to one Allan deviation curve by weighted NNLS on sigma^2.

    With the record length n and rate fs the weights include the number of independent
    clusters, (n / m) ~ the inverse relative variance of each sigma^2 estimate (IEEE Std
    952-1997 Annex C).

    Parameters
    ----------
    taus : numpy.ndarray
        Cluster times [s].
    adev : numpy.ndarray
        Allan deviation at ``taus`` [units of the rate signal y].
    n : int, optional
        Samples in the record.
    fs : float, optional
        Sample rate [Hz].

    Returns
    -------
    AllanFit
        White noise N [y/sqrt(Hz)], bias instability B [y], rate random walk K [y/s/sqrt(Hz)]
        and the cluster time of the curve's minimum [s].
    """
    taus = np.asarray(taus, dtype=float)
    adev = np.asarray(adev, dtype=float)
    var = adev**2
    A = np.stack([1.0 / taus, np.full_like(taus, FLICKER**2), taus / 3.0], axis=1)
    w = 1.0 / var
    if n is not None and fs is not None:
        w = w * np.sqrt(np.maximum(n / (taus * fs) - 1.0, 1.0))
    coef, _ = nnls(A * w[:, None], var * w)
    n_w, b2, k2 = coef
    return AllanFit(float(np.sqrt(n_w)), float(np.sqrt(b2)), float(np.sqrt(k2)),
                    float(taus[int(np.argmin(adev))]), taus, adev)
