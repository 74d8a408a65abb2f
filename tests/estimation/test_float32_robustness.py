"""Issue 13 item 11: single precision. The float32 U-D filter (scaled factors,
estimation/scaled_ud.py) runs the whole 10 h of ln93-static-nav as U-D; NEES is never negative;
and, in reduced form, the conclusions of benchmarks/float32_robustness.py (docs/engine.md):
float32 U-D factors stay positive definite and within 1e-4 of float64 where the float32
covariance form loses positive definiteness."""

import dataclasses
import importlib.util
import textwrap
from pathlib import Path

import numpy as np
import pytest

import navsofe
from navsofe._numba import HAVE_NUMBA
from navsofe.estimation.covariance import run_covariance
from navsofe.estimation.scaled_ud import power_of_two_scale

_spec = importlib.util.spec_from_file_location(
    "float32_robustness", Path(__file__).parents[2] / "benchmarks" / "float32_robustness.py")
study = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(study)


def _run(sc, dtype, update, path, t_end=None):
    sc.filter.dtype, sc.filter.update, sc.filter.path = dtype, update, path
    prob = sc.problem() if t_end is None else dataclasses.replace(sc.problem(), t_end=t_end)
    return run_covariance(prob)


def test_item11_scale_factors_are_powers_of_two_near_sigma():
    s = power_of_two_scale(np.array([4.0, 1e-30, 0.0, np.nan, 1e300]))
    assert np.array_equal(s, [2.0, 2.0**-50, 1.0, 1.0, 2.0**100])


@pytest.mark.filterwarnings("ignore")
@pytest.mark.skipif(not HAVE_NUMBA, reason="NAVSOFE_NO_NUMBA=1: the compiled paths it names do not exist")
def test_item11_float32_ud_runs_the_whole_ln93_static_nav_as_ud():
    sc = navsofe.load_scenario("ln93-static-nav")
    ref = _run(sc, np.float64, "joseph", "covariance-form")
    r32 = _run(sc, np.float32, "ud", "ud-carried")
    assert r32.form == "U-D factors carried through the run" and r32.handover_time is None
    assert r32.nonpositive_innovations == 0 and not np.isnan(r32.sigma_filter).any()
    assert study.worst_sigma_difference(r32.sigma_filter, ref.sigma_filter) < 2e-4
    assert study.eig_summary(r32.final["p_filter"])[1] > -1e-6  # still positive (semi-)definite


@pytest.mark.filterwarnings("ignore")
@pytest.mark.skipif(not HAVE_NUMBA, reason="NAVSOFE_NO_NUMBA=1: the compiled paths it names do not exist")
def test_item11_gps_ins_static_float32_ud_keeps_definiteness_covariance_form_loses_it():
    sc = navsofe.load_scenario("gps-ins-static")
    t_end = 480.0 + 600.0  # alignment and the first 10 min of GPS updates
    ref = _run(sc, np.float64, "joseph", "covariance-form", t_end)
    ud32 = _run(sc, np.float32, "ud", "ud-carried", t_end)
    conv32 = _run(sc, np.float32, "joseph", "covariance-form", t_end)
    assert ud32.form == "U-D factors carried through the run" and ud32.nonpositive_innovations == 0
    assert study.worst_sigma_difference(ud32.sigma_filter, ref.sigma_filter) < 1e-4
    assert study.eig_summary(ud32.final["p_filter"])[1] > 0.02
    assert conv32.nonpositive_innovations > 100
    assert study.eig_summary(conv32.final["p_filter"])[1] < 0
    assert study.worst_sigma_difference(conv32.sigma_filter, ref.sigma_filter) > 1.0


def test_item11_float32_monte_carlo_nees_never_negative(tmp_path):
    """P0 1e12 beside 1e-12 and R = 1e-20 in float32: the EKF's covariances lose definiteness,
    NEES is taken on their numerical range (it gave -3e85 before)."""
    p = tmp_path / "lti.toml"
    p.write_text(textwrap.dedent("""
        [time]
        duration = "100 s"
        output_interval = "1 s"
        [truth]
        model = "lti"
        [truth.options]
        states = [{name = "big", unit = "m", sigma0 = "1e6 m"}, {name = "small", unit = "m", sigma0 = "1e-6 m"},
                  {name = "mix", unit = "m", sigma0 = "1 m", kind = "markov", tau = "10 s", sigma = "1 m"}]
        F = { big = { mix = 1.0 } }
        [[measurements]]
        name = "z"
        type = "state"
        period = "1 s"
        rows = [{ big = 1.0, small = 1.0 }]
        R = "1e-20 m^2"
        [filter]
        precision = "float32"
    """))
    ds = navsofe.run(p, mode="montecarlo", runs=20, batch=20, workers=1, seed=1, progress=False)
    nees = ds["nees_mean"].values
    assert nees.size == 101 and np.all(nees >= 0) and np.all(np.isfinite(nees))
