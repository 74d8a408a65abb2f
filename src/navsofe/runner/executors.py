"""Where Monte Carlo blocks run: in this process, in local worker processes, or on Dask.

Every executor yields finished :class:`~navsofe.estimation.montecarlo.BlockResult` objects
as they complete; the caller combines them in block order, so the numbers do not depend
on the executor.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

import cloudpickle

from navsofe.estimation.montecarlo import BlockResult, run_block
from navsofe.estimation.problem import Prepared, Problem

_WORKER: dict = {}


def _init_worker(payload: bytes) -> None:
    # Ctrl-C reaches the whole process group: the parent alone handles it (it stops the
    # workers at once, below), so a worker neither prints a traceback nor finishes its block
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    problem = cloudpickle.loads(payload)
    _WORKER["problem"] = problem
    _WORKER["prepared"] = Prepared(problem)


def _worker_block(seed: int, block: int, start: int, stop: int) -> BlockResult:
    return run_block(_WORKER["problem"], seed, range(start, stop), block, _WORKER["prepared"])


def run_serial(problem: Problem, seed: int, blocks: Sequence[tuple[int, int, int]]) -> Iterator[BlockResult]:
    """Run Monte Carlo blocks one after the other in this process.

    Parameters
    ----------
    problem : Problem
        The problem of every block.
    seed : int
        The study's seed.
    blocks : sequence of (int, int, int)
        (block number, first run, end run) of each block.

    Yields
    ------
    BlockResult
        Each block's sums, in the order given.
    """
    prep = Prepared(problem)
    for b, a, z in blocks:
        yield run_block(problem, seed, range(a, z), b, prep)


def run_processes(problem: Problem, seed: int, blocks: Sequence[tuple[int, int, int]], workers: int) -> Iterator[BlockResult]:
    """Run Monte Carlo blocks on local worker processes.

    Parameters
    ----------
    problem : Problem
        The problem of every block (sent to each worker once, pickled).
    seed : int
        The study's seed.
    blocks : sequence of (int, int, int)
        (block number, first run, end run) of each block.
    workers : int
        Worker processes (fork on POSIX, spawn elsewhere).

    Yields
    ------
    BlockResult
        Each block's sums as it finishes (:func:`navsofe.estimation.combine_blocks` merges them
        in block order, so the result does not depend on the order).
    """
    payload = cloudpickle.dumps(problem)
    # fork (POSIX): workers inherit the imported modules, start fast, and plain scripts
    # without an ``if __name__ == "__main__"`` guard work; spawn elsewhere.
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(payload,)) as pool:
        futs = [pool.submit(_worker_block, seed, b, a, z) for b, a, z in blocks]
        try:
            for f in as_completed(futs):
                yield f.result()
        except BaseException:  # interrupted (Ctrl-C), or the caller stopped: end the workers now
            _stop_workers(pool)
            raise
        finally:
            for f in futs:
                f.cancel()


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's worker processes instead of waiting for their running blocks (the
    finished ones are already saved; the running ones run again on ``--resume``)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(timeout=1.0)


def _dask_block(payload: bytes, seed: int, block: int, start: int, stop: int) -> BlockResult:
    problem = cloudpickle.loads(payload)
    return run_block(problem, seed, range(start, stop), block)


def run_dask(problem: Problem, seed: int, blocks: Sequence[tuple[int, int, int]], scheduler) -> Iterator[BlockResult]:
    """Run Monte Carlo blocks on a Dask distributed cluster.

    Parameters
    ----------
    problem : Problem
        The problem of every block (scattered to the workers once).
    seed : int
        The study's seed.
    blocks : sequence of (int, int, int)
        (block number, first run, end run) of each block.
    scheduler : str or distributed.Client
        A scheduler address or a client.

    Yields
    ------
    BlockResult
        Each block's sums as it finishes.
    """
    from distributed import Client
    from distributed import as_completed as das_completed

    own = not isinstance(scheduler, Client)
    client = Client(scheduler) if own else scheduler
    try:
        payload = client.scatter(cloudpickle.dumps(problem), broadcast=True)
        futs = [client.submit(_dask_block, payload, seed, b, a, z, pure=False) for b, a, z in blocks]
        for f in das_completed(futs):
            yield f.result()
    finally:
        if own:
            client.close()
