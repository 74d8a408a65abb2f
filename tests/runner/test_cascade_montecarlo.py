"""The cascade's Monte Carlo goes through the runner's executors and checkpoints (issue 11 §2):
the same numbers bit for bit with 1 and 2 workers and any block size, and a killed study
resumes to identical output; every run's draws depend on the seed and its number only."""

from __future__ import annotations

import numpy as np
import pytest

import navsofe
import navsofe.runner.api as api
from navsofe.config import read_toml
from navsofe.estimation.chain import run_chain_montecarlo
from navsofe.runner import executors
from navsofe.scenarios.cascade import build_chain
from navsofe.scenarios.loader import build_scenario, resolve_scenario_path

KW = dict(mode="montecarlo", runs=5, seed=11, progress=False)


@pytest.fixture(scope="module")
def short():
    """gps-ins-cascaded-static cut to 30 s of alignment and 30 s of navigation."""
    spec = read_toml(resolve_scenario_path("gps-ins-cascaded-static"))
    spec["stages"][0]["duration"] = "30 s"
    spec["stages"][1]["duration"] = "30 s"
    spec["cascade"]["ins"]["start"] = "30 s"
    return build_scenario(spec, source="gps-ins-cascaded-static")


@pytest.fixture(scope="module")
def ref(short):
    return navsofe.run(short, batch=5, workers=1, **KW)


def _same(a, b, what):
    assert set(a.data_vars) == set(b.data_vars), what
    for v in a.data_vars:
        assert np.array_equal(a[v].values, b[v].values), (what, v)


def test_cascade_montecarlo_same_numbers_whatever_workers_and_block_size(short, ref):
    assert ref.attrs["runs"] == 5 and np.all(np.isfinite(ref["error_std"].values))
    for batch in (1, 2):
        _same(ref, navsofe.run(short, batch=batch, workers=1, **KW), f"batch {batch}")
    _same(ref, navsofe.run(short, batch=2, workers=2, **KW), "2 workers")
    # the in-process function gives the same statistics
    mc = run_chain_montecarlo(build_chain(short), runs=5, seed=11, batch=3)
    assert np.array_equal(mc.error_std, ref["error_std"].values)


def test_killed_cascade_study_resumes_to_identical_output(short, ref, tmp_path, monkeypatch):
    real = executors.run_serial

    def dying(problem, seed, blocks, *kernel):
        for i, res in enumerate(real(problem, seed, blocks, *kernel)):
            if i == 1:
                raise KeyboardInterrupt("killed")
            yield res

    out = tmp_path / "casc.nc"
    monkeypatch.setattr(api, "run_serial", dying)
    with pytest.raises(KeyboardInterrupt):
        navsofe.run(short, batch=2, workers=1, out=out, **KW)
    monkeypatch.setattr(api, "run_serial", real)
    assert sorted(p.name for p in (tmp_path / "casc.nc.partial").glob("block_*.npz")) == ["block_00000.npz"]
    _same(ref, navsofe.run(short, batch=2, workers=1, out=out, resume=True, **KW), "resumed")
    assert not (tmp_path / "casc.nc.partial").exists()
