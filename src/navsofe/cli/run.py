"""``navsofe run SCENARIO``: covariance or Monte Carlo analysis of a scenario."""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
import threading
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a scenario (covariance or Monte Carlo analysis)",
                       description="Run a scenario: a TOML file or the name of a shipped scenario.")
    p.add_argument("scenario", help="scenario TOML file or shipped scenario name (see 'navsofe scenarios')")
    p.add_argument("--mode", choices=["covariance", "montecarlo"], help="analysis mode (default: the scenario's)")
    p.add_argument("--runs", type=int, help="Monte Carlo runs")
    p.add_argument("--seed", type=int, help="random seed of the study")
    p.add_argument("--batch", type=int, help="runs per block (vectorised together; the checkpoint unit)")
    p.add_argument("--workers", type=int, help="local worker processes (default: CPUs; one for a time-varying "
                   "study of at most 256 runs, its blocks side by side)")
    p.add_argument("--out", type=Path, help="output netCDF file (default: <scenario>-<mode>.nc)")
    p.add_argument("--scheduler", help="Dask distributed scheduler address, e.g. tcp://host:8786")
    p.add_argument("--resume", action="store_true", help="continue an interrupted Monte Carlo study")
    p.add_argument("--plots", type=Path, metavar="DIR", help="also write PNG plots into DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from navsofe.errors import UserError
    from navsofe.runner.api import run
    from navsofe.scenarios.loader import load_scenario

    sc = load_scenario(args.scenario)
    mode = args.mode or sc.run.mode
    out = args.out or Path(f"{sc.name}-{mode}.nc")
    for name in ("runs", "batch", "workers"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise UserError(f"--{name} must be a positive integer, got {v}")
    previous = _exit_soon_after_an_interrupt(lambda: _continue_hint(args, sc, mode, out))
    try:
        ds = run(sc, mode=mode, runs=args.runs, seed=args.seed, scheduler=args.scheduler, out=out,
                 resume=args.resume, workers=args.workers, batch=args.batch,
                 progress=False if args.no_progress else None)
    except KeyboardInterrupt:
        _INTERRUPT["handled"] = True
        print(f"navsofe: interrupted; {_continue_hint(args, sc, mode, out)}", file=sys.stderr, flush=True)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    print(f"wrote {out} ({ds.attrs['mode']}, {ds.sizes['time']} outputs, {ds.attrs['run_time_s']:.3f} s)")
    if args.plots:
        from navsofe.plotting.results import plot_results

        files = plot_results(ds, args.plots)
        print(f"wrote {len(files)} plots to {args.plots}")
    return 0


#: Set when the normal interrupt path has printed its line (the watchdog then stays quiet).
_INTERRUPT = {"handled": False}

#: The watchdog's grace after Ctrl-C before it ends the process itself [s].
_INTERRUPT_GRACE_S = 1.5


def _exit_soon_after_an_interrupt(hint):
    """Ctrl-C raises KeyboardInterrupt as usual and also arms a watchdog thread: if the normal
    path (workers ended, ``--resume`` line printed, exit 130) has not finished within
    ``_INTERRUPT_GRACE_S``, the watchdog ends the worker processes, prints the line itself and
    leaves with status 130 (finished blocks are already on disk, written atomically). Installed
    only in the main thread of a console command; returns the previous handler, or None."""
    if threading.current_thread() is not threading.main_thread() or not _INTERRUPT.get("console"):
        return None

    def watchdog():
        import multiprocessing

        for child in multiprocessing.active_children():
            child.kill()
        if not _INTERRUPT["handled"]:
            print(f"navsofe: interrupted; {hint()}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(130)

    def on_sigint(signum, frame):
        timer = threading.Timer(_INTERRUPT_GRACE_S, watchdog)
        timer.daemon = True
        timer.start()
        raise KeyboardInterrupt

    return signal.signal(signal.SIGINT, on_sigint)


def resume_command(args: argparse.Namespace, sc, out: Path) -> str:
    """The command line that continues an interrupted Monte Carlo study.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed ``navsofe run`` arguments of the interrupted study.
    sc : Scenario
        Its loaded scenario (the defaults of runs, seed and block size).
    out : Path
        Its results file (the checkpoint folder is beside it).

    Returns
    -------
    str
        ``navsofe run ... --resume`` with the same scenario, runs, seed, block size and output.
    """
    runs = sc.run.runs if args.runs is None else args.runs
    seed = sc.run.seed if args.seed is None else args.seed
    batch = sc.run.batch if args.batch is None else args.batch
    words = ["navsofe", "run", str(args.scenario), "--mode", "montecarlo", "--runs", str(runs), "--seed", str(seed),
             "--batch", str(batch), "--out", str(out)]
    for name in ("workers", "scheduler"):
        if getattr(args, name) is not None:
            words += [f"--{name}", str(getattr(args, name))]
    if args.plots:
        words += ["--plots", str(args.plots)]
    return shlex.join([*words, "--resume"])


def _continue_hint(args: argparse.Namespace, sc, mode: str, out: Path) -> str:
    if mode != "montecarlo":
        return "a covariance run keeps nothing to resume; run it again"
    partial = Path(str(out) + ".partial")
    done = len(list(partial.glob("block_*.npz"))) if partial.is_dir() else 0
    return f"{done} finished blocks are kept in {partial}; continue with: {resume_command(args, sc, out)}"
