"""Monte Carlo blocks side by side (``run_blocks``): the same numbers, bit for bit, as each
block run alone; the executors' grouping of blocks; the EKF's per-run kernels split over
threads give the numbers of one call."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

import navsofe
from navsofe.estimation._kernels import HAVE_NUMBA
from navsofe.estimation.montecarlo import run_block, run_blocks
from navsofe.estimation.problem import Prepared
from navsofe.runner.executors import PROBLEM_KERNEL, block_groups

BLOCKS = [(0, range(0, 3)), (1, range(3, 5)), (2, range(5, 6))]  # a block of one run among them


def _assert_same(a, b) -> None:
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, dict):
            assert x.keys() == y.keys()
            for k in x:
                for u, v in zip(x[k], y[k], strict=True):
                    np.testing.assert_array_equal(u, v, err_msg=f"{f.name}[{k}]")
        elif isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


def _check(problem, seed=11) -> None:
    prep = Prepared(problem)
    together = run_blocks(problem, seed, BLOCKS, prep)
    for (b, runs), res in zip(BLOCKS, together, strict=True):
        _assert_same(res, run_block(problem, seed, runs, b, Prepared(problem)))


@pytest.mark.parametrize("linearization, dtype", [("nominal", np.float64), ("estimate", np.float64),
                                                  ("nominal", np.float32)])
def test_blocks_side_by_side_equal_each_block_alone(linearization, dtype):
    sc = navsofe.load_scenario("demo")
    sc.t_end = 60.0
    problem = sc.problem()
    problem.filter.linearization = linearization
    problem.filter.dtype = dtype
    _check(problem)


def test_blocks_side_by_side_through_resets_and_many_states():
    sc = navsofe.load_scenario("gps-ins-static")  # 115 states, a satellite change (reset) at 862 s
    sc.t_end = 866.0
    problem = sc.problem()
    _check(problem, seed=3)


def test_block_groups():
    blocks = [(b, 10 * b, 10 * b + 10) for b in range(6)]
    assert block_groups(blocks) == [blocks]
    assert block_groups(blocks, parts=2) == [blocks[:3], blocks[3:]]
    assert block_groups(blocks, max_runs=25) == [blocks[0:2], blocks[2:4], blocks[4:6]]
    assert block_groups(blocks, kernel=(Prepared, lambda *a: None)) == [[b] for b in blocks]
    assert block_groups(blocks, PROBLEM_KERNEL, parts=4) == [blocks[0:2], blocks[2:4], blocks[4:6]]
    assert block_groups([]) == []


@pytest.mark.skipif(not HAVE_NUMBA, reason="without numba the EKF runs in covariance form (ekf_ud.carried_applies), so there are no carried U-D kernels to split over threads")
def test_ekf_kernels_split_over_threads_give_the_numbers_of_one_call(monkeypatch):
    sc = navsofe.load_scenario("demo")
    sc.t_end = 40.0
    sc.filter.linearization = "estimate"
    kw = dict(mode="montecarlo", runs=70, batch=70, workers=1, seed=5, progress=False)
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "1")
    one = navsofe.run(sc, **kw)
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "2")
    two = navsofe.run(sc, **kw)
    for v in one.data_vars:
        np.testing.assert_array_equal(one[v].values, two[v].values, err_msg=v)


def test_default_workers_one_process_for_a_time_varying_study_in_one_group(monkeypatch):
    from types import SimpleNamespace

    from navsofe.runner import executors

    monkeypatch.setattr(executors.os, "cpu_count", lambda: 2)

    def problem(invariant):
        dyn = SimpleNamespace(time_invariant=invariant)
        return SimpleNamespace(truth=SimpleNamespace(dynamics=dyn), filter=SimpleNamespace(system=SimpleNamespace(dynamics=dyn)))

    two = [(0, 0, 50), (1, 50, 100)]
    many = [(b, 50 * b, 50 * b + 50) for b in range(8)]  # 400 runs: two groups
    assert executors.default_workers(problem(False), two) == 1
    assert executors.default_workers(problem(True), two) == 2
    assert executors.default_workers(problem(False), many) == 2
    assert executors.default_workers(problem(False), two, (Prepared, lambda *a: None)) == 2


@pytest.mark.parametrize("n_steps", [None, 600, 513])
def test_noise_drawn_ahead_on_a_thread_equals_the_streams_drawn_at_once(n_steps):
    from navsofe.estimation import montecarlo
    from navsofe.estimation.montecarlo import _NoisePlan, run_streams

    streams = [run_streams(9, r) for r in range(3)]
    plan = _NoisePlan(streams, 0, 4, n_steps)
    got = np.stack([plan.next_xi() for _ in range(600)], axis=1)  # (runs, steps, n): 600 > 2 chunks
    ref = np.stack([run_streams(9, r)[1].standard_normal((3 * montecarlo.NOISE_CHUNK, 4))[:600] for r in range(3)])
    np.testing.assert_array_equal(got, ref)
