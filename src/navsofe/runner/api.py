"""``navsofe.run``: run a scenario in covariance or Monte Carlo mode and return the Dataset."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import xarray as xr

from navsofe.errors import UserError
from navsofe.estimation.covariance import run_covariance
from navsofe.estimation.montecarlo import combine_blocks
from navsofe.estimation.problem import Prepared
from navsofe.estimation.second_order import second_order_applies
from navsofe.io.results import covariance_dataset, montecarlo_dataset, write_results
from navsofe.runner.checkpoint import Checkpoint
from navsofe.runner.executors import default_workers, run_dask, run_processes, run_serial
from navsofe.runner.fault_report import add_fault_results
from navsofe.scenarios.loader import Scenario, load_scenario


def _progress_enabled(progress: bool | None) -> bool:
    if progress is not None:
        return progress
    return sys.stderr.isatty()


def _run_blocks(sc, problem, kernel: tuple, filt: str, seed: int, runs: int, batch: int, out, resume: bool,
                scheduler, workers, show: bool, block_type: type | None = None):
    """Run a Monte Carlo study's blocks of ``batch`` runs on the chosen executor, checkpointed beside
    ``out``: (every block's result, the checkpoint or None). ``kernel`` is () for a Problem or
    ((prepare, run),) for another study (a filter chain)."""
    blocks = [(b, a, min(a + batch, runs)) for b, a in enumerate(range(0, runs, batch))]
    ck = None
    finished = {}
    if out is not None:
        manifest = {"scenario": sc.name, "source": sc.source, "seed": seed, "runs": runs, "batch": batch,
                    "scenario_hash": hashlib.sha256(json.dumps(sc.spec, sort_keys=True, default=str)
                                                    .encode()).hexdigest()[:16],
                    "filter": filt}
        ck = Checkpoint(out, manifest, resume, *((block_type,) if block_type is not None else ()))
        finished = ck.done() if resume else {}
    todo = [b for b in blocks if b[0] not in finished]
    if scheduler is not None:
        it = run_dask(problem, seed, todo, scheduler, *kernel)
    else:
        nw = workers if workers is not None else (sc.run.workers or default_workers(problem, todo, *kernel))
        nw = max(1, min(nw, len(todo)))
        it = run_serial(problem, seed, todo, *kernel) if nw == 1 else run_processes(problem, seed, todo, nw, *kernel)
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=runs, initial=sum(r.n_runs for r in finished.values()), unit="run",
                   desc=f"{sc.name} Monte Carlo", leave=False)
    try:
        for res in it:
            finished[res.block] = res
            if ck is not None:
                ck.save(res)
            if bar is not None:
                bar.update(res.n_runs)
    finally:
        it.close()  # an interrupt here stops the executor's workers now, not at exit
    if bar is not None:
        bar.close()
    return list(finished.values()), ck


def run(
    scenario: str | Path | Scenario,
    mode: str | None = None,
    runs: int | None = None,
    seed: int | None = None,
    scheduler=None,
    out: str | Path | None = None,
    resume: bool = False,
    workers: int | None = None,
    batch: int | None = None,
    progress: bool | None = None,
) -> xr.Dataset:
    """Run ``scenario``: a covariance analysis or a Monte Carlo study.

    Parameters
    ----------
    scenario : str, Path or Scenario
        A shipped scenario's name, a TOML path or a loaded :class:`~navsofe.scenarios.loader.Scenario`.
    mode : {"covariance", "montecarlo"}, optional
        Default: the scenario's ``[run] mode``.
    runs : int, optional
        Monte Carlo runs (default the scenario's).
    seed : int, optional
        Monte Carlo seed; each run's streams depend on it and the run's number only
        (:func:`navsofe.estimation.run_streams`).
    scheduler : str or distributed.Client, optional
        A Dask scheduler address or client: the blocks run there.
    out : str or Path, optional
        Write the netCDF results there; Monte Carlo blocks are checkpointed beside it.
    resume : bool
        Continue an interrupted Monte Carlo study from its checkpoints.
    workers : int, optional
        Local worker processes (default: the scenario's ``[run] workers``, else the number of
        CPUs, one for a single block or a time-varying study whose blocks run side by side in
        one process, :func:`navsofe.runner.executors.default_workers`).
    batch : int, optional
        Runs per block (the block size changes no number of the result).
    progress : bool, optional
        Show a progress bar (default: when standard error is a terminal).

    Returns
    -------
    xarray.Dataset
        The results (layout: :mod:`navsofe.io.results`), with the run's settings in ``attrs``.

    Raises
    ------
    navsofe.errors.UserError
        For a bad scenario or setting (one line).
    """
    sc = load_scenario(scenario)
    mode = mode or sc.run.mode
    if mode not in ("covariance", "montecarlo"):
        raise UserError(f"mode must be 'covariance' or 'montecarlo', got {mode!r}")
    seed = sc.run.seed if seed is None else int(seed)
    runs = sc.run.runs if runs is None else int(runs)
    batch = sc.run.batch if batch is None else int(batch)
    if runs < 1 or batch < 1:
        raise UserError("runs and batch must be positive")
    problem = sc.problem()
    if problem.truth_dynamics != "linear" and mode != "montecarlo":
        raise UserError(f"[truth] dynamics = {problem.truth_dynamics!r} is a Monte Carlo truth: run mode "
                        "'montecarlo' (covariance analysis propagates the linear error model)")
    t_start = time.perf_counter()
    show = _progress_enabled(progress)

    from navsofe.scenarios.cascade import is_cascade

    if is_cascade(sc):  # receiver filter -> INS filter (navsofe.runner.cascade)
        from navsofe.runner.cascade import run_cascade

        held = []

        def farm(chain, kernel, block_type):  # the chain's blocks through the same executors and checkpoints
            finished, ck = _run_blocks(sc, chain, (kernel,), "filter-chain", seed, runs, batch, out, resume,
                                       scheduler, workers, show, block_type)
            held.append(ck)
            return finished

        ds = run_cascade(sc, mode, runs, seed, batch, farm=farm)
        ck_finish = held[0] if held else None
    elif mode == "covariance":
        bar = None
        if show:
            from tqdm import tqdm

            bar = tqdm(total=round(sc.t_end - sc.t0), unit="s", desc=f"{sc.name} covariance", leave=False)
            last = [sc.t0]

            def tick(t: float) -> None:
                step = round(t - last[0])
                if step >= 1:
                    bar.update(step)
                    last[0] = t
        res = run_covariance(problem, progress=tick if show else None)
        if bar is not None:
            bar.close()
        ds = add_fault_results(covariance_dataset(res, problem.truth.states), problem)
    else:
        prep = Prepared(problem)
        filt = f"{problem.filter.update}/{np.dtype(problem.filter.dtype).name}/{problem.filter.linearization}"
        finished, ck_finish = _run_blocks(sc, problem, (), filt, seed, runs, batch, out, resume, scheduler,
                                          workers, show)
        mc = combine_blocks(prep, finished)
        ds = add_fault_results(montecarlo_dataset(mc), problem, mc)

    elapsed = time.perf_counter() - t_start
    from navsofe import __version__

    ds.attrs.update({
        "title": f"navsofe {mode} analysis of {sc.name}",
        "scenario": sc.name,
        "scenario_description": sc.description,
        "scenario_source": sc.source,
        "scenario_spec": json.dumps(sc.spec, sort_keys=True, default=str),
        "mode": mode,
        "seed": seed,
        "runs": runs if mode == "montecarlo" else 1,
        "batch": batch,
        "filter_update": problem.filter.update,
        "filter_precision": np.dtype(problem.filter.dtype).name,
        "filter_linearization": problem.filter.linearization,
        "filter_path": problem.filter.path,
        "filter_matched": int(problem.filter.matched),
        **({"truth_dynamics": problem.truth_dynamics} if problem.truth_dynamics != "linear" else {}),
        **({"filter_second_order": "on"} if mode == "montecarlo" and second_order_applies(
            problem.filter.second_order, problem.filter.linearization, problem.truth_dynamics != "linear") else {}),
        "stages": json.dumps([list(s) for s in sc.stages]),
        "navsofe_version": __version__,
        "run_time_s": round(elapsed, 4),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.node()} {platform.machine()} ({os.cpu_count()} CPUs)",
    })
    if is_cascade(sc):  # the filters are the chain's, not the scenario's [filter]
        ds.attrs.update({"filter_path": "filter-chain", "filter_matched": 0, "filter_update": "joseph"})
    if out is not None:
        write_results(ds, out)
        if mode == "montecarlo" and ck_finish is not None:
            ck_finish.finish()
    return ds
