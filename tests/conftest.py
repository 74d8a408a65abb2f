"""Shared test fixtures: the real data sets in ``<repo>/../shared/data``; the numba kernels
compiled once, before the first test.

The compiled kernels (``navsofe.estimation._kernels``, ``._matched_kernels``) are compiled
at their first call for each argument type (float64 / float32, writable or read-only arrays)
and cached on disk (``cache=True``), so only a fresh checkout compiles them. So that no test
pays for a compilation by chance, the session starts by calling each of them through the paths
the package uses, with tiny inputs of every type the tests use. Numba's compile events are
recorded: the terminal summary says what the warm-up compiled and names any navsofe kernel
compiled later, during a test (then add its argument types to :func:`compile_numba_kernels`).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest


class _CompileLog:
    """Numba compile events of navsofe functions (cache loads are not compiles)."""

    def __init__(self) -> None:
        self.phase = "warm-up"
        self.events: dict[str, list[tuple[str, float]]] = {"warm-up": [], "tests": []}
        self._starts: list[float] = []

    def listener(self):
        from numba.core import event

        log = self

        class Listener(event.Listener):
            def on_start(self, ev):
                log._starts.append(time.perf_counter())

            def on_end(self, ev):
                dt = time.perf_counter() - log._starts.pop()
                func = getattr(ev.data.get("dispatcher"), "py_func", None)
                if func is not None and func.__module__.startswith("navsofe") and not log._starts:
                    log.events[log.phase].append((f"{func.__module__}.{func.__qualname__}{ev.data.get('args')}", dt))

        return Listener()


_compile_log = _CompileLog()


def _tiny_problem(update: str, dtype):
    """A 6-state matched problem: a coupled pair driven by a bias and Markov states."""
    from navsofe.estimation.problem import FilterDesign, Problem
    from navsofe.estimation.system import Schedule, State, StateSpace, System
    from navsofe.models.base import LinearMeasurement, LinearTimeInvariant

    n = 6
    F = np.diag([0.0, 0.0, 0.0, -1.0 / 60, -1.0 / 500, -1.0])
    F[0, 1], F[1, 2], F[0, 3] = 1.0, 1e-3, 1.0
    Q = np.diag([0.0, 1e-4, 0.0, 1e-2, 1e-3, 1.0])
    states = StateSpace([State(f"x{i}", "1") for i in range(n)])
    H = np.zeros((2, n))
    H[0, 0] = H[0, 4] = H[1, 1] = H[1, 5] = 1.0
    system = System(LinearTimeInvariant(states, F, Q, np.eye(n)),
                    [LinearMeasurement("m", H, np.eye(2), Schedule(period=2.0))])
    design = FilterDesign(system, np.eye(n), matched=True, update=update)
    design.dtype = dtype
    return Problem(system, design, 0.0, 20.0, 1.0, 4.0)


def compile_numba_kernels() -> None:
    """Call every compiled kernel once with each argument type the package and the tests pass."""
    from navsofe.estimation import _kernels
    from navsofe.estimation.covariance import run_covariance
    from navsofe.estimation.ud import ud_propagate, ud_update_inplace

    for dtype, updates in ((np.float64, ("ud", "joseph")), (np.float32, ("ud",))):
        for update in updates:
            run_covariance(_tiny_problem(update, dtype))  # _matched_kernels, the compiled U-D factor
        U, d = np.eye(3, dtype=dtype), np.ones(3, dtype=dtype)
        h = np.array([1.0, 0.5, 0.0], dtype=dtype)
        ud_update_inplace(U, d, h, 1.0)  # writable h
        h.flags.writeable = False
        ud_update_inplace(U, d, h, 1.0)  # read-only h (a broadcast or a view)
    _kernels.ud_factor_semidefinite(np.eye(3))
    from navsofe.estimation.batch_discretize import discretize_blocks

    F1 = np.zeros((1, 2, 2))
    discretize_blocks(F1, np.ones((1, 2, 1)), -np.ones((1, 1)), F1 + np.eye(2), np.ones((1, 1)), np.ones(1))
    # h, r shared by the batch (broadcast, then copied: writable) or one per member (already
    # contiguous: passed on as read-only broadcast views)
    for h, r in ((np.ones(3), 1.0), (np.ones((2, 3)), np.ones(2))):
        Ub, db = np.tile(np.eye(3), (2, 1, 1)), np.ones((2, 3))
        ud_update_inplace(Ub, db, h, r, mask=np.array([True, False]))  # batched, masked
    ud_propagate(np.eye(3), np.ones(3), np.eye(3), np.eye(3))  # the MWGS kernel, as ud_propagate calls it
    w = [np.empty(3) for _ in range(3)]
    _kernels.bierman_rows(np.eye(3), np.ones(3), np.ones(3), 1.0, *w, np.empty(3, dtype=np.int64))  # L = U^T stored


def pytest_sessionstart(session) -> None:
    from navsofe.estimation._kernels import HAVE_NUMBA

    if not HAVE_NUMBA:
        return
    from numba.core import event

    event.register("numba:compile", _compile_log.listener())
    t0 = time.perf_counter()
    compile_numba_kernels()
    session.config._numba_warmup_s = time.perf_counter() - t0
    _compile_log.phase = "tests"


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    warm = getattr(config, "_numba_warmup_s", None)
    if warm is None:
        return
    compiled = _compile_log.events["warm-up"]
    what = (f"compiled {len(compiled)} kernel types" if compiled else "loaded the kernels from numba's cache")
    terminalreporter.write_line(f"numba warm-up: {what} in {warm:.1f} s, before the first test")
    late = _compile_log.events["tests"]
    if late:
        names = sorted({name for name, _ in late})
        terminalreporter.write_line(f"numba: {len(late)} navsofe kernel types compiled during the tests "
                                    f"({sum(dt for _, dt in late):.1f} s; add them to "
                                    f"tests/conftest.py::compile_numba_kernels): {names}")


def _data_dir() -> Path:
    env = os.environ.get("NAVSOFE_SHARED_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``<repo>/../shared/data`` (or $NAVSOFE_SHARED_DATA); skips if it is absent."""
    d = _data_dir()
    if not d.is_dir():
        pytest.skip(f"real test data not found at {d} (expected a copy of shared/ beside the repository)")
    return d
