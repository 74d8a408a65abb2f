"""Odometer (wheel-speed) aiding of the INS filter: forward speed with an optional scale factor.

The odometer measures the forward speed of its wheel point (lever arm l^b from the IMU, body
forward-right-down) times an unknown scale error k (tyre radius, calibration):

    z = (1 + k) v_x^w + w,     v^w = C_n^b v^n + omega_nb^b x l^b,     w ~ N(0, sigma^2).

With the errors of :mod:`navsofe.ins.errorstate` (v_hat = v + dv, C_hat_b^n = (I + [psi x]) C_b^n,
so v_hat^b = v^b + C_n^b dv + C_n^b [v^n x] psi) and the scale-factor state dk = k - k_hat
(feedback k_hat <- k_hat + dk), the residual y = z - (1 + k_hat) v_hat_x^w has

    H = [0, -(1 + k_hat) (C_n^b)_x, -(1 + k_hat) (C_n^b [v_hat^n x])_x, 0 ..., v_hat_x^w (at dk)]

(the lever term's attitude Jacobian neglected; Groves 2013 §16.3.4 odometers, Shin 2005
§4.4). Without the scale-factor state the same row without its last column applies to k = 0.
The odometer is read at each filter epoch (the GNSS epochs, withheld ones included),
interpolated linearly between its samples; an epoch farther than ``max_gap`` from an
odometer sample on either side gets no update. The non-holonomic constraint
(:class:`navsofe.ins.aiding.Nhc`) is the lateral and vertical complement, enabled on its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from navsofe.ins import point

__all__ = ["Odometer"]


@dataclass
class Odometer:
    """The odometer aiding source (module docstring).

    ``t`` (m,) [s, engine time] and ``speed`` (m,) [m/s] the samples; ``sigma`` [m/s];
    ``lever`` the wheel point in body axes [m]; ``scale0`` the initial k_hat [1] (the state's
    nominal value, kept here: the engine's NavState has no place for it); ``max_gap`` [s];
    ``gate`` [sigma] or None.
    """

    t: np.ndarray
    speed: np.ndarray
    sigma: float
    lever: np.ndarray = field(default_factory=lambda: np.zeros(3))
    scale0: float = 0.0
    max_gap: float = 0.5
    gate: float | None = None
    #: k_hat now, and (t, k_hat after the feedback) of each epoch that changed it
    scale: float = field(init=False)
    history: list = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        self.speed = np.asarray(self.speed, dtype=float)
        self.scale = float(self.scale0)

    def speed_at(self, t: float) -> float | None:
        """The odometer speed interpolated at t, or None outside the samples or in a gap."""
        i = int(np.searchsorted(self.t, t, side="right"))
        if i == 0 or i > len(self.t) or (i == len(self.t) and self.t[-1] < t - 1e-9):
            return None
        if i == len(self.t):
            return float(self.speed[-1])
        t0, t1 = self.t[i - 1], self.t[i]
        if t - t0 > self.max_gap or t1 - t > self.max_gap:
            return None
        w = (t - t0) / (t1 - t0)
        return float(self.speed[i - 1] + w * (self.speed[i] - self.speed[i - 1]))

    def apply(self, eng, t: float) -> None:
        z = self.speed_at(t)
        if z is None:
            return
        nav = eng.nav
        lay = eng.layout
        c_nb = nav.c_bn.T
        v = nav.vel_n
        w_nb = eng.omega_b - c_nb @ point.earth_rate_plus_transport(nav.lat, nav.alt, v)
        vx = float(c_nb[0] @ v + np.cross(w_nb, self.lever)[0])
        g = 1.0 + self.scale
        H = np.zeros((1, lay.n))
        H[0, 3:6] = -g * c_nb[0]
        H[0, 6:9] = -g * (c_nb @ point.skew(v))[0]
        if lay.odometer:
            H[0, lay.odo] = vx
        eng.update("odometer", ["x"], H, np.array([z - g * vx]), np.array([[self.sigma**2]]), self.gate)

    def feedback(self, x: np.ndarray, eng) -> None:
        """k_hat <- k_hat + dk (the engine calls this with each epoch's estimate)."""
        if eng.layout.odometer and x[eng.layout.odo] != 0.0:
            self.scale += float(x[eng.layout.odo])
            self.history.append((float(eng.nav.t), self.scale))

    def scale_at(self, t: np.ndarray, before: bool = False) -> np.ndarray:
        """k_hat at the epochs ``t`` [s]: after their own feedback, or ``before`` it."""
        t = np.asarray(t, dtype=float)
        if not self.history:
            return np.full(t.shape, self.scale0)
        ht, hk = (np.array(v) for v in zip(*self.history, strict=True))
        i = np.searchsorted(ht, t - 1e-9 if before else t + 1e-9, side="left" if before else "right") - 1
        return np.where(i >= 0, hk[np.maximum(i, 0)], self.scale0)
