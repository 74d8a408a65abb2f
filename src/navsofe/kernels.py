"""Compile navsofe's numba kernels ahead of their first use, and know whether that was done.

numba compiles a kernel at its first call for each argument type and caches the machine code
on disk (``cache=True``): in ``__pycache__`` beside the kernel's module when that folder is
writable (an editable install, a virtual environment), else in numba's user-wide cache
(``~/.cache/numba``; ``NUMBA_CACHE_DIR`` overrides both). A cold cache costs tens of seconds
at the first run; a warm one a fraction of a second. :func:`warm_up` calls every kernel once
with the argument types navsofe's runs pass -- the estimation engine (covariance analysis in
float64 and float32 U-D and Joseph form, a mismatched filter's joint covariance, the filter
chain's compiled steps, the error budget's gain pass and stack, the Monte Carlo EKF on carried
U-D factors and their covariances (a reset, a hand-over), Bierman's update single, batched and masked
(float64 and float32), the U-D factorisation, Thornton's
MWGS), the strapdown mechanisation (free and reference vertical)
and the recorded-data filter (its compiled forward loop with GNSS fixes, ZUPT/ZARU and NHC, and
the error dynamics on their own) -- so that later runs only load them. It is run

* at install by ``make`` (the virtual-environment target runs ``navsofe compile``), or by hand
  after ``pip install`` (``navsofe compile``);
* otherwise in the background: each ``navsofe`` command checks a stamp file (a hash of the
  kernel sources and the numba in use) and, when the cache is cold, starts ``python -m
  navsofe.kernels --background`` as a detached low-priority process
  (:func:`start_background_warm_up`); a command that needs a kernel before it is done
  compiles that kernel itself, as without the warm-up.

This module imports nothing heavy at import time (the command line checks the stamp on every
start).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["KERNEL_MODULES", "warm_up", "cache_is_warm", "stamp_path", "start_background_warm_up"]

_PACKAGE = Path(__file__).resolve().parent

#: The modules that define compiled kernels (their sources key the stamp).
KERNEL_MODULES = ("_numba.py", "estimation/_kernels.py", "estimation/_matched_kernels.py",
                  "estimation/_budget_kernels.py", "estimation/_ekf_kernels.py",
                  "estimation/_joint_kernels.py", "estimation/_chain_kernels.py", "estimation/_chain_driver.py",
                  "estimation/_split_kernels.py",
                  "estimation/batch_discretize.py", "estimation/_magnus_kernels.py",
                  "trajectory/_strapdown_kernels.py", "ins/_kernels.py", "kernels.py")

#: A background warm-up younger than this is taken to be still running [s].
_RUNNING_FOR = 600.0


def _numba_available() -> bool:
    return not os.environ.get("NAVSOFE_NO_NUMBA") and importlib.util.find_spec("numba") is not None


def _writable(d: Path) -> bool:
    """Whether files can be made in d (or in its parent, to create it)."""
    return os.access(d if d.is_dir() else d.parent, os.W_OK)


def stamp_path() -> Path:
    """Where the stamp lives: beside numba's cache (``$NUMBA_CACHE_DIR``, else the package's
    ``__pycache__`` when writable, else ``$XDG_CACHE_HOME/navsofe`` or ``~/.cache/navsofe``)."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return Path(env) / "navsofe-kernels.stamp"
    d = _PACKAGE / "__pycache__"
    if _writable(d):
        return d / "navsofe-kernels.stamp"
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "navsofe" / "navsofe-kernels.stamp"


def _signature() -> str:
    """A hash of the kernel sources, the numba installation and the Python version."""
    h = hashlib.sha256(sys.version.encode())
    for rel in KERNEL_MODULES:
        try:
            h.update((_PACKAGE / rel).read_bytes())
        except OSError:
            pass
    spec = importlib.util.find_spec("numba")
    if spec is not None and spec.origin:
        h.update(spec.origin.encode())
        try:
            h.update(str(os.stat(spec.origin).st_mtime_ns).encode())
        except OSError:
            pass
    return h.hexdigest()


def cache_is_warm() -> bool:
    """Whether :func:`warm_up` has run for these kernel sources and this numba."""
    try:
        return stamp_path().read_text().split()[0] == _signature()
    except (OSError, IndexError):
        return False


def start_background_warm_up() -> bool:
    """Start :func:`warm_up` in a detached low-priority process when the cache is cold and
    numba is in use (and none started in the last 10 minutes). Returns whether it started one."""
    if not _numba_available() or cache_is_warm():
        return False
    marker = stamp_path().with_suffix(".running")
    try:
        if time.time() - marker.stat().st_mtime < _RUNNING_FOR:
            return False
    except OSError:
        pass
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text(str(os.getpid()))
        subprocess.Popen([sys.executable, "-m", "navsofe.kernels", "--background"], stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True, close_fds=True)
    except OSError:
        return False
    return True


