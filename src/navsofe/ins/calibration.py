"""Noise calibration from a filter's own innovations (no reference, no outages).

The filter claims that its innovations nu_i (scalar, sequential updates) are white, zero-mean
and Gaussian with the variances sigma_i^2 it predicts. For parameters theta of the model the
log-likelihood of the innovation sequence (the prediction-error decomposition, Schweppe 1965;
Mehra 1970) is

    ln L(theta) = -1/2 sum_i [ ln(2 pi sigma_i(theta)^2) + nu_i(theta)^2 / sigma_i(theta)^2 ],

summed over the GNSS position and velocity innovations of one run with all GNSS. Two kinds of
parameter are calibrated here, in this order:

1. **Velocity latency** tau: a GNSS velocity tagged t that is really the velocity at t - tau gives
   innovations nu_v = v(t - tau) - v(t) ~= -tau a(t), correlated with the acceleration a. Optimal
   innovations are uncorrelated with the data, so tau is the fixed point of the least-squares
   regression of the velocity innovations on the acceleration of the solution,

       d_tau = -sum_i a_i . nu_i / sum_i |a_i|^2,   tau <- tau + d_tau     (horizontal axes),

   iterated until |d_tau| < ``latency_tol``.
2. **Noise scales** s = (s_g, s_a[, s_r]): the gyro and accelerometer white-noise densities are
   N = s * u with a fixed per-axis shape u (the static segment's Allan fit); optionally the GNSS
   measurement covariances are R_i = s_r^2 R_i,file (the receiver's own position and velocity
   sigma, ``[gnss] sigma_scale``). s maximises ln L by Nelder-Mead in ln s (the filter is re-run
   for every trial), so Q and R are estimated jointly: sigma_i(theta)^2 = H P^-(s_g, s_a, s_r) H^T
   + s_r^2 R_i,file.

Nothing here looks at a reference trajectory or at simulated outages: the evaluation of those
stays blind to the calibration.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import xarray as xr
from scipy.optimize import minimize

from navsofe.ins.pipeline import ProcessInput, process, static_allan
from navsofe.ins.settings import ProcessSettings

__all__ = ["innovation_nll", "normalised_rms", "latency_from_innovations", "NoiseCalibration",
           "calibrate_innovations", "calibrate_process_noise", "GNSS_KINDS"]

GNSS_KINDS = ("gnss_pos", "gnss_vel")


def _select(ds: xr.Dataset, kinds: tuple[str, ...]) -> np.ndarray:
    m = np.isin(ds["innov_kind"].values, kinds)
    return m & (ds["innov_accepted"].values != 0)


def innovation_nll(ds: xr.Dataset, kinds: tuple[str, ...] = GNSS_KINDS) -> float:
    """-ln L: 1/2 sum [ln(2 pi sigma^2) + nu^2 / sigma^2] over the accepted innovations of ``kinds``."""
    m = _select(ds, kinds)
    v = ds["innov_value"].values[m]
    s2 = ds["innov_sigma"].values[m] ** 2
    return float(0.5 * np.sum(np.log(2.0 * np.pi * s2) + v * v / s2))


def normalised_rms(ds: xr.Dataset, kind: str) -> float:
    """sqrt(mean((nu / sigma)^2)) over all innovations of one kind (1 when consistent)."""
    m = ds["innov_kind"].values == kind
    z = ds["innov_value"].values[m] / ds["innov_sigma"].values[m]
    return float(np.sqrt(np.mean(z**2))) if m.any() else float("nan")


def latency_from_innovations(ds: xr.Dataset, kind: str = "gnss_vel") -> float:
    """Least-squares d_tau [s] of the velocity innovations on the solution's acceleration (module docstring).

    The acceleration is the central difference of the forward solution's ENU velocity at its
    epochs, interpolated to the innovation times; east and north components are used.
    """
    t = ds["t"].values
    acc = [np.gradient(ds[f"vel_{c}"].values, t) for c in ("east", "north")]
    num = den = 0.0
    for comp, a in zip(("E", "N"), acc, strict=True):
        m = (ds["innov_kind"].values == kind) & (ds["innov_component"].values == comp)
        m &= ds["innov_accepted"].values != 0
        ai = np.interp(ds["innov_t"].values[m], t, a)
        num += float(np.sum(ai * ds["innov_value"].values[m]))
        den += float(np.sum(ai * ai))
    return -num / den if den > 0 else 0.0


@dataclass
class NoiseCalibration:
    """Result of :func:`calibrate_innovations`: the scales s (any number; (s_g, s_a[, s_r]) for
    :func:`calibrate_process_noise`), the latency tau [s], -ln L at the optimum, and every run as
    (*s, tau, -ln L, normalised RMS per kind)."""

    scales: np.ndarray
    vel_latency: float
    nll: float
    normalised_rms: dict
    runs: list = field(default_factory=list)
    converged: bool = True


def calibrate_innovations(run: Callable[[np.ndarray, float], xr.Dataset], scales0: np.ndarray,
                          tau0: float = 0.0, *, kinds: tuple[str, ...] = GNSS_KINDS, latency: bool = True,
                          latency_tol: float = 1e-3, latency_iterations: int = 4, xatol: float = 0.03,
                          max_runs: int = 40, progress: Callable[[str], None] | None = None) -> NoiseCalibration:
    """Latency fixed point, then maximum likelihood of the GNSS noise scales (module docstring).

    Parameters
    ----------
    run : callable
        ``run(scales, tau) -> xarray.Dataset``: the filter with all GNSS, returning its solution
        (innovations and forward velocities).
    scales0 : numpy.ndarray
        Starting point of the search (it changes the number of runs, not the optimum).
    tau0 : float
        Starting GNSS velocity latency [s].
    kinds : tuple of str
        Innovation kinds whose likelihood is maximised.
    latency : bool
        Estimate the velocity latency too.
    latency_tol : float
        Convergence of the latency [s].
    latency_iterations : int
        Most latency steps.
    xatol : float
        Tolerance of the search in ln s.
    max_runs : int
        Most filter runs.
    progress : callable, optional
        Called with a message per run.

    Returns
    -------
    NoiseCalibration
        The scales, the latency [s], -ln L at the optimum and every run.
    """
    runs: list = []
    cache: dict = {}

    def go(s: np.ndarray, tau: float) -> tuple[xr.Dataset, float]:
        key = (tuple(np.round(np.log(s), 6)), round(tau, 6))
        if key not in cache:
            ds = run(np.asarray(s, dtype=float), tau)
            nll = innovation_nll(ds, kinds)
            nr = {k: normalised_rms(ds, k) for k in kinds}
            runs.append((*np.asarray(s, dtype=float).tolist(), tau, nll, nr))
            if progress is not None:
                progress(f"run {len(runs)}: scales {np.round(s, 4).tolist()}, tau {tau:.4f} s, -lnL {nll:.1f}, "
                         + ", ".join(f"{k} {v:.3f}" for k, v in nr.items()))
            cache[key] = (ds, nll)
        return cache[key]

    s = np.asarray(scales0, dtype=float)
    tau = float(tau0)

    def fix_latency(s: np.ndarray, tau: float) -> float:
        for _ in range(latency_iterations):
            d = latency_from_innovations(go(s, tau)[0])
            tau += d
            if abs(d) < latency_tol:
                break
        return tau

    if latency:
        tau = fix_latency(s, tau)

    def f(x: np.ndarray) -> float:
        return go(np.exp(x), tau)[1]

    x0 = np.log(s)
    simplex = np.vstack([x0, x0 + np.diag(np.full(len(x0), np.log(2.0)))])
    opt = minimize(f, x0, method="Nelder-Mead",
                   options={"initial_simplex": simplex, "xatol": xatol, "fatol": 0.5, "maxfev": max_runs})
    s = np.exp(opt.x)
    converged = bool(opt.success)
    if latency:  # the latency at the calibrated noise (usually unchanged to within latency_tol)
        tau = fix_latency(s, tau)
    ds = go(s, tau)[0]
    return NoiseCalibration(s, tau, innovation_nll(ds, kinds), {k: normalised_rms(ds, k) for k in kinds}, runs,
                            converged)


def calibrate_process_noise(data: ProcessInput, settings: ProcessSettings, *, gnss_scale: bool = True,
                            progress: Callable[[str], None] | None = None, **kwargs) -> tuple[NoiseCalibration, dict]:
    """:func:`calibrate_innovations` for the recorded-data pipeline (:func:`navsofe.ins.pipeline.process`).

    The runs use all GNSS (outages off, whatever the settings say) and the forward filter
    only; the per-axis shape u is the static segment's Allan white noise
    (:func:`navsofe.ins.pipeline.static_allan`). With ``gnss_scale`` a third scale s_r on the
    receiver's GNSS position and velocity sigma (``[gnss] sigma_scale``, one value for both) is
    estimated with the IMU scales. The search starts at the settings' values (geometric mean of
    N / u per triad; the sigma scale; the velocity latency): the start changes the number of
    runs, not the optimum. Returns the calibration and the values to write into
    ``[imu] gyro_noise, accel_noise`` and ``[gnss] vel_latency, sigma_scale`` (SI).
    """
    base = replace(settings, filter=replace(settings.filter, smoother=False),
                   outages=replace(settings.outages, enabled=False))
    allan = static_allan(data, base)
    shape = [np.asarray(allan["gyro_white_axes"], dtype=float), np.asarray(allan["accel_white_axes"], dtype=float)]
    model = settings.imu_model
    s0 = [np.exp(np.mean(np.log(np.broadcast_to(t.noise_density, (3,)) / u)))
          for t, u in zip((model.gyro, model.accel), shape, strict=True)]
    if gnss_scale:
        r0 = np.atleast_1d(np.asarray(settings.gnss.sigma_scale, dtype=float))
        s0.append(float(np.exp(np.mean(np.log(r0)))))
    tau0 = float(settings.gnss.vel_latency)

    def run(s: np.ndarray, tau: float) -> xr.Dataset:
        gnss = replace(base.gnss, vel_latency=float(tau))
        if gnss_scale:
            gnss = replace(gnss, sigma_scale=(float(s[2]), float(s[2])))
        trial = replace(base, gnss=gnss, noise_scale=(float(s[0]), float(s[1])))
        return process(data, trial).solution

    cal = calibrate_innovations(run, np.array(s0), tau0, progress=progress, **kwargs)
    values = {"gyro_noise": (cal.scales[0] * shape[0]).tolist(), "accel_noise": (cal.scales[1] * shape[1]).tolist(),
              "vel_latency": cal.vel_latency, "gyro_shape": shape[0].tolist(), "accel_shape": shape[1].tolist()}
    if gnss_scale:
        values["sigma_scale"] = float(cal.scales[2])
    return cal, values
