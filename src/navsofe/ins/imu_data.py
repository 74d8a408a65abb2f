"""IMU samples as integrable signals: increments over any interval, static detection.

Raw MEMS logs come as rate samples (omega_i, f_i) at irregular times t_i (the rtklibexplorer
logs tick at 8-11 ms). Between samples the rates are taken as linear in time, so the
integrals Theta(t) = int omega dt and V(t) = int f dt are piecewise quadratic and exact for
that model: on [t_i, t_i+1], with s = t - t_i and h = t_i+1 - t_i,

    Theta(t) = Theta_i + omega_i s + (omega_i+1 - omega_i) s^2 / (2 h).

Increments over [a, b] are Theta(b) - Theta(a). The filter asks for increments on intervals
that end exactly at each GNSS epoch, so measurements are applied at their own time without
interpolating the navigation solution. (The coning and sculling corrections of the strapdown
work on these body-frame increments as usual.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import xarray as xr

__all__ = ["ImuData", "static_mask"]


@dataclass
class ImuData:
    """Rate samples in the body frame: times t [s] (N,), gyro [rad/s] and accel [m/s^2] (N, 3)."""

    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    #: IMU samples read so far by the methods below and the filter's compiled propagation (a
    #: work count: the recorded-data path must read each sample a bounded number of times)
    work: int = field(default=0, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # writable C-contiguous float64: the layout the compiled filter kernels take
        self.t = np.require(self.t, np.float64, ("C", "W"))
        if np.any(np.diff(self.t) <= 0):
            raise ValueError("IMU times must increase")
        self.gyro = np.require(self.gyro, np.float64, ("C", "W"))
        self.accel = np.require(self.accel, np.float64, ("C", "W"))
        self._cum_g = self._cumulative(self.gyro)
        self._cum_a = self._cumulative(self.accel)
        self._moments: tuple[np.ndarray, ...] | None = None

    @property
    def cum_gyro(self) -> np.ndarray:
        """Theta at the samples: the trapezoid integral of the gyro rates (N, 3) [rad]."""
        return self._cum_g

    @property
    def cum_accel(self) -> np.ndarray:
        """V at the samples: the trapezoid integral of the specific force (N, 3) [m/s]."""
        return self._cum_a

    def moments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Cumulative sums (N+1, 3) of gyro, gyro^2, accel, accel^2 from 0 (for windowed
        means and variances; computed once)."""
        if self._moments is None:
            self.work += len(self.t)
            z = np.zeros((1, 3))
            self._moments = tuple(np.concatenate([z, np.cumsum(y, axis=0)])
                                  for y in (self.gyro, self.gyro**2, self.accel, self.accel**2))
        return self._moments

    @classmethod
    def from_dataset(cls, ds: xr.Dataset, c_sb: np.ndarray, t_ref: float = 0.0) -> ImuData:
        """From :func:`navsofe.io.imu_log.read_imu_log` output, rotated to body axes by C_s^b;
        times are ``t_gps - t_ref``."""
        return cls(ds["t_gps"].values - t_ref, ds["gyro"].values @ c_sb.T, ds["accel"].values @ c_sb.T)

    def _cumulative(self, y: np.ndarray) -> np.ndarray:
        self.work += len(self.t)
        h = np.diff(self.t)[:, None]
        return np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (y[:-1] + y[1:]) * h, axis=0)])

    @property
    def rate(self) -> float:
        """Mean sample rate [Hz]."""
        return (len(self.t) - 1) / (self.t[-1] - self.t[0])

    def _integral(self, cum: np.ndarray, y: np.ndarray, times: np.ndarray) -> np.ndarray:
        times = np.asarray(times, dtype=float)
        self.work += 2 * times.size
        i = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, len(self.t) - 2)
        h = (self.t[i + 1] - self.t[i])[:, None]
        s = (times - self.t[i])[:, None]
        return cum[i] + y[i] * s + (y[i + 1] - y[i]) * s * s / (2.0 * h)

    def increments(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(dtheta, dv) over the intervals between successive ``times`` (len(times)-1, 3)."""
        th = self._integral(self._cum_g, self.gyro, times)
        v = self._integral(self._cum_a, self.accel, times)
        return np.diff(th, axis=0), np.diff(v, axis=0)

    def window(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
        """Samples (gyro, accel) with t0 <= t < t1."""
        i0, i1 = np.searchsorted(self.t, [t0, t1])
        self.work += int(i1 - i0)
        return self.gyro[i0:i1], self.accel[i0:i1]


def static_mask(imu: ImuData, times: np.ndarray, window: float, gyro_std: float, accel_std: float) -> np.ndarray:
    """True where the IMU is at rest: over ``window`` seconds ending at each time, the standard
    deviation of every gyro axis is below ``gyro_std`` [rad/s] and of every accelerometer axis
    below ``accel_std`` [m/s^2] (a moving-variance detector, Groves §15.3.3). Vehicle vibration
    at rest (engine running) sets the thresholds, see docs/real-data.md."""
    out = np.zeros(len(times), dtype=bool)
    cg, cg2, ca, ca2 = imu.moments()
    imu.work += 2 * np.size(times)
    i1 = np.searchsorted(imu.t, times, side="right")
    i0 = np.searchsorted(imu.t, np.asarray(times) - window, side="left")
    n = i1 - i0
    ok = n >= 5
    nn = np.maximum(n, 1)[:, None]
    vg = (cg2[i1] - cg2[i0]) / nn - ((cg[i1] - cg[i0]) / nn) ** 2
    va = (ca2[i1] - ca2[i0]) / nn - ((ca[i1] - ca[i0]) / nn) ** 2
    out[ok] = (np.all(np.sqrt(np.maximum(vg, 0)) < gyro_std, axis=1) & np.all(np.sqrt(np.maximum(va, 0)) < accel_std, axis=1))[ok]
    return out
