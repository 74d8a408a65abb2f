"""Issue 13, item 10: Ctrl-C on a Monte Carlo study exits within 2 s, keeps the finished
blocks and prints the ``--resume`` command that continues it. A real ``navsofe run`` process
with two workers receives SIGINT on its whole process group, as from a terminal."""

import os
import shlex
import signal
import subprocess
import sys
import time

from navsofe.cli.main import build_parser


def test_item10_sigint_exits_fast_and_prints_the_resume_command(tmp_path):
    out = tmp_path / "mc.nc"
    partial = tmp_path / "mc.nc.partial"
    cmd = [sys.executable, "-m", "navsofe.cli.main", "run", "demo", "--mode", "montecarlo", "--runs", "100000",
           "--batch", "20", "--seed", "4", "--workers", "2", "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list(partial.glob("block_*.npz")):  # wait until the study is under way
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no block finished in 120 s"
            time.sleep(0.1)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert elapsed < 2.0, f"took {elapsed:.2f} s to exit"
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert err.startswith("navsofe: interrupted;") and "finished blocks are kept in" in err
    assert list(partial.glob("block_*.npz")) and not out.exists()
    resume = shlex.split(err.split("continue with: ", 1)[1])
    assert resume[:2] == ["navsofe", "run"]
    args = build_parser().parse_args(resume[1:])
    assert (args.scenario, args.mode, args.runs, args.seed, args.batch, args.out, args.resume) == \
        ("demo", "montecarlo", 100000, 4, 20, out, True)
    assert not [p for p in partial.iterdir() if p.name.startswith(".")]  # no temporary file left


HUNG_RUN = """
import sys, time
import navsofe.runner.api as api
from navsofe.cli import run as run_command

def hung(*a, **k):  # a run that swallows the interrupt and never returns
    print("started", flush=True)
    while True:
        try:
            time.sleep(0.05)
        except KeyboardInterrupt:
            pass

api.run = hung
run_command._INTERRUPT["console"] = True
from navsofe.cli.main import build_parser
args = build_parser().parse_args(sys.argv[1:])
sys.exit(args.func(args))
"""


def test_item10_the_watchdog_ends_a_run_that_does_not_stop(tmp_path):
    """Whatever the run is doing when Ctrl-C arrives, the console command exits 130 within 2 s
    with the one-line ``--resume`` hint (the watchdog of cli/run.py)."""
    cmd = [sys.executable, "-c", HUNG_RUN, "run", "demo", "--mode", "montecarlo", "--runs", "10",
           "--out", str(tmp_path / "mc.nc"), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert proc.stdout.readline().strip() == "started"
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert elapsed < 2.0, f"took {elapsed:.2f} s to exit"
    assert err.count("\n") == 1 and err.startswith("navsofe: interrupted;") and "--resume" in err, err