def _engine_kernels() -> None:
    """The estimation engine's kernels with every argument type the package passes."""
    import numpy as np

    from navsofe.estimation import _kernels
    from navsofe.estimation.covariance import run_covariance
    from navsofe.estimation.problem import FilterDesign, Problem
    from navsofe.estimation.system import Schedule, State, StateSpace, System
    from navsofe.estimation.ud import ud_propagate, ud_update_inplace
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
    for dtype, updates in ((np.float64, ("ud", "joseph")), (np.float32, ("ud", "joseph"))):
        for update in updates:
            design = FilterDesign(system, np.eye(n), matched=True, update=update)
            design.dtype = dtype
            run_covariance(Problem(system, design, 0.0, 20.0, 1.0, 4.0))  # _matched_kernels, the U-D factor
        U, d = np.eye(3, dtype=dtype), np.ones(3, dtype=dtype)
        h = np.array([1.0, 0.5, 0.0], dtype=dtype)
        ud_update_inplace(U, d, h, 1.0)  # writable h
        h.flags.writeable = False
        ud_update_inplace(U, d, h, 1.0)  # read-only h (a broadcast or a view)
    mismatched = FilterDesign(system, np.eye(n), matched=False)
    run_covariance(Problem(system, mismatched, 0.0, 20.0, 1.0, 4.0))  # _joint_kernels: a mismatched filter
    from navsofe.estimation.budget import make_sources, run_budget

    problem = Problem(system, FilterDesign(system, np.eye(n), matched=True), 0.0, 20.0, 1.0, 4.0)
    from navsofe.estimation.montecarlo import run_block

    run_block(problem, 1, range(2))  # _ekf_kernels: the per-run EKF on carried U-D factors
    labels = list(states.names)
    run_budget(problem, make_sources(problem, labels, labels))  # _budget_kernels: the compiled pass
    joseph = Problem(system, FilterDesign(system, np.eye(n), matched=True, update="joseph"), 0.0, 20.0, 1.0, 4.0)
    run_budget(joseph, make_sources(joseph, labels, labels))  # _budget_kernels: the event loop's stack
    _kernels.ud_factor_semidefinite(np.eye(3))
    from navsofe.estimation.batch_discretize import discretize_blocks

    Z = np.zeros((1, 2, 2))  # the time-varying models' many-step discretisation
    discretize_blocks(Z, np.ones((1, 2, 1)), -np.ones((1, 1)), Z + np.eye(2), np.ones((1, 1)), np.ones(1))
    from navsofe.estimation._magnus_kernels import magnus6_effective

    node = (Z, np.ones((1, 2, 1)), -np.ones((1, 1)), Z + np.eye(2), np.ones((1, 1)))
    magnus6_effective([node] * 3, np.ones(1), np.zeros(1, dtype=np.int64))  # the Magnus steps' effective model
    Ub, db = np.tile(np.eye(3), (2, 1, 1)), np.ones((2, 3))
    ud_update_inplace(Ub, db, np.ones(3), 1.0, mask=np.array([True, False]))  # batched, masked
    ud_update_inplace(Ub, db, np.ones(3), 1.0)  # batched
    hb, rb = np.ones((2, 3)), np.ones(2)
    hb.flags.writeable = rb.flags.writeable = False
    ud_update_inplace(Ub, db, hb, rb, mask=np.array([True, True]))  # batched, read-only rows and variances
    ud_update_inplace(Ub, db, np.ones((2, 3)), np.ones(2), mask=np.array([True, False]))  # per-member rows
    Ub32, db32 = Ub.astype(np.float32), db.astype(np.float32)
    hb32, rb32 = np.ones((2, 3), dtype=np.float32), np.ones(2, dtype=np.float32)
    hb32.flags.writeable = rb32.flags.writeable = False
    ud_update_inplace(Ub32, db32, hb32, rb32, mask=np.array([True, True]))  # float32 batch, read-only rows
    from navsofe.estimation import _ekf_kernels

    _ekf_kernels.covariance_runs(np.ascontiguousarray(np.swapaxes(Ub, 1, 2)), db, np.arange(3),
                                 np.empty((2, 3, 3)))  # the carried U-D EKF's covariances (a reset, a handover)
    ud_propagate(np.eye(3), np.ones(3), np.eye(3), np.eye(3))  # the MWGS kernel, as ud_propagate calls it
    w = [np.empty(3) for _ in range(3)]
    _kernels.bierman_rows(np.eye(3), np.ones(3), np.ones(3), 1.0, *w, np.empty(3, dtype=np.int64))  # L = U^T stored
    _chain_kernels_warm_up()


