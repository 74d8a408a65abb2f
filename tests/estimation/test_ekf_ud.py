"""The Monte Carlo EKF on per-run U-D factors carried through the run (estimation/ekf_ud.py)
against the covariance form (P propagated as a matrix, factored, updated and re-formed at each
epoch): the same equations, so the ensemble statistics agree to rounding."""

from __future__ import annotations

import numpy as np
import pytest

import navsofe
from navsofe.estimation import ekf_ud
from navsofe.estimation._kernels import HAVE_NUMBA

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="the carried factors are compiled-only; the "
                                "NumPy leg runs the covariance form they are compared with")

def _both(sc, runs: int, seed: int, monkeypatch, **patch):
    out = {}
    for carried in (True, False):
        monkeypatch.setattr(ekf_ud, "CARRIED", carried)
        for k, v in patch.items():
            monkeypatch.setattr(ekf_ud, k, v)
        out[carried] = navsofe.run(sc, mode="montecarlo", runs=runs, seed=seed, batch=runs, workers=1,
                                   progress=False)
    return out[True], out[False]


def _max_rel(a, b) -> dict[str, float]:
    """Largest difference of every statistic (sigmas, errors, derived outputs, NEES, residuals,
    NIS) relative to the largest value of its column."""
    out = {}
    for v in a.data_vars:
        x, y = a[v].values, b[v].values
        if x.dtype.kind != "f" or not x.size:
            continue
        s = np.abs(y).max(axis=0, keepdims=True) if y.ndim > 1 else np.abs(y).max()
        s = np.where(s > 0, s, 1.0)
        out[v] = float(np.max(np.abs(x - y) / s))
    return out


def test_carried_factors_equal_the_covariance_form_gps_ins(monkeypatch):
    """gps-ins-static (115 states, F relinearised per run), alignment and the first GPS epochs:
    every statistic within 1e-7 of its scale (measured: sigmas 2e-14, errors 2e-10, NEES 5e-9:
    the carried factors give the NEES by back substitution, U y = e, the covariance form by a
    solve on P), and no difference in the rejections."""
    sc = navsofe.load_scenario("gps-ins-static")
    sc.filter.linearization = "estimate"
    sc.t_end = 520.0
    a, b = _both(sc, 3, 4, monkeypatch)
    d = _max_rel(a, b)
    assert max(d.values()) < 1e-7, d
    assert np.array_equal(a["rejected"].values, b["rejected"].values)


def test_carried_factors_equal_the_covariance_form_time_varying_and_hand_over(monkeypatch):
    """ln93-fighter (93 states, time-varying F, the EKF's derivative tables renewed as the
    trajectory moves): carried against the covariance form; and a block that hands over to
    the covariance form at its first step (HANDOVER_LIMIT = 0) gives the same numbers."""
    sc = navsofe.load_scenario("ln93-fighter")
    sc.filter.linearization = "estimate"
    sc.t_end = 60.0
    a, b = _both(sc, 3, 2, monkeypatch)
    d = _max_rel(a, b)
    assert max(d.values()) < 1e-7, d
    monkeypatch.setattr(ekf_ud, "HANDOVER_LIMIT", 0.0)
    c = navsofe.run(sc, mode="montecarlo", runs=3, seed=2, batch=3, workers=1, progress=False)
    d = _max_rel(c, b)
    assert max(d.values()) < 1e-7, d


def test_carried_filters_apply_only_to_double_precision_ud(monkeypatch):
    monkeypatch.setattr(ekf_ud, "CARRIED", True)
    assert ekf_ud.carried_applies("ud", np.float64)
    assert not ekf_ud.carried_applies("joseph", np.float64)
    assert not ekf_ud.carried_applies("ud", np.float32)
