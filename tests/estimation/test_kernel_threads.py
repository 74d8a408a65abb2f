"""The step axis of the series kernel split over threads gives the same numbers bit for bit."""

import numpy as np
from structured_models import structured_model

from navsofe.estimation import kernel_threads
from navsofe.estimation.batch_discretize import discretize_batch
from navsofe.estimation.discretize import Structure


def test_threads_give_identical_transitions(rng, monkeypatch):
    F0, Q0 = structured_model(rng, n=40, nc=8)
    st = Structure.detect(F0, Q0)
    K = 101
    F = np.repeat(F0[None], K, axis=0)
    F[:, F0 != 0] *= 1.0 + 0.3 * rng.standard_normal((K, np.count_nonzero(F0)))
    h = 0.2 + rng.random(K)
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "1")
    one = discretize_batch(F, Q0, h, st)
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "3")
    assert kernel_threads.kernel_threads(K) == 3
    three = discretize_batch(F, Q0, h, st)
    for name in ("phi_cc", "phi_cd", "lam", "qd_cc", "qd_cd", "qd_dd"):
        assert np.array_equal(getattr(one, name), getattr(three, name)), name


def test_thread_count_rules(monkeypatch):
    monkeypatch.delenv("NAVSOFE_KERNEL_THREADS", raising=False)
    assert kernel_threads.kernel_threads(kernel_threads.MIN_STEPS_PER_THREAD - 1) == 1
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "bad")
    assert kernel_threads.kernel_threads(1000) == 1
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "2")
    assert kernel_threads.kernel_threads(1000) == 2


def test_a_forked_child_makes_its_own_pool(rng, monkeypatch):
    """A Monte Carlo worker forked after the parent used its pool (threads forced by the
    environment) runs the kernel in its own threads instead of waiting on the parent's."""
    import multiprocessing

    F0, Q0 = structured_model(rng, n=20, nc=5)
    st = Structure.detect(F0, Q0)
    F = np.repeat(F0[None], 64, axis=0)
    monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", "2")
    parent = discretize_batch(F, Q0, 0.5, st)
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        child = pool.apply_async(discretize_batch, (F, Q0, 0.5, st)).get(timeout=120)
    assert np.array_equal(child.qd_cc, parent.qd_cc)