def _chain_kernels_warm_up() -> None:
    """The filter chain's compiled steps (:mod:`navsofe.estimation._chain_kernels`) on a
    three-state truth, a two-state first filter and a two-state second filter."""
    import numpy as np

    from navsofe.estimation.chain import (
        FilterChain,
        LinkedMeasurement,
        SecondFilter,
        run_chain_covariance,
    )
    from navsofe.estimation.problem import FilterDesign, Problem
    from navsofe.estimation.system import Schedule, State, StateSpace, System
    from navsofe.models.base import LinearMeasurement, LinearTimeInvariant

    def space(prefix, k):
        return StateSpace([State(f"s{i}", "1") for i in range(k)], prefix)

    Ft = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -0.1]])
    truth = System(LinearTimeInvariant(space("t", 3), Ft, np.diag([0.0, 1e-3, 1e-2]), np.eye(3)),
                   [LinearMeasurement("z", np.array([[1.0, 0.0, 1.0]]), 1.0, Schedule(period=1.0))])
    first = System(LinearTimeInvariant(space("r", 2), np.array([[0.0, 1.0], [0.0, 0.0]]), np.diag([0.0, 1e-2]),
                                       np.eye(2)),
                   [LinearMeasurement("z", np.array([[1.0, 0.0]]), 1.0, Schedule(period=1.0))])
    link = LinkedMeasurement("o", Schedule(period=2.0), lambda t: ["p"],
                             lambda t: (np.zeros((1, 3)), np.array([[1.0, 0.0]]), np.zeros((1, 1))),
                             lambda t, p1: (np.array([[1.0, 0.0]]), np.array([[p1[0, 0]]])))
    second = SecondFilter(LinearTimeInvariant(space("i", 2), np.array([[0.0, 0.0], [0.0, -0.1]]), np.eye(2) * 1e-3,
                                              np.eye(2)), np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
                          np.array([[0.0, 0.0], [1.0, 0.0]]), [link])
    chain = FilterChain(Problem(truth, FilterDesign(first, np.array([[1.0, 0, 0], [0, 1, 0]])), 0.0, 6.0, 1.0, 2.0),
                        second)
    # the time line by compiled segments (chain_driver.run_ops, which links the chain's kernels in);
    # the kernels called one by one (the opt-in split chain, the tests' step-by-step reference)
    # compile at their first use (2.5 s of CPU kept out of here: docs/benchmarks.md, phase 8 p-chainloop)
    run_chain_covariance(chain, path="compiled")


