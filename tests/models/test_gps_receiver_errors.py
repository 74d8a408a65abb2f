"""Receiver error models beyond the seed (docs/gps-ins.md §10-§13), each checked against its
closed form from a long Monte Carlo run of the model alone (its own states, exactly
discretised by the engine's Van Loan, many runs vectorised):

* the clock's Allan deviation against σ_y²(τ) = h0/(2τ) + 2 ln2 h−1 + (2π²/3) h−2 τ;
* selective availability's autocorrelation against the second-order Gauss-Markov closed form;
* the elevation-mapped ionosphere, troposphere and multipath: the ensemble covariance of the
  slant error between two epochs against g(E1) g(E2) σ_z² e^{−|t1−t2|/τ} along a real pass, and
  the mapping functions against independent values.
"""

from __future__ import annotations

import numpy as np
import pytest

from navsofe.earth import C_LIGHT
from navsofe.errors import ScenarioError
from navsofe.estimation.discretize import van_loan
from navsofe.estimation.system import Schedule
from navsofe.gnss.almanac import Constellation
from navsofe.gnss.atmosphere import niell_mapping
from navsofe.ins.allan import allan_deviation
from navsofe.io.almanac import read_default_almanac
from navsofe.models.base import CompositeDynamics
from navsofe.models.gps import GPSErrorDynamics, build, build_pseudorange, delays
from navsofe.models.gps.clock import PRESETS, AllanClock, allan_variance
from navsofe.models.ln93 import LN93Dynamics
from navsofe.trajectory.generator import static_trajectory

LAT = np.radians(32.0 + 46.6 / 60.0)
TRAJ = static_trajectory(LAT, 0.0, 0.0, 3600.0)
ALMANAC = read_default_almanac()
CONSTELLATION = Constellation(ALMANAC)


def _simulate(gps: GPSErrorDynamics, idx: list[int], dt: float, steps: int, runs: int, seed: int,
              from_zero: tuple[int, ...] = ()) -> np.ndarray:
    """States ``idx`` of the model alone, (steps + 1, runs, len(idx)): x0 ~ N(0, P0) (the
    positions ``from_zero`` of ``idx`` start at 0), x+ = Phi x + w with w ~ N(0, Qd) from the
    engine's exact (Van Loan) discretisation."""
    F, Q = gps.matrices(0.0)
    phi, qd = van_loan(F[np.ix_(idx, idx)], Q[np.ix_(idx, idx)], dt)
    w, V = np.linalg.eigh(0.5 * (qd + qd.T))
    L = V * np.sqrt(np.clip(w, 0, None))
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((runs, len(idx))) * np.sqrt(np.diag(gps.initial_covariance())[idx])
    x[:, list(from_zero)] = 0.0
    out = np.empty((steps + 1, runs, len(idx)))
    out[0] = x
    for k in range(steps):
        x = x @ phi.T + rng.standard_normal((runs, len(idx))) @ L.T
        out[k + 1] = x
    return out


# ----- clock --------------------------------------------------------------------------------
def test_clock_allan_deviation_matches_the_h_coefficients():
    """OCXO preset: white, flicker and random-walk FM all matter between 1 s and 1000 s. The Allan
    variance of the simulated phase (mean over runs of the overlapping estimator) equals the
    model's exact Allan variance to the Monte Carlo error, and the h-coefficient formula to that
    plus the flicker approximation (< 1.3 %)."""
    clock = AllanClock.preset("ocxo")
    gps = GPSErrorDynamics(TRAJ, None, constellation=CONSTELLATION, clock=clock, frozen_satellites=True)
    n = 2 + clock.n_flicker
    assert gps.states.names[:n] == ["gps.clock_bias", "gps.clock_drift"] + [f"gps.clock_flicker{k}" for k in range(1, 7)]
    steps, runs = 4000, 300
    phase = _simulate(gps, list(range(n)), 1.0, steps, runs, seed=5, from_zero=(0, 1))[..., 0]
    y = np.diff(phase / C_LIGHT, axis=0)  # fractional frequency averaged over 1 s
    taus = np.array([1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0])
    tau, adev = allan_deviation(y, 1.0, taus)
    avar = np.mean(adev**2, axis=1)
    exact = clock.model_allan_variance(tau)
    formula = allan_variance(*PRESETS["ocxo"], tau)
    # Monte Carlo: ~ sqrt(2/EDF) on the variance, EDF ~ runs * N / tau for the overlapping estimator
    tol = 2.5 * np.sqrt(2.0 / (runs * (steps / tau)))
    np.testing.assert_array_less(np.abs(avar / exact - 1.0), tol + 0.01)
    np.testing.assert_array_less(np.abs(np.sqrt(avar / formula) - 1.0), 0.5 * tol + 0.02)
    # the three regimes are all present: white FM falls as 1/tau, the floor is flicker
    assert formula[0] > 3 * 2 * np.log(2) * PRESETS["ocxo"][1]


