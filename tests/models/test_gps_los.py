"""GPS satellite-position states along the line of sight (models/gps/los.py, seed §6.1) on the
115-state gps-ins-static truth, in reduced run lengths: the identity case against the 3-state
design, the geometry of M(t) and its jump at a channel change, the Monte Carlo against the
covariance analysis, and the compact design's true/own position sigma."""

from __future__ import annotations

import numpy as np
from scipy import stats

from navsofe.estimation.covariance import run_covariance
from navsofe.estimation.montecarlo import combine_blocks, run_block
from navsofe.estimation.problem import FilterDesign, Prepared
from navsofe.estimation.system import State, System
from navsofe.models.combination import (
    CombinationFilter,
    CombinationMeasurement,
    CombinationState,
    identity_rows,
)
from navsofe.models.gps.los import los_unit_vectors
from navsofe.scenarios.loader import load_scenario

T_CHANGE = 862.0  # gps-ins-static: PRN 24 on channel 2 sets, the channel is reset


def _problem(name: str, t_end: float):
    p = load_scenario(name).problem()
    p.t_end = t_end
    return p


def _gps(problem):
    return next(part for part in problem.truth.dynamics.parts if hasattr(part, "n_channels"))


def test_identity_combinations_reproduce_the_three_state_design():
    p = _problem("gps-ins-static", 880.0)  # through the channel change at 862 s
    ts = p.truth.states
    sat = [i for i, n in enumerate(ts.names) if ".sat_" in n]
    keep = [i for i in range(len(ts)) if i not in sat]
    combos = [CombinationState(State(ts.names[i], "m", ts.groups[i]), identity_rows(len(ts), i), [i]) for i in sat]
    fd = CombinationFilter(p.truth.dynamics, keep, combos)
    fsys = System(fd, [CombinationMeasurement(m, fd) for m in p.truth.measurements])
    ref = run_covariance(p)  # the matched 115-state filter (sat_x, sat_y, sat_z per channel)
    p.filter = FilterDesign(fsys, fd.map, matched=False, linearization="nominal")
    comb = run_covariance(p)
    p.filter = FilterDesign(fsys, fd.matrix(0.0), matched=False, linearization="nominal")
    const = run_covariance(p)  # the same filter through the constant-T path
    assert comb.path == const.path  # the compiled joint path with numba, else the event loop
    np.testing.assert_allclose(comb.sigma_true, const.sigma_true, rtol=1e-12, atol=0)
    np.testing.assert_allclose(comb.sigma_filter, const.sigma_filter, rtol=1e-12, atol=0)
    order = [ref.state_names.index(n) for n in comb.state_names]
    np.testing.assert_allclose(comb.sigma_filter, ref.sigma_filter[:, order], rtol=1e-6, atol=1e-12)
    # the compiled joint path carries the initial condition's part as a factor W (P_ic = W W^T):
    # 2e-13 here; the event loop's joint [x; e] update, P_ee - k c^T - c k^T + alpha k k^T, keeps
    # 4e-4 of the 9e14 ft^2 clock variance's digits at the first pseudorange epoch (docs/engine.md)
    rtol = 1e-9 if comb.path == "ud-carried" else 1e-3
    np.testing.assert_allclose(comb.sigma_true, ref.sigma_true[:, order], rtol=rtol, atol=1e-12)
    for name, (_u, st, _sf) in ref.derived.items():
        np.testing.assert_allclose(comb.derived[name][1], st, rtol=rtol)


def test_los_map_geometry_and_its_jump_at_a_channel_change():
    p = _problem("gps-ins-static-reduced-los", 900.0)
    dyn = p.filter.system.dynamics
    gps = _gps(p)
    for t in (500.0, T_CHANGE, 880.0):
        M, E = dyn.matrix(t), dyn.embedding(t)
        np.testing.assert_allclose(M @ E, np.eye(len(dyn.states)), atol=1e-14)
    los = [dyn.states.index(f"gps.ch{k}.sat_los") for k in range(1, 5)]
    Mb, Ma = dyn.matrix(T_CHANGE, before=True), dyn.matrix(T_CHANGE)
    moved = [k for k in range(4) if not np.allclose(Mb[los[k]], Ma[los[k]], atol=1e-6)]
    assert moved == [1]  # channel 2 changes satellite there
    u0, u1 = los_unit_vectors(gps, T_CHANGE, before=True), los_unit_vectors(gps, T_CHANGE)
    assert np.allclose(u0[[0, 2, 3]], u1[[0, 2, 3]]) and np.linalg.norm(u0[1] - u1[1]) > 0.1
    # the pseudorange sees the LOS state with coefficient -1, the delta-range hardly at all
    pr = p.filter.system.measurement("pseudorange").jacobian(None, 500.0)
    dr = p.filter.system.measurement("delta_range").jacobian(None, 500.0)
    np.testing.assert_allclose(pr[:, los], -np.eye(4), atol=1e-12)
    assert np.max(np.abs(dr[:, los])) < 1e-3
    assert T_CHANGE in dyn.reset_times()
    assert [ix for ix, _c in dyn.reset(T_CHANGE) if los[1] in ix]  # the LOS state is reset with its channel


def test_los_design_monte_carlo_agrees_with_its_covariance():
    p = _problem("gps-ins-static-reduced-los", 880.0)  # through the channel change at 862 s
    cov = run_covariance(p)
    prep = Prepared(p)
    mc = combine_blocks(prep, [run_block(p, 5, range(0, 40), 0, prep)])
    n = mc.n_runs
    var = (mc.error_std**2 * (n - 1) + mc.error_mean**2 * n) / n
    s2 = cov.sigma_true**2
    ok = s2 > 0
    lo = stats.chi2.ppf(0.005, n) / n * s2
    hi = stats.chi2.ppf(0.995, n) / n * s2
    inside = ((var >= lo) & (var <= hi))[ok]
    assert inside.mean() >= 0.95, inside.mean()


def test_compact_design_true_position_sigma_within_ten_percent_of_its_own():
    p = _problem("gps-ins-static-compact", 1200.0)
    res = run_covariance(p)
    assert len(res.state_names) == 26
    for name in ("lat_error", "lon_error"):
        _u, st, sf = res.derived[name]
        ratio = st[1:] / sf[1:]
        assert 0.9 <= ratio.min() and ratio.max() <= 1.1, (name, ratio.min(), ratio.max())
