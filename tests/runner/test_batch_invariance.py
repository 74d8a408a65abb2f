"""Issue 13 item 9: Monte Carlo statistics are bit-identical whatever --batch, the number of
workers or the point a study resumed from (a fixed-order, per-run-exact reduction)."""

import numpy as np
import pytest

import navsofe
from navsofe.runner import executors

VARS = ["error_mean", "error_std", "sigma_filter", "nees_mean", "residual_mean", "residual_std",
        "residual_sigma", "nis_mean", "rejected"]


def _scenario(linearization):
    sc = navsofe.load_scenario("demo")
    sc.t_end = 40.0
    sc.output_interval = 5.0
    sc.filter.linearization = linearization
    return sc


def _same(a, b, what):
    for v in VARS:
        if v in a:
            assert np.array_equal(a[v].values, b[v].values), (what, v)


@pytest.mark.parametrize("linearization", ["estimate", "nominal"])
def test_item9_statistics_bit_identical_whatever_batch_workers_or_resume(tmp_path, monkeypatch, linearization):
    sc = _scenario(linearization)
    kw = dict(mode="montecarlo", runs=7, seed=13, progress=False)
    ref = navsofe.run(sc, batch=7, workers=1, **kw)
    for batch in (1, 2, 3, 5):
        _same(ref, navsofe.run(sc, batch=batch, workers=1, **kw), f"batch {batch}")
    if linearization == "estimate":
        _same(ref, navsofe.run(sc, batch=2, workers=2, **kw), "2 workers")
        # killed after two blocks of three runs, resumed
        import navsofe.runner.api as api

        real = executors.run_serial

        def dying(problem, seed, blocks):
            for i, res in enumerate(real(problem, seed, blocks)):
                if i == 2:
                    raise KeyboardInterrupt
                yield res

        monkeypatch.setattr(api, "run_serial", dying)
        with pytest.raises(KeyboardInterrupt):
            navsofe.run(sc, batch=3, workers=1, out=tmp_path / "mc.nc", **kw)
        monkeypatch.setattr(api, "run_serial", real)
        _same(ref, navsofe.run(sc, batch=3, workers=1, out=tmp_path / "mc.nc", resume=True, **kw), "resumed")