def test_clock_presets_and_model_allan_within_the_flicker_approximation():
    taus = np.logspace(0, 4, 41)
    for name, h in PRESETS.items():
        c = AllanClock.preset(name)
        ratio = np.sqrt(c.model_allan_variance(taus) / allan_variance(*h, taus))
        assert np.all(np.abs(ratio - 1.0) < 0.013), (name, ratio.min(), ratio.max())
    flick = AllanClock(0.0, 1e-21, 0.0)
    ratio = np.sqrt(flick.model_allan_variance(taus) / allan_variance(0.0, 1e-21, 0.0, taus))
    assert np.all(np.abs(ratio - 1.0) < 0.06)
    # Qc of the two-state part: S_b = c^2 h0/2, S_d = c^2 2 pi^2 h-2 (Brown & Hwang)
    gps = GPSErrorDynamics(TRAJ, None, constellation=CONSTELLATION, clock=AllanClock.preset("tcxo"), frozen_satellites=True)
    _, Q = gps.matrices(0.0)
    assert np.isclose(Q[0, 0], C_LIGHT**2 * 2e-19 / 2) and np.isclose(Q[1, 1], C_LIGHT**2 * 2 * np.pi**2 * 2e-20)
    assert len(gps.states) == 22 + 6


# ----- selective availability -----------------------------------------------------------------
def _sa_autocorrelation(tau, sigma, w0, zeta):
    wd = w0 * np.sqrt(1 - zeta**2)
    a = zeta * w0
    return sigma**2 * np.exp(-a * tau) * (np.cos(wd * tau) + a / wd * np.sin(wd * tau))


def test_selective_availability_autocorrelation_matches_the_second_order_markov():
    gps = GPSErrorDynamics(TRAJ, None, constellation=CONSTELLATION, selective_availability=True, frozen_satellites=True)
    i = gps.channel_state_index(0, "sa")
    assert gps.states.names[i:i + 2] == ["gps.ch1.sa", "gps.ch1.sa_rate"]
    P0 = gps.initial_covariance()
    assert np.isclose(np.sqrt(P0[i, i]), 23.0) and np.isclose(np.sqrt(P0[i + 1, i + 1]), 0.012 * 23.0)
    dt, steps, runs = 5.0, 240, 4000
    sim = _simulate(gps, [i, i + 1], dt, steps, runs, seed=11)
    x = sim[..., 0]
    lags = np.arange(0, 121, 6)  # 0 ... 600 s
    starts = np.arange(0, steps - lags[-1] + 1, 10)
    R = np.array([np.mean(x[starts] * x[starts + k]) for k in lags])
    ref = _sa_autocorrelation(lags * dt, 23.0, 0.012, 2**-0.5)
    # ensemble mean over runs x starts: ~ sigma^2 sqrt(2 / (runs * few)) ; 0.05 sigma^2 is > 5 of those
    np.testing.assert_allclose(R, ref, atol=0.05 * 23.0**2)
    assert R.min() < -0.02 * 23.0**2  # the damped oscillation goes negative (ref min ~ -0.04 sigma^2)
    np.testing.assert_allclose(np.std(sim[-1, :, 1]), 0.012 * 23.0, rtol=0.05)


