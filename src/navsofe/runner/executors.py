"""Where Monte Carlo blocks run: in this process, in local worker processes, or on Dask.

Every executor yields finished :class:`~navsofe.estimation.montecarlo.BlockResult` objects
as they complete; the caller combines them in block order, so the numbers do not depend
on the executor.
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.connection as mp_connection
import signal
from collections.abc import Iterator, Sequence

import cloudpickle

from navsofe.estimation.montecarlo import BlockResult, run_block
from navsofe.estimation.problem import Prepared, Problem

#: The default block kernel: (prepare, run) with ``run(problem, seed, runs, block, prepared)``.
#: Another study (a filter chain: :func:`navsofe.estimation.chain.run_chain_block`) passes its own.
PROBLEM_KERNEL = (Prepared, run_block)


def _worker_main(conn, payload: bytes) -> None:
    """A worker process: build the problem once, then run each block the parent sends,
    ``(seed, block, start, stop)``, and send back ``("ok", result)`` or ``("error", exception)``;
    ``None`` (or the parent gone) ends it."""
    # Ctrl-C reaches the whole process group: the parent alone handles it (it ends the
    # workers at once), so a worker neither prints a traceback nor finishes its block
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        problem, (prepare, run) = cloudpickle.loads(payload)
        prep, failed = prepare(problem), None
    except BaseException as exc:  # reported with the first block
        failed = exc
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        seed, block, start, stop = task
        try:
            if failed is not None:
                raise failed
            msg = ("ok", run(problem, seed, range(start, stop), block, prep))
        except Exception as exc:
            msg = ("error", exc)
        try:
            conn.send(msg)
        except Exception:  # an exception that does not pickle
            conn.send(("error", RuntimeError(f"{type(msg[1]).__name__}: {msg[1]}")))


def run_serial(problem: Problem, seed: int, blocks: Sequence[tuple[int, int, int]],
               kernel=PROBLEM_KERNEL) -> Iterator[BlockResult]:
    """Run Monte Carlo blocks one after the other in this process.

    Parameters
    ----------
    problem : Problem
        The problem of every block.
    seed : int
        The study's seed.
    blocks : sequence of (int, int, int)
        (block number, first run, end run) of each block.
    kernel : tuple of (callable, callable), optional
        ``(prepare, run)`` of a block (default :data:`PROBLEM_KERNEL`).

    Yields
    ------
    BlockResult
        Each block's sums, in the order given.
    """
    prepare, run = kernel
    prep = prepare(problem)
    for b, a, z in blocks:
        yield run(problem, seed, range(a, z), b, prep)


def run_processes(problem: Problem, seed: int, blocks: Sequence[tuple[int, int, int]], workers: int,
                  kernel=PROBLEM_KERNEL) -> Iterator[BlockResult]:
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
    kernel : tuple of (callable, callable), optional
        ``(prepare, run)`` of a block (default :data:`PROBLEM_KERNEL`).

    Yields
    ------
    BlockResult
        Each block's sums as it finishes (:func:`navsofe.estimation.combine_blocks` merges them
        in block order, so the result does not depend on the order).
    """
    payload = cloudpickle.dumps((problem, kernel))
    # fork (POSIX): workers inherit the imported modules, start fast, and plain scripts
    # without an ``if __name__ == "__main__"`` guard work; spawn elsewhere.
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    # One pipe per worker and no helper threads: this generator alone sends blocks and reads
    # results, so an interrupt (Ctrl-C) or the caller closing it ends the workers at once, and
    # nothing is left to wait for at exit (a pool's manager thread can wait for ever on the
    # half-sent result of a killed worker).
    todo = list(blocks)[::-1]
    procs: dict = {}  # connection -> process
    busy: set = set()
    try:
        for _ in range(min(workers, len(todo))):
            conn, child = ctx.Pipe()
            proc = ctx.Process(target=_worker_main, args=(child, payload), daemon=True)
            proc.start()
            child.close()
            procs[conn] = proc
        for conn in procs:
            if todo:
                conn.send((seed, *todo.pop()))
                busy.add(conn)
        while busy:
            sentinels = {procs[c].sentinel: c for c in busy}
            ready = mp_connection.wait([*busy, *sentinels])
            for conn in [r for r in ready if r in busy]:
                try:
                    kind, value = conn.recv()
                except (EOFError, OSError):
                    raise RuntimeError(f"Monte Carlo worker process {procs[conn].pid} ended unexpectedly "
                                       f"(exit code {procs[conn].exitcode})") from None
                busy.discard(conn)
                if kind == "error":
                    raise value
                if todo:
                    conn.send((seed, *todo.pop()))
                    busy.add(conn)
                yield value
            for s_ in ready:
                conn = sentinels.get(s_)
                if conn is not None and conn in busy and not conn.poll():
                    raise RuntimeError(f"Monte Carlo worker process {procs[conn].pid} ended unexpectedly "
                                       f"(exit code {procs[conn].exitcode})")
        for conn in procs:
            conn.send(None)
        for proc in procs.values():
            proc.join(timeout=5.0)
    finally:
        # interrupted, failed or closed early: end the workers now (finished blocks are saved;
        # the running ones run again on ``--resume``)
        for proc in procs.values():
            if proc.is_alive():
                proc.terminate()
        for proc in procs.values():
            proc.join(timeout=1.0)
        for conn in procs:
            conn.close()


def _dask_block(payload: bytes, seed: int, block: int, start: int, stop: int) -> BlockResult:
    problem, (_prepare, run) = cloudpickle.loads(payload)
    return run(problem, seed, range(start, stop), block, None)


def run_dask(problem: Problem, seed: int, blocks: Sequence[tuple[int, int, int]], scheduler,
             kernel=PROBLEM_KERNEL) -> Iterator[BlockResult]:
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
    kernel : tuple of (callable, callable), optional
        ``(prepare, run)`` of a block (default :data:`PROBLEM_KERNEL`).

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
        payload = client.scatter(cloudpickle.dumps((problem, kernel)), broadcast=True)
        futs = [client.submit(_dask_block, payload, seed, b, a, z, pure=False) for b, a, z in blocks]
        for f in das_completed(futs):
            yield f.result()
    finally:
        if own:
            client.close()
