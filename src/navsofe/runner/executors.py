"""Where Monte Carlo blocks run: in this process, in local worker processes, or on Dask.

Every executor yields finished :class:`~navsofe.estimation.montecarlo.BlockResult` objects
as they complete; the caller combines them in block order, so the numbers do not depend
on the executor.
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.connection as mp_connection
import os
import signal
from collections.abc import Iterator, Sequence

import cloudpickle

from navsofe.estimation.montecarlo import BlockResult, run_block, run_blocks
from navsofe.estimation.problem import Prepared, Problem

#: The default block kernel: (prepare, run) with ``run(problem, seed, runs, block, prepared)``.
#: Another study (a filter chain: :func:`navsofe.estimation.chain.run_chain_block`) passes its own.
PROBLEM_KERNEL = (Prepared, run_block)

#: Consecutive blocks of the default kernel run side by side in one process
#: (:func:`navsofe.estimation.montecarlo.run_blocks`: the transitions and a shared filter's
#: covariance computed once per step for all of them) up to this many runs together.
GROUP_RUNS = 256


def block_groups(blocks: Sequence[tuple[int, int, int]], kernel=PROBLEM_KERNEL, parts: int = 1,
                 max_runs: int = GROUP_RUNS) -> list[list[tuple[int, int, int]]]:
    """Consecutive blocks grouped to run side by side: at most ``max_runs`` runs and about
    ``len(blocks) / parts`` blocks a group (``parts``: the worker processes to keep busy); one
    block a group for another kernel than :data:`PROBLEM_KERNEL`."""
    blocks = list(blocks)
    if kernel[1] is not run_block:
        return [[b] for b in blocks]
    per = max(1, -(-len(blocks) // max(parts, 1)))
    groups: list[list[tuple[int, int, int]]] = []
    for b in blocks:
        g = groups[-1] if groups else None
        if g is None or len(g) >= per or sum(z - a for _, a, z in g) + b[2] - b[1] > max_runs:
            groups.append([b])
        else:
            g.append(b)
    return groups


def default_workers(problem: Problem, blocks: Sequence[tuple[int, int, int]], kernel=PROBLEM_KERNEL) -> int:
    """Local worker processes when the caller and the scenario name none.

    One when the study's blocks make one group (:func:`block_groups`) and the truth's or the
    filter's dynamics vary in time: the per-step work the runs share (the discretisation of
    Phi and Qd, the linearised filter's covariance and gains) is then most of the study, and
    every worker process would repeat it (``ln93-fighter``, 100 runs in two blocks on two
    cores: one process 5.4-5.8 CPU s, two workers 8.6-9.0 CPU s; docs/benchmarks.md). Else the
    CPUs.
    """
    cpus = os.cpu_count() or 1
    dyn = (problem.truth.dynamics, problem.filter.system.dynamics) if kernel is PROBLEM_KERNEL else ()
    if dyn and len(block_groups(blocks, kernel)) <= 1 and not all(d.time_invariant for d in dyn):
        return 1
    return cpus


def _run_group(problem: Problem, seed: int, group, kernel, prep) -> list[BlockResult]:
    """The results of a group of blocks (:func:`block_groups`), in order."""
    run = kernel[1]
    if len(group) > 1 and run is run_block:
        return run_blocks(problem, seed, [(b, range(a, z)) for b, a, z in group], prep)
    return [run(problem, seed, range(a, z), b, prep) for b, a, z in group]


def _worker_main(conn, payload: bytes) -> None:
    """A worker process: build the problem once, then run each block the parent sends,
    ``(seed, group)`` with group a list of (block, start, stop) (:func:`block_groups`), and send
    back ``("ok", results)`` or ``("error", exception)``; ``None`` (or the parent gone) ends it."""
    # Ctrl-C reaches the whole process group: the parent alone handles it (it ends the
    # workers at once), so a worker neither prints a traceback nor finishes its block
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        problem, kernel = cloudpickle.loads(payload)
        prep, failed = kernel[0](problem), None
    except BaseException as exc:  # reported with the first block
        failed = exc
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        seed, group = task
        try:
            if failed is not None:
                raise failed
            msg = ("ok", _run_group(problem, seed, group, kernel, prep))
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
        Each block's sums, in the order given (consecutive blocks run side by side,
        :func:`block_groups`, and come out together).
    """
    prep = kernel[0](problem)
    for group in block_groups(blocks, kernel):
        yield from _run_group(problem, seed, group, kernel, prep)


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
    todo = block_groups(blocks, kernel, workers)[::-1]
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
                conn.send((seed, todo.pop()))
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
                    conn.send((seed, todo.pop()))
                    busy.add(conn)
                yield from value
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