# ----- elevation-mapped Markov delays -------------------------------------------------------
def test_mapping_functions_against_independent_values():
    el = np.radians([5.0, 10.0, 30.0, 90.0])
    # thin shell at 350 km: F(90) = 1, F(0) = 1/sqrt(1 - (Re/(Re+h))^2)
    assert np.isclose(delays.iono_obliquity(np.pi / 2), 1.0)
    re, h = 6378.1363e3, 350e3
    assert np.isclose(delays.iono_obliquity(0.0), 1 / np.sqrt(1 - (re / (re + h)) ** 2))
    # Klobuchar's obliquity 1 + 16 (0.53 - E/pi)^3 approximates the same shell: within 3.5 % from 10 deg
    kl = 1 + 16 * (0.53 - el / np.pi) ** 3
    np.testing.assert_allclose(delays.iono_obliquity(el[1:]), kl[1:], rtol=0.035)
    # Black-Eisner ~ 1/sin E away from the horizon and close to the Niell wet mapping
    be = delays.black_eisner(el)
    np.testing.assert_allclose(be[2:], 1 / np.sin(el[2:]), rtol=3e-3)
    _, mw = niell_mapping(el, LAT, 0.0, 3.0)
    np.testing.assert_allclose(be[1:], mw[1:], rtol=0.015)  # from 10 deg; 5 % at 5 deg
    assert abs(be[0] / mw[0] - 1.0) < 0.06
    # DO-229 multipath: 0.13 + 0.53 exp(-E/10 deg)
    np.testing.assert_allclose(delays.multipath_sigma(np.radians(10.0)), 0.13 + 0.53 / np.e)
    # Klobuchar residual band: 32.8 N 0 E is at geomagnetic ~ 36.9 deg -> 4.5 m
    assert np.isclose(np.degrees(delays.geomagnetic_latitude(LAT, 0.0)), 36.9, atol=0.1)
    assert delays.klobuchar_residual_sigma(LAT, 0.0) == 4.5
    assert delays.klobuchar_residual_sigma(np.radians(5.0), np.radians(-80.0)) == 9.0
    assert delays.klobuchar_residual_sigma(np.radians(70.0), 0.0) == 6.0


@pytest.fixture(scope="module")
def mapped():
    """Moving satellites, iono-tropo (Klobuchar residual) and multipath; the pseudorange's mapping."""
    gps = GPSErrorDynamics(TRAJ, None, constellation=CONSTELLATION, atmosphere="iono-tropo", multipath=True,
                           multipath_tau=100.0)
    dyn = CompositeDynamics([LN93Dynamics(TRAJ, p0="static"), gps])
    pr = build_pseudorange(dyn, TRAJ, {}, Schedule(period=10.0), "pr")
    return gps, pr


