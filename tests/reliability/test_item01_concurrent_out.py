"""Issue 13, item 1: concurrent writes to one ``--out`` and checkpoint folders of one study.

Ten processes writing one results file at once all succeed and leave one complete file (no
shared temporary file, an atomic rename); a checkpoint folder belongs to one study (scenario
hash, seed, runs, ...): a second study pointed at it is refused, also when both start at once.
"""

import multiprocessing as mp

import numpy as np
import pytest
import xarray as xr

import navsofe
from navsofe.cli.main import main
from navsofe.errors import UserError
from navsofe.io.results import read_results, write_results
from navsofe.runner.checkpoint import Checkpoint

CTX = mp.get_context("fork")


def _dataset(k: int) -> xr.Dataset:
    t = np.arange(200.0)
    return xr.Dataset({"x": ("time", np.full(200, float(k)), {"units": "m"})}, coords={"time": t},
                      attrs={"writer": k})


def _write(args) -> str:
    path, k, barrier = args
    barrier.wait()
    try:
        write_results(_dataset(k), path)
        return "ok"
    except BaseException as exc:  # reported to the parent, which fails the test
        return f"{type(exc).__name__}: {exc}"


def test_item01_ten_concurrent_writers_of_one_file(tmp_path):
    path = tmp_path / "s.nc"
    write_results(_dataset(-1), tmp_path / "warm.nc")  # the writer's imports, before the fork
    (tmp_path / "warm.nc").unlink()
    n = 10
    with CTX.Manager() as mgr:
        barrier = mgr.Barrier(n)
        with CTX.Pool(n) as pool:
            results = pool.map(_write, [(path, k, barrier) for k in range(n)])
    assert results == ["ok"] * n
    ds = read_results(path)
    k = int(ds.attrs["writer"])  # one whole file of one writer, not a mixture
    assert np.array_equal(ds["x"].values, np.full(200, float(k)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.nc"]  # no temporary file left


def _manifest(seed: int) -> dict:
    return {"scenario": "demo", "scenario_hash": "abc", "seed": seed, "runs": 40, "batch": 20}


def _claim(args) -> str:
    out, seed, barrier = args
    barrier.wait()
    try:
        Checkpoint(out, _manifest(seed), resume=False)
        return "claimed"
    except UserError as exc:
        return "refused" if "another study" in str(exc) else str(exc)


def test_item01_two_studies_started_at_once_one_owns_the_checkpoints(tmp_path):
    out = tmp_path / "same.nc"
    with CTX.Manager() as mgr:
        barrier = mgr.Barrier(4)
        with CTX.Pool(4) as pool:
            results = pool.map(_claim, [(out, seed, barrier) for seed in (1, 2, 3, 4)])
    assert sorted(results) == ["claimed", "refused", "refused", "refused"]


def test_item01_second_study_on_a_checkpoint_folder_exits_2(tmp_path, monkeypatch, capsys):
    out = tmp_path / "same.nc"
    import navsofe.runner.api as api

    def dying(problem, seed, blocks):  # the first study is interrupted after its checkpoint exists
        raise KeyboardInterrupt
        yield

    monkeypatch.setattr(api, "run_serial", dying)
    with pytest.raises(KeyboardInterrupt):
        navsofe.run("demo", mode="montecarlo", runs=20, seed=1, batch=10, workers=1, out=out, progress=False)
    monkeypatch.undo()
    code = main(["run", "demo", "--mode", "montecarlo", "--runs", "20", "--batch", "10", "--seed", "2",
                 "--workers", "1", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "another study" in err and "seed" in err
    assert not out.exists()
    # the same study again (without --resume) starts over in the folder it owns
    assert main(["run", "demo", "--mode", "montecarlo", "--runs", "20", "--batch", "10", "--seed", "1",
                 "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    assert out.exists() and not (tmp_path / "same.nc.partial").exists()


def test_item01_block_files_are_written_under_unique_hidden_names(tmp_path):
    ck = Checkpoint(tmp_path / "o.nc", _manifest(1), resume=False)
    a, b = ck._tmp("block_00001"), ck._tmp("block_00001")
    assert a != b and a.name.startswith(".")
    assert not list(ck.dir.glob("block_*.npz"))
