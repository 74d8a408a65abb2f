"""Physics of the shipped LN-93 scenarios (issue 3): alignment and 10-h static navigation.

References: REFERENCE_NUMBERS.md §2 (Schuler period 84.4 min; gyrocompass and
accelerometer-bias limits from the single-channel closed forms, Titterton & Weston ch. 12).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from navsofe.models.ln93 import parameters as par
from navsofe.runner.api import run
from navsofe.scenarios.loader import load_scenario

LAT = math.radians(32 + 46.6 / 60)
ALIGN = 480.0
G_LOCAL = 9.7955  # WGS-84 normal gravity at 32°46.6'N, h = 0 (m/s^2)
ARCSEC = math.pi / 180 / 3600


@pytest.fixture(scope="module")
def static_nav():
    sc = load_scenario("ln93-static-nav")
    t0 = time.perf_counter()
    ds = run(sc, progress=False)
    return ds, time.perf_counter() - t0


@pytest.fixture(scope="module")
def alignment():
    return run(load_scenario("ln93-alignment"), progress=False)


def _peak_times(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Times of the local maxima of y, refined by a parabola through three samples."""
    i = np.flatnonzero((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:])) + 1
    a, b, c = y[i - 1], y[i], y[i + 1]
    h = t[1] - t[0]
    return t[i] + 0.5 * h * (a - c) / (a - 2 * b + c)


@pytest.mark.parametrize("var", ["sigma_vel_east_error", "sigma_vel_north_error"])
def test_schuler_period_from_velocity_sigma(static_nav, var):
    """σ of a Schuler oscillation has two (unequal) maxima per period, so the period is the
    time from one maximum to the next-but-one; median over the 10 h (the Foucault beat,
    2π/(Ω sin L) = 44 h, slowly changes the maxima and occasionally merges two).
    """
    ds, _ = static_nav
    t = ds["time"].values
    m = t >= ALIGN
    peaks = _peak_times(t[m], ds[var].values[m])
    every_other = (peaks[2:] - peaks[:-2]) / 60.0
    assert len(every_other) >= 10
    period = float(np.median(every_other))
    assert period == pytest.approx(84.4, abs=1.0)
    assert np.mean(np.abs(every_other - period) < 0.02 * period) > 0.8


def test_level_tilt_after_alignment_is_accelerometer_limited(alignment):
    """Tilt σ after 8 min vs ∇/g, ∇ = horizontal accelerometer bias σ at 480 s.

    ∇^2 = ∇_b^2 (15 μg) + ∇_c^2 (2 μg, stationary) + ∇_q^2 (6 μg e^{-480/60}) + (∇_t t)^2.
    """
    ug = 1e-6 * 9.80665
    nab = math.sqrt(15**2 + 2**2 + (6 * math.exp(-ALIGN / 60)) ** 2 + (1 * ALIGN / 3600) ** 2) * ug
    limit = nab / G_LOCAL / ARCSEC
    assert limit == pytest.approx(3.12, abs=0.01)
    for var in ("sigma_tilt_east", "sigma_tilt_north"):
        assert float(alignment[var].values[-1]) == pytest.approx(limit, rel=0.25)


def test_azimuth_after_alignment_vs_gyrocompass_limit(alignment):
    """Azimuth σ vs ε_E / (Ω cos L); 8 min is alignment-time limited, 1 h converges."""
    lim_b = 0.003 * par.DEG_PER_HOUR / (par.OMEGA * math.cos(LAT)) / ARCSEC  # bias only
    lim_bc = math.hypot(0.003, 0.002) * par.DEG_PER_HOUR / (par.OMEGA * math.cos(LAT)) / ARCSEC
    assert lim_b == pytest.approx(48.9, abs=0.1) and lim_bc == pytest.approx(58.8, abs=0.1)
    az8 = float(alignment["sigma_azimuth_error"].values[-1])
    assert 2.0 * lim_b < az8 < 1800.0 / 10  # far from converged, but 10x below the 1800" P0
    sc = load_scenario("ln93-alignment")
    sc.t_end = 3600.0
    sc.output_interval = 60.0
    az60 = float(run(sc, progress=False)["sigma_azimuth_error"].values[-1])
    assert lim_b < az60 < 1.1 * lim_bc


def test_static_nav_step_halving(static_nav):
    ds, _ = static_nav
    sc = load_scenario("ln93-static-nav")
    sc.dt = sc.dt / 2
    half = run(sc, progress=False)
    for var in [v for v in ds.data_vars if v.startswith("sigma_") and ds[v].dims == ("time",)]:
        a, b = ds[var].values, half[var].values
        m = np.abs(b) > 1e-9 * np.abs(b).max()
        assert np.max(np.abs(a[m] - b[m]) / np.abs(b[m])) < 0.01, var


def test_static_nav_grows_like_a_navigation_grade_ins(static_nav):
    """Radial position error σ after 1 h of free inertial navigation is of order 1 nmi/h
    (REFERENCE_NUMBERS.md §3: 0.8 nmi/h CEP spec, ~1 nmi/h RLG performance)."""
    ds, _ = static_nav
    at = ds.sel(time=ALIGN + 3600.0)
    radial_ft = math.hypot(float(at["sigma_lat_error"]), float(at["sigma_lon_error"]))
    nmi = radial_ft * 0.3048 / 1852.0
    assert 0.1 < nmi < 1.5