@pytest.mark.parametrize("state, tau, sigma", [("iono", 1800.0, 4.5), ("tropo", 3600.0, 0.12), ("mp", 100.0, None)])
def test_mapped_markov_covariance_along_a_pass(mapped, state, tau, sigma):
    """Slant error s(t) = g(E(t)) z(t) on channel 3 over ~15 min of its pass: the ensemble
    covariance of s between two epochs equals g(E1) g(E2) sigma_z^2 e^{-|dt|/tau}, and its sigma at
    each epoch the model's elevation-dependent sigma (DO-229 for multipath)."""
    gps, pr = mapped
    k = 2
    i = gps.channel_state_index(k, state)
    sig_z = np.sqrt(gps.initial_covariance()[i, i])
    if sigma is not None:
        assert np.isclose(sig_z, sigma)
    dt, steps, runs = 10.0, 90, 20000
    times = 600.0 + dt * np.arange(steps + 1)
    assert all(gps.channel_prns(t)[k] == gps.channel_prns(times[0])[k] for t in times)
    g = np.array([pr.mapping_factors(t)[state][list(pr.geometry(t)[0]).index(k)] for t in times])
    sim = _simulate(gps, [i], dt, steps, runs, seed=21)[..., 0]
    s = g[:, None] * sim
    for a, b in [(0, 0), (0, 10), (0, 45), (30, 90), (90, 90)]:
        cov = np.mean(s[a] * s[b])
        ref = g[a] * g[b] * sig_z**2 * np.exp(-abs(times[b] - times[a]) / tau)
        assert abs(cov - ref) < 5.0 * g[a] * g[b] * sig_z**2 * np.sqrt(2.0 / runs) + 1e-12, (a, b, cov, ref)
    if state == "mp":
        # the slant sigma is DO-229's sigma_mp(E) at the channel's elevation
        from navsofe.gnss.geometry import elevation_azimuth

        ch_, _row, r, _v, sat, _sd = pr.geometry(times[0])
        e0, _ = elevation_azimuth(r, sat[list(ch_).index(k)])
        np.testing.assert_allclose(np.std(s[0]), delays.multipath_sigma(e0), rtol=0.03)
    assert np.ptp(g) > 0.0  # the elevation changes along the window


def test_receiver_option_errors_are_one_line_scenario_errors():
    traj = TRAJ
    base = {"almanac": ALMANAC}
    for opts, msg in [
        ({"clock": "quartz"}, "option 'clock'"),
        ({"clock_h0": "1e-19 s"}, "need clock = 'allan'"),
        ({"clock": "allan"}, "needs clock_h0"),
        ({"iono_tau": "100 s"}, "need atmosphere = 'iono-tropo'"),
        ({"atmosphere": "iono"}, "option 'atmosphere'"),
        ({"sa_sigma": "30 m"}, "need selective_availability = true"),
        ({"selective_availability": True, "sa_damping": 1.5}, "damping ratio"),
        ({"multipath_tau": "10 s"}, "needs multipath = true"),
        ({"clock": "tcxo", "clock_flicker_taus": ["1 s"]}, "at least two"),
    ]:
        with pytest.raises(ScenarioError, match=msg):
            build(traj, dict(base, **opts))
    g = build(traj, dict(base, clock="allan", clock_h0="2e-19 s", clock_hm2="2e-20 1/s"))
    assert g.clock.n_flicker == 0 and len(g.states) == 22


def test_pseudorange_quantization_option():
    """``quantization``: "float32" or a positive length; anything else is a one-line error."""
    dyn = CompositeDynamics([LN93Dynamics(TRAJ, p0="static"),
                             GPSErrorDynamics(TRAJ, None, constellation=CONSTELLATION, frozen_satellites=True)])
    pr = build_pseudorange(dyn, TRAJ, {"quantization": "4 ft"}, Schedule(period=10.0), "pr")
    assert pr.quantized and np.isclose(pr.quantization, 4 * 0.3048)
    rho = pr.true_ranges(100.0)
    z = np.array([0.1, 1.0, -3.0])
    stored = pr.quantize(z, 100.0, 0)
    k = (rho[0] + stored) / (4 * 0.3048)  # the whole pseudorange is on the 4-ft grid
    np.testing.assert_allclose(k, np.round(k), atol=1e-6, rtol=0)
    assert np.all(np.abs(stored - z) <= 2 * 0.3048 + 1e-9)
    f32 = build_pseudorange(dyn, TRAJ, {"quantization": "float32"}, Schedule(period=10.0), "pr")
    full_ft = (rho[0] + f32.quantize(z, 100.0, 0)) / 0.3048
    np.testing.assert_array_equal(full_ft, full_ft.astype(np.float32).astype(float))
    assert not build_pseudorange(dyn, TRAJ, {}, Schedule(period=10.0), "pr").quantized
    for bad in ("-4 ft", "4 s", "double", 0):
        with pytest.raises(ScenarioError, match="quantization"):
            build_pseudorange(dyn, TRAJ, {"quantization": bad}, Schedule(period=10.0), "pr")
