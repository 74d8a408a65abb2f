"""Independent steps of a compiled kernel on several cores: the step axis split over threads.

The compiled kernels release the GIL (``nogil=True``, :mod:`navsofe._numba`), so a stack of K
independent steps (a window of a time-varying model's steps, :mod:`.batch_discretize`) runs
as a few contiguous chunks in threads at once, each writing its own slice of the outputs: the
same numbers bit for bit as one call, whatever the split (each step reads only its own inputs).

Threads are used in the main process only (a Monte Carlo worker process already shares the
cores with its siblings) and for stacks long enough to pay for the hand-over
(:data:`MIN_STEPS_PER_THREAD`); ``NAVSOFE_KERNEL_THREADS`` sets their number (1: none).
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ThreadPoolExecutor

__all__ = ["MIN_STEPS_PER_THREAD", "kernel_threads", "pipeline_pool", "prefetch_pool", "run_split"]

#: fewest steps a thread is given (below this the stack runs in one call)
MIN_STEPS_PER_THREAD = 32
#: thread pools by (process id, size; size 0: the prefetch thread): a forked child inherits the parent's pool object but not
#: its threads, so it makes its own
_POOL: dict[tuple[int, int], ThreadPoolExecutor] = {}


def kernel_threads(k: int) -> int:
    """Threads for a stack of ``k`` independent steps: ``NAVSOFE_KERNEL_THREADS`` when set,
    else the cores (at most 4), 1 in a worker process, and at most k / MIN_STEPS_PER_THREAD."""
    env = os.environ.get("NAVSOFE_KERNEL_THREADS")
    if env:
        try:
            n = max(int(env), 1)
        except ValueError:
            n = 1
    elif multiprocessing.parent_process() is not None:
        n = 1
    else:
        n = min(os.cpu_count() or 1, 4)
    return max(1, min(n, k // MIN_STEPS_PER_THREAD))


def prefetch_pool() -> ThreadPoolExecutor | None:
    """One background thread (per process) in which a time-varying model's next window of
    steps is discretised while the engine propagates the current one
    (:class:`~navsofe.estimation.batch_discretize.PlannedDiscretizer`); None where the kernels
    get no threads (:func:`kernel_threads`: a worker process, one core, or
    ``NAVSOFE_KERNEL_THREADS=1``)."""
    if kernel_threads(1 << 30) <= 1:
        return None
    key = (os.getpid(), 0)
    pool = _POOL.get(key)
    if pool is None:
        pool = _POOL[key] = ThreadPoolExecutor(max_workers=1, thread_name_prefix="navsofe-prefetch")
    return pool


def run_split(kernel, k: int, stacked: tuple, shared: tuple, outputs: tuple, order) -> None:
    """Call ``kernel(*args)`` on contiguous chunks of the step axis at once.

    Parameters
    ----------
    kernel : callable
        The compiled kernel (outputs filled in place).
    k : int
        Length of the step axis (the first axis of every array in ``stacked`` and ``outputs``).
    stacked, shared, outputs : tuple
        Inputs with the step axis, inputs without it, outputs with it.
    order : callable
        ``order(stacked_chunk, shared, outputs_chunk) -> args``: the kernel's argument list.
    """
    n = kernel_threads(k)
    if n <= 1:
        kernel(*order(stacked, shared, outputs))
        return
    key = (os.getpid(), n)
    pool = _POOL.get(key)
    if pool is None:
        pool = _POOL[key] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="navsofe-kernel")
    bounds = [k * i // n for i in range(n + 1)]
    jobs = [pool.submit(kernel, *order(tuple(a[lo:hi] for a in stacked), shared, tuple(o[lo:hi] for o in outputs)))
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
    for job in jobs:
        job.result()


def pipeline_pool() -> ThreadPoolExecutor | None:
    """One background thread (per process, apart from :func:`prefetch_pool`'s) in which an
    event loop's compiled kernel runs one chunk of events while the main thread builds the
    next chunk's tables (:func:`~navsofe.estimation.compiled_joint.run_joint`); None where the
    kernels get no threads (:func:`kernel_threads`)."""
    if kernel_threads(1 << 30) <= 1:
        return None
    key = (os.getpid(), -1)
    pool = _POOL.get(key)
    if pool is None:
        pool = _POOL[key] = ThreadPoolExecutor(max_workers=1, thread_name_prefix="navsofe-pipeline")
    return pool
