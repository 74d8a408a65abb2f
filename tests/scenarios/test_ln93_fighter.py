"""The fighter flight (seed §3.2.3): alignment at 45N, then the 2-hour fighter-45n sortie."""

import math

import numpy as np
import pytest
from scipy import stats

import navsofe

ALIGN = 480.0


@pytest.fixture(scope="module")
def fighter_cov():
    return navsofe.run("ln93-fighter", mode="covariance", progress=False)


def test_alignment_then_navigation_grade_drift(fighter_cov):
    ds = fighter_cov
    at_align = ds.sel(time=ALIGN)
    assert float(at_align["sigma_tilt_east"]) < 10.0  # arcsec: levelled by the alignment
    hour = ds.sel(time=ALIGN + 3600.0)
    nmi = math.hypot(float(hour["sigma_lat_error"]), float(hour["sigma_lon_error"])) * 0.3048 / 1852
    assert 0.1 < nmi < 2.0  # REFERENCE_NUMBERS.md §3: ~0.8-1 nmi/h navigation grade
    # the flight excites errors a static run does not: velocity sigma grows past the static run's
    static = navsofe.run("ln93-static-nav", mode="covariance", progress=False)
    v_fl = float(ds["sigma_vel_north_error"].sel(time=ALIGN + 3600.0))
    v_st = float(static["sigma_vel_north_error"].sel(time=ALIGN + 3600.0, method="nearest"))
    assert v_fl > v_st


def test_fighter_monte_carlo_agrees_with_covariance(fighter_cov):
    n = 40
    mc = navsofe.run("ln93-fighter", mode="montecarlo", runs=n, batch=20, seed=3, progress=False)
    names = ["lat_error", "lon_error", "vel_north_error", "vel_east_error", "tilt_east", "tilt_north"]
    inside = []
    for nm in names:
        var = (mc[f"std_{nm}"].values ** 2 * (n - 1) + mc[f"mean_{nm}"].values ** 2 * n) / n
        s2 = fighter_cov[f"sigma_{nm}"].values ** 2
        lo = stats.chi2.ppf(0.005, n) / n * s2
        hi = stats.chi2.ppf(0.995, n) / n * s2
        inside.append((var >= lo) & (var <= hi))
    frac = np.mean(np.concatenate(inside)[1:])
    assert frac >= 0.9, frac
