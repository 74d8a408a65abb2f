"""Generic IMU error model for MEMS and tactical inertial sensors (Groves 2013 §4.4, §14.2.6).

Each sensor triad (gyros, accelerometers) has, per axis and in the body frame,

    measured = (1 + s) true + b + w,      w white with PSD N^2 (ARW for gyros, VRW for accels),

with the bias b either a random walk (b' = w_b, PSD K^2) or a first-order Gauss–Markov process
(b' = -b / tau + w_b, PSD 2 sigma_m^2 / tau, steady-state sigma sigma_m), and the scale factor s
a random constant of standard deviation sigma_s (a filter state only when sigma_s > 0).

Values come from a data sheet (the TOML ``[imu]`` table, quantities with units, e.g.
``gyro_noise = "0.0038 deg/s/sqrt(Hz)"``) or from an Allan-variance fit of a static segment
(:func:`model_from_allan`): N from the -1/2 slope, the bias as Gauss–Markov with sigma_m = B
(bias instability) and tau at the Allan minimum, or a random walk K from the +1/2 slope.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from navsofe.ins.allan import AllanFit, allan_deviation, fit_allan

__all__ = ["TriadModel", "ImuErrorModel", "model_from_allan", "allan_static"]


@dataclass
class TriadModel:
    """Error model of one sensor triad (SI: rad/s or m/s^2 for rate-like quantities).

    ``noise_density`` N [unit/sqrt(Hz)], one value or one per axis (3,); ``bias_sigma`` initial 1-sigma of the residual bias;
    ``bias_model`` "random_walk" (PSD ``bias_rw``^2, K in unit/s/sqrt(Hz)) or "markov"
    (steady-state ``bias_markov_sigma``, correlation time ``bias_tau`` [s]);
    ``scale_sigma`` 1-sigma of the scale-factor error (0: not estimated).
    """

    noise_density: float | np.ndarray
    bias_sigma: float
    bias_model: str = "random_walk"
    bias_rw: float = 0.0
    bias_markov_sigma: float = 0.0
    bias_tau: float = float("inf")
    scale_sigma: float = 0.0

    def __post_init__(self) -> None:
        if self.bias_model not in ("random_walk", "markov"):
            raise ValueError(f"bias_model must be 'random_walk' or 'markov', got {self.bias_model!r}")
        if self.bias_model == "markov" and not (0 < self.bias_tau < float("inf")):
            raise ValueError("a Markov bias needs a finite positive bias_tau")

    def bias_dynamics(self) -> tuple[float, float]:
        """(F_bb, q): b' = F_bb b + w with E[w w] = q delta (Groves eqs 14.84-14.87)."""
        if self.bias_model == "markov":
            return -1.0 / self.bias_tau, 2.0 * self.bias_markov_sigma**2 / self.bias_tau
        return 0.0, self.bias_rw**2


@dataclass
class ImuErrorModel:
    """Gyro and accelerometer triad models, plus an optional name and provenance note."""

    gyro: TriadModel
    accel: TriadModel
    name: str = "imu"
    source: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def scale_factors(self) -> bool:
        return self.gyro.scale_sigma > 0 or self.accel.scale_sigma > 0


def allan_static(gyro: np.ndarray, accel: np.ndarray, fs: float) -> tuple[AllanFit, AllanFit, dict]:
    """Allan deviation and noise fit of a static segment (gyro [rad/s], accel [m/s^2], (N, 3)).

    The three axes are fitted separately; the returned fits are for the axis-averaged Allan
    variance (the filter uses one value per triad), and ``per_axis`` holds the axis fits.
    """
    out = []
    per_axis = {}
    for name, y in (("gyro", gyro), ("accel", accel)):
        y = np.asarray(y, dtype=float)
        taus, ad = allan_deviation(y - y.mean(axis=0), fs)
        per_axis[name] = [fit_allan(taus, ad[:, i], len(y), fs) for i in range(y.shape[1])]
        out.append(fit_allan(taus, np.sqrt(np.mean(ad**2, axis=1)), len(y), fs))
    return out[0], out[1], per_axis


def model_from_allan(gyro_fit: AllanFit, accel_fit: AllanFit, base: ImuErrorModel | None = None,
                     bias: str = "keep") -> ImuErrorModel:
    """An ImuErrorModel whose white-noise densities come from Allan fits.

    ``bias``: "keep" the bias processes of ``base`` (a static segment of tens of seconds
    cannot resolve bias instability); "markov" sigma_m = B, tau = tau at the Allan minimum;
    "random_walk" K from the +1/2 slope.
    """
    if base is None:
        base = ImuErrorModel(TriadModel(gyro_fit.white, 10 * gyro_fit.bias_instability),
                             TriadModel(accel_fit.white, 10 * accel_fit.bias_instability))
    tri = []
    for fit, t in ((gyro_fit, base.gyro), (accel_fit, base.accel)):
        t = replace(t, noise_density=fit.white)
        if bias == "markov":
            t = replace(t, bias_model="markov", bias_markov_sigma=fit.bias_instability, bias_tau=fit.tau_min)
        elif bias == "random_walk":
            t = replace(t, bias_model="random_walk", bias_rw=fit.rate_random_walk)
        tri.append(t)
    return ImuErrorModel(tri[0], tri[1], base.name, (base.source + "; white noise from Allan fit").strip("; "))
