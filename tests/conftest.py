"""Shared test fixtures: the real data sets in ``<repo>/../shared/data``; the numba kernels
compiled once, before the first test.

The compiled kernels (``navsofe.estimation._kernels``, ``._matched_kernels``,
``navsofe.trajectory._strapdown_kernels``, ``navsofe.ins._kernels``) are compiled at their first
call for each argument type (float64 / float32, writable or read-only arrays) and cached on disk
(``cache=True``), so only a fresh checkout compiles them (``make`` does it at install:
``navsofe compile``). So that no test pays for a compilation by chance, the session starts by
calling each of them through the paths the package uses (:func:`navsofe.kernels.warm_up`).
Numba's compile events are recorded: the terminal summary says what the warm-up compiled and
names any navsofe kernel compiled later, during a test (then add its argument types to
:func:`navsofe.kernels.warm_up`).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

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


def compile_numba_kernels() -> None:
    """Call every compiled kernel once with each argument type the package and the tests pass:
    :func:`navsofe.kernels.warm_up` (what ``navsofe compile`` runs at install)."""
    from navsofe.kernels import warm_up

    warm_up()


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
                                    f"navsofe.kernels.warm_up): {names}")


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