def _ins_kernels() -> None:
    """The strapdown and the recorded-data filter: two seconds at rest, then a slow drive."""
    import numpy as np

    from navsofe.ins.aiding import GnssFixes, Nhc, Zupt
    from navsofe.ins.errorstate import StateLayout, initial_covariance
    from navsofe.ins.imu_data import ImuData
    from navsofe.ins.imu_model import ImuErrorModel, TriadModel
    from navsofe.ins.integration import EngineSettings, IntegrationEngine
    from navsofe.ins.navstate import NavState
    from navsofe.trajectory.strapdown import strapdown

    t = np.arange(401) * 0.01
    accel = np.tile([0.0, 0.0, -9.8], (len(t), 1))
    accel[200:, 0] = 0.1
    imu = ImuData(t, np.zeros((len(t), 3)), accel)
    dth, dv = imu.increments(np.arange(0.0, 2.0, 0.01))
    for vertical in ("free", "reference"):
        strapdown(dth, dv, 0.01, 0.7, 0.1, 10.0, 0.0, np.zeros(3), 0.0, 0.0, 0.0, vertical=vertical,
                  alt_ref=np.full(len(dth) + 1, 10.0))
    model = ImuErrorModel(TriadModel(np.array([1e-3, 1e-3, 1e-3]), 1e-3, bias_rw=1e-6),
                          TriadModel(0.01, 0.05, bias_rw=1e-5))
    for layout in (StateLayout(), StateLayout(scale_factors=True, clock=True)):
        nav = NavState(0.0, 0.7, 0.1, 10.0, 0.0, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        P0 = initial_covariance(layout, model, np.ones(3), np.full(3, 0.1), np.full(3, 0.01))
        eng = IntegrationEngine(EngineSettings(layout, model, 0.01, 0.05), imu, nav, P0)
        times = np.arange(0.2, 4.0, 0.2)
        k = len(times)
        fixes = GnssFixes(times, np.full(k, 0.7), np.full(k, 0.1), np.full(k, 10.0), np.zeros((k, 3)),
                          np.tile(np.eye(3) + 0.1, (k, 1, 1)), np.tile(np.eye(3) * 0.01, (k, 1, 1)),
                          np.array([0.0, 0.1, 0.0]), vel_latency=0.1)
        eng.run(times, [fixes, Zupt(imu, 1.0, 0.1, 0.1, 0.01, 1e-3), Nhc((0.1, 0.1), min_speed=0.0)])
    # the error dynamics called on their own (tests/ins/test_kernels.py)
    from navsofe.ins import _kernels

    lam_g, q_g = map(float, model.gyro.bias_dynamics())
    lam_a, q_a = map(float, model.accel.bias_dynamics())
    F, Q = np.zeros((15, 15)), np.zeros((15, 15))
    _kernels.error_dynamics_into(F, Q, 0.8, 350.0, 1.0, 2.0, 3.0, np.ones(3), np.eye(3), np.ones(3), np.ones(3), False,
                                 -1, lam_g, q_g, lam_a, q_a, np.full(3, 1e-6), np.full(3, 1e-4), 4.0, 0.1)


_PARTS = {"engine": "_engine_kernels", "ins": "_ins_kernels"}


def _compile_parts(parts: list[str], verbose: bool) -> list[str]:
    """Call the kernels of ``parts`` (keys of ``_PARTS``) in this process; return the navsofe
    kernels numba compiled (the rest it loaded from its cache)."""
    from numba.core import event

    compiled: list[str] = []

    class _Listener(event.Listener):
        def on_start(self, ev):
            pass

        def on_end(self, ev):
            func = getattr(ev.data.get("dispatcher"), "py_func", None)
            if func is not None and func.__module__.startswith("navsofe"):
                compiled.append(f"{func.__module__}.{func.__qualname__}")
                if verbose:
                    print(f"  compiled {compiled[-1]}", flush=True)

    listener = _Listener()
    event.register("numba:compile", listener)
    try:
        for part in parts:
            globals()[_PARTS[part]]()
    finally:
        event.unregister("numba:compile", listener)
    return compiled


def _compile_in_two_processes(verbose: bool) -> list[str]:
    """The INS kernels in a child process while this one compiles the engine's: numba compiles
    on one core, and each kernel's cache file is written under its own name, so two processes
    halve the wall time on a two-core machine. If the child fails, its part is compiled here."""
    child = subprocess.Popen([sys.executable, "-m", "navsofe.kernels", "--part", "ins"],
                             stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        compiled = _compile_parts(["engine"], verbose)
    finally:
        out, _ = child.communicate()
    names = [line.split(None, 1)[1] for line in out.splitlines() if line.startswith("compiled ")]
    if child.returncode != 0:
        return compiled + _compile_parts(["ins"], verbose)
    if verbose:
        for name in names:
            print(f"  compiled {name}", flush=True)
    return compiled + names


def warm_up(verbose: bool = False, jobs: int | None = None) -> dict:
    """Call every kernel once (module docstring), then write the stamp. ``jobs`` processes
    (default: two where the machine has two cores or more) share the compilation. Returns
    ``{"seconds": s, "compiled": [kernel names compiled here], "stamp": path}``."""
    from navsofe._numba import HAVE_NUMBA

    t0 = time.perf_counter()
    compiled: list[str] = []
    if jobs is None:
        jobs = 2 if (os.cpu_count() or 1) >= 2 else 1
    if HAVE_NUMBA:
        if jobs >= 2:
            compiled = _compile_in_two_processes(verbose)
        else:
            compiled = _compile_parts(list(_PARTS), verbose)
    stamp = stamp_path()
    if HAVE_NUMBA:
        try:
            stamp.parent.mkdir(parents=True, exist_ok=True)
            stamp.write_text(f"{_signature()}\n")
            stamp.with_suffix(".running").unlink(missing_ok=True)
        except OSError:
            pass
    return {"seconds": time.perf_counter() - t0, "compiled": compiled, "stamp": str(stamp)}


def main(argv: list[str] | None = None) -> int:  # pragma: no cover - run as a process
    args = sys.argv[1:] if argv is None else argv
    if "--part" in args:  # one part, for warm_up's second process: prints what it compiled
        part = args[args.index("--part") + 1]
        for name in _compile_parts([part], verbose=False):
            print(f"compiled {name}", flush=True)
        return 0
    quiet = "--background" in args
    if quiet and hasattr(os, "nice"):
        os.nice(10)  # behind the user's own work
    rep = warm_up(verbose=not quiet)
    if not quiet:
        print(f"navsofe kernels ready in {rep['seconds']:.1f} s ({len(rep['compiled'])} compiled, the rest "
              f"loaded from numba's cache); stamp {rep['stamp']}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
