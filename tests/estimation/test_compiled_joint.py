"""The compiled joint path of a mismatched filter (estimation/compiled_joint.py,
_joint_kernels.py) against the NumPy event loop and an independent brute-force propagation:
a 5-state truth with a turning combination state that jumps at a reset, the 115-state GPS/INS
truth with a reduced filter (constant T) and with line-of-sight states (M(t) moving every
step), static and on the fighter flight (time-varying transitions), in reduced run lengths."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from navsofe.estimation import _kernels
from navsofe.estimation.compiled_joint import sparse_maps, sparse_rows
from navsofe.estimation.covariance import _run_covariance, run_covariance
from navsofe.scenarios.loader import load_scenario

needs_numba = pytest.mark.skipif(not _kernels.HAVE_NUMBA, reason="NAVSOFE_NO_NUMBA=1: no compiled joint path")

#: agreement of the compiled joint path with the event loop (the same equations, another order
#: of the sums; the filter's U-D factors carried instead of re-formed at each epoch)
RTOL = 1e-9


def _combination_module():
    path = Path(__file__).resolve().parents[1] / "models" / "test_combination.py"
    spec = importlib.util.spec_from_file_location("_combination_case", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _assert_same(a, b, rtol=RTOL):
    """Every output of two covariance results (sigmas, derived, residual sigmas, final blocks)."""
    np.testing.assert_allclose(a.sigma_true, b.sigma_true, rtol=rtol, atol=0)
    np.testing.assert_allclose(a.sigma_filter, b.sigma_filter, rtol=rtol, atol=0)
    np.testing.assert_allclose(a.residual_sigma, b.residual_sigma, rtol=rtol, atol=0)
    np.testing.assert_allclose(a.residual_sigma_true, b.residual_sigma_true, rtol=rtol, atol=0)
    for name, (_u, st, sf) in b.derived.items():
        np.testing.assert_allclose(a.derived[name][1], st, rtol=rtol, atol=0)
        np.testing.assert_allclose(a.derived[name][2], sf, rtol=rtol, atol=0)
    for key in ("p_tt", "p_te", "p_ee", "p_filter"):
        scale = np.max(np.abs(b.final[key]))
        np.testing.assert_allclose(a.final[key], b.final[key], rtol=0, atol=rtol * scale)


def test_sparse_rows_hold_the_maps():
    rng = np.random.default_rng(1)
    maps = [np.where(rng.random((4, 6)) < 0.3, rng.normal(size=(4, 6)), 0.0) for _ in range(3)]
    ptr, col, val = sparse_rows(maps)
    for k, M in enumerate(maps):
        back = np.zeros_like(M)
        for i in range(4):
            for p in range(ptr[k, i], ptr[k, i + 1]):
                back[i, col[k, p]] = val[k, p]
        np.testing.assert_array_equal(back, M)


@needs_numba
def test_turning_combination_with_a_jump_at_a_reset_equals_brute_force_and_the_event_loop():
    mod = _combination_module()
    problem, fd = mod.small_problem()
    problem.filter.update = "ud"
    res = run_covariance(problem)
    assert res.path == "ud-carried"
    times, sig_true, sig_f = mod.brute_force(problem, fd)
    k = np.searchsorted(res.times, times)
    np.testing.assert_allclose(res.sigma_filter[k], sig_f, rtol=1e-9)
    np.testing.assert_allclose(res.sigma_true[k], sig_true, rtol=1e-9)
    _assert_same(res, _run_covariance(problem, path="event-loop"), rtol=1e-11)


def _segment(name: str, t_end: float):
    p = load_scenario(name).problem()
    p.t_end = t_end
    return p


@needs_numba
@pytest.mark.parametrize(("name", "t_end"), [
    ("gps-ins-static-reduced-nocode", 300.0),  # constant T (code-loop states dropped)
    ("gps-ins-static-reduced-los", 300.0),  # M(t) moving at every step
    ("gps-ins-fighter-compact", 60.0),  # time-varying transitions, M(t), added Q
])
def test_gps_ins_segments_equal_the_event_loop(name, t_end):
    """Before the first pseudorange (490 s static): see the next test for the epoch after it."""
    p = _segment(name, t_end)
    res = run_covariance(p)
    assert res.path == "ud-carried"
    _assert_same(res, _run_covariance(p, path="event-loop"))


def test_sparse_maps_of_one_pattern_equal_the_general_form():
    rng = np.random.default_rng(2)
    pattern = rng.random((4, 6)) < 0.4
    maps = [np.where(pattern, rng.normal(size=(4, 6)), 0.0) for _ in range(3)]
    maps[1][pattern & (rng.random((4, 6)) < 0.3)] = 0.0  # a value of the pattern that is zero
    fast = sparse_maps(maps)
    for k, M in enumerate(maps):
        for (ptr, col, val), A in ((fast[:3], M), (fast[3:], M.T)):
            back = np.zeros_like(A)
            for i in range(A.shape[0]):
                for p in range(ptr[k, i], ptr[k, i + 1]):
                    back[i, col[k, p]] += val[k, p]
            np.testing.assert_array_equal(back, A)
    maps[2][~pattern] = 1.0  # another pattern: the general form
    general = sparse_maps(maps)
    assert general[0].shape == (3, 5)


@needs_numba
def test_maps_of_a_fixed_pattern_equal_the_dense_maps(monkeypatch):
    """M(t) from the state map's values on its pattern, one call per chunk (the default where
    the map offers it), gives the run of the dense maps built step by step."""
    from navsofe.estimation import compiled_joint

    p = _segment("gps-ins-fighter-reduced-los", 30.0)
    fast = run_covariance(p)
    monkeypatch.setattr(compiled_joint, "_pattern_source", lambda prep, q: None)
    dense = run_covariance(p)
    assert fast.path == dense.path == "ud-carried"
    _assert_same(fast, dense, rtol=1e-12)


@needs_numba
def test_sparse_coupled_row_products_equal_the_dense_ones_bit_for_bit():
    """The products that skip the zeros of X (all-zero rows, rows with few nonzeros, rows of
    Pte zero on the inputs) give the dense forms' numbers exactly; the joint update's
    k z^T + z k^T form equals the k c^T form to round-off and keeps Pee symmetric."""
    from navsofe.estimation import _joint_kernels as jk

    rng = np.random.default_rng(5)
    nc, n, m = 5, 17, 4
    cc = np.where(rng.random((nc, nc)) < 0.7, rng.normal(size=(nc, nc)), 0.0)
    drv_cols = np.array([0, 3, 7, 11])
    phi_drv = np.where(rng.random((nc, m)) < 0.7, rng.normal(size=(nc, m)), 0.0)
    lam = np.where(rng.random(n - nc) < 0.5, 1.0, rng.uniform(0.5, 1.0, n - nc))
    for density in (1.0, 0.3, 0.05):
        X = np.where(rng.random((n, 9)) < density, rng.normal(size=(n, 9)), 0.0)
        X[[1, nc + 3]] = 0.0  # all-zero input rows (a coupled one and a driving one)
        dense = np.empty((nc, 9))
        jk._coupled_rows(cc, phi_drv, drv_cols, X, dense)
        for lists in (True, False):  # nonzeros as lists, or rows whole
            sparse = np.empty((nc, 9))
            jk._coupled_rows_sparse(cc, phi_drv, drv_cols, X, sparse, lists)
            np.testing.assert_array_equal(sparse, dense)
        Y = X.T.copy()  # Y Phi^T: its coupled columns are (Phi_c Y^T)^T, the same sums
        want = Y.copy()
        want[:, :nc] = dense.T
        want[:, nc:] *= lam
        jk.phi_right_t_inplace(Y, cc, phi_drv, drv_cols, lam)
        np.testing.assert_array_equal(Y, want)
    # the joint update against its equations (dense NumPy)
    nt, nf, r0 = 6, 5, 3
    A = rng.normal(size=(nt + nf, nt + nf))
    J = A @ A.T
    Ptt, Pte, Pee = J[:nt, :nt].copy(), J[:nt, nt:].copy(), J[nt:, nt:].copy()
    Wx, We = rng.normal(size=(nt, r0)), rng.normal(size=(nf, r0))
    h, k, ht = rng.normal(size=nf), rng.normal(size=nf), rng.normal(size=nt)
    k[2] = 0.0
    M = rng.normal(size=(nf, nt))
    ptr, col, val = sparse_rows([M])
    g = ht - h @ M
    c = Pee @ h + Pte.T @ g
    alpha = h @ Pee @ h + g @ Ptt @ g + 2 * h @ Pte.T @ g + 0.7
    want_ee = Pee - np.outer(k, c) - np.outer(c, k) + alpha * np.outer(k, k)
    want_te = Pte - np.outer(Pte @ h + Ptt @ g, k)
    work = [np.empty(nt), np.empty(nf), np.empty(nf), np.empty(nt), np.empty(nt), np.empty(r0)]
    jk.joint_update(Ptt, Pte, Pee, Wx, We, h, k, ht, 0.7, ptr[0], col[0], val[0], work[0], work[1], work[2],
                    work[3], work[4], work[5])
    np.testing.assert_allclose(Pee, want_ee, rtol=0, atol=1e-13 * np.max(np.abs(want_ee)))
    np.testing.assert_allclose(Pte, want_te, rtol=0, atol=1e-13 * np.max(np.abs(want_te)))
    np.testing.assert_array_equal(Pee, Pee.T)


@needs_numba
@pytest.mark.parametrize("case", ["combination", "gps-ins-fighter-compact"])
def test_chunks_run_in_the_background_give_the_same_numbers_bit_for_bit(monkeypatch, case):
    """The compiled call of a chunk in the pipeline thread while the next chunk is built (the
    default with two cores) gives the numbers of the calls made in turn, bit for bit, across
    short chunks and the reset (and jump of M) of the combination case."""
    from concurrent.futures import ThreadPoolExecutor

    from navsofe.estimation import compiled_joint

    if case == "combination":
        problem, _fd = _combination_module().small_problem()
        problem.filter.update = "ud"
    else:
        problem = _segment(case, 10.0)
    monkeypatch.setattr(compiled_joint, "CHUNK_EVENTS", 4)
    runs = []
    with ThreadPoolExecutor(max_workers=1) as pool:
        for background in (False, True):
            monkeypatch.setattr(compiled_joint, "pipeline_pool", lambda b=background: pool if b else None)
            runs.append(run_covariance(problem))
    assert runs[0].path == runs[1].path == "ud-carried"
    _assert_same(runs[1], runs[0], rtol=0.0)


#: composed steps against step by step: the same equations, the products in another order
COMPOSE_RTOL = 1e-12


@needs_numba
@pytest.mark.parametrize(("name", "t_end"), [
    ("gps-ins-fighter-reduced-los", 20.0),  # a restriction of the truth, M(t) moving at every step
    ("gps-ins-fighter-compact", 20.0),  # its own discretisation (added Q), combination states
])
def test_an_events_steps_composed_equal_the_steps_one_by_one(monkeypatch, name, t_end):
    """The two 1 s steps between the fighter's 2 s updates as one joint step of their composed
    transitions (COMPOSE_STEPS, the default) give the step-by-step numbers to 1e-12."""
    from navsofe.estimation import compiled_joint

    p = _segment(name, t_end)
    composed = run_covariance(p)
    monkeypatch.setattr(compiled_joint, "COMPOSE_STEPS", False)
    steps = run_covariance(p)
    assert composed.path == steps.path == "ud-carried"
    _assert_same(composed, steps, rtol=COMPOSE_RTOL)
    assert not np.array_equal(composed.sigma_true, steps.sigma_true)  # the composed path was taken
