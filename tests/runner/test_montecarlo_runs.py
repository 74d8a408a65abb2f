"""Monte Carlo runner: reproducibility across workers, checkpoint/resume, Dask, monitoring."""

import numpy as np
import pytest
import xarray as xr
from scipy import stats

import navsofe
from navsofe.estimation.montecarlo import combine_blocks, run_block, run_streams
from navsofe.estimation.problem import FilterDesign, Prepared, Problem
from navsofe.estimation.system import System
from navsofe.runner import executors

VARS = ["error_mean", "error_std", "sigma_filter", "nees_mean", "residual_mean", "residual_std", "rejected"]


def same(a: xr.Dataset, b: xr.Dataset) -> None:
    for v in VARS:
        assert np.array_equal(a[v].values, b[v].values), v


def test_chunked_draws_equal_one_draw():
    g1 = run_streams(3, 17)[1]
    g2 = run_streams(3, 17)[1]
    a = np.concatenate([g1.standard_normal((4, 5)), g1.standard_normal((4, 5))])
    b = g2.standard_normal((8, 5))
    assert np.array_equal(a, b)


def test_same_numbers_with_one_and_two_workers_and_any_block_grouping():
    kw = dict(mode="montecarlo", runs=60, seed=5, batch=20, progress=False)
    one = navsofe.run("demo", workers=1, **kw)
    two = navsofe.run("demo", workers=2, **kw)
    same(one, two)
    # a run's numbers do not depend on its block: run 25 alone equals run 25 inside a block
    sc = navsofe.load_scenario("demo")
    prob = sc.problem()
    prep = Prepared(prob)
    a = run_block(prob, 5, range(5, 6), 0, prep)
    b = run_block(prob, 5, range(0, 10), 0, prep)
    c = run_block(prob, 5, range(0, 5), 0, prep)
    d = run_block(prob, 5, range(6, 10), 0, prep)
    # block b equals c, a and d combined, bit for bit (one fixed reduction tree over the runs)
    merged = combine_blocks(prep, [_renumber(c, 0), _renumber(a, 1), _renumber(d, 2)])
    whole = combine_blocks(prep, [b])
    assert np.array_equal(merged.error_mean, whole.error_mean)
    assert np.array_equal(merged.error_std, whole.error_std)


def _renumber(blk, k):
    blk.block = k
    return blk


def test_killed_study_resumes_to_identical_output(tmp_path, monkeypatch):
    out = tmp_path / "mc.nc"
    kw = dict(mode="montecarlo", runs=80, seed=9, batch=20, workers=1, progress=False)
    full = navsofe.run("demo", out=tmp_path / "full.nc", **kw)

    real = executors.run_serial

    def dying(problem, seed, blocks):
        for i, res in enumerate(real(problem, seed, blocks)):
            if i == 2:
                raise KeyboardInterrupt("killed")
            yield res

    import navsofe.runner.api as api

    monkeypatch.setattr(api, "run_serial", dying)
    with pytest.raises(KeyboardInterrupt):
        navsofe.run("demo", out=out, **kw)
    assert not out.exists()
    assert len(list((tmp_path / "mc.nc.partial").glob("block_*.npz"))) == 2
    monkeypatch.setattr(api, "run_serial", real)
    resumed = navsofe.run("demo", out=out, resume=True, **kw)
    same(full, resumed)
    same(full, xr.open_dataset(out, engine="h5netcdf").load())
    assert not (tmp_path / "mc.nc.partial").exists()


def test_resume_refuses_a_different_study(tmp_path, monkeypatch):
    out = tmp_path / "mc.nc"
    import navsofe.runner.api as api

    def dying(problem, seed, blocks):
        raise KeyboardInterrupt
        yield

    monkeypatch.setattr(api, "run_serial", dying)
    with pytest.raises(KeyboardInterrupt):
        navsofe.run("demo", mode="montecarlo", runs=40, seed=1, batch=20, workers=1, out=out, progress=False)
    monkeypatch.undo()
    with pytest.raises(navsofe.errors.UserError, match="seed"):
        navsofe.run("demo", mode="montecarlo", runs=40, seed=2, batch=20, workers=1, out=out, resume=True,
                    progress=False)


def test_dask_cluster_gives_the_same_numbers():
    import distributed  # a declared dependency (dask[distributed]): a broken install must fail, not skip
    kw = dict(mode="montecarlo", runs=40, seed=3, batch=10, progress=False)
    local = navsofe.run("demo", workers=1, **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        remote = navsofe.run("demo", scheduler=cl.scheduler_address, **kw)
    same(local, remote)


class Outlier:
    """Wraps a truth measurement and adds ``size`` to every component at time ``t_bad``."""

    def __init__(self, inner, t_bad, size):
        self.inner, self.t_bad, self.size = inner, t_bad, size
        self.name, self.schedule, self.threshold, self.unit = inner.name, inner.schedule, None, inner.unit
        self.linear = inner.linear

    def components(self, t):
        return self.inner.components(t)

    def h(self, x, t):
        z = self.inner.h(x, t)
        return z + self.size if abs(t - self.t_bad) < 1e-9 else z

    def jacobian(self, x, t):
        return self.inner.jacobian(x, t)

    def noise(self, t):
        return self.inner.noise(t)


@pytest.mark.parametrize("linearization", ["estimate", "nominal"])
def test_monitoring_rejects_a_100_sigma_outlier_and_stays_consistent(linearization):
    sc = navsofe.load_scenario("demo")
    rng_meas = sc.truth.measurement("range")
    sigma = np.sqrt(rng_meas.noise(0.0)[0, 0])
    t_bad = 150.0
    truth = System(sc.truth.dynamics, [Outlier(rng_meas, t_bad, 100 * 30 * sigma)])
    filt = System(sc.truth.dynamics, [rng_meas])
    prob = Problem(truth, FilterDesign(filt, np.eye(6), linearization=linearization), 0.0, 300.0, 1.0, 5.0)
    prep = Prepared(prob)
    runs = 200
    mc = combine_blocks(prep, [run_block(prob, 11, range(runs), 0, prep)])
    at_bad = np.isclose(mc.scalar_times, t_bad)
    assert np.all(mc.rejected[at_bad] == runs)
    assert mc.rejected[~at_bad].sum() <= 2  # 5-sigma gate: false alarms are very rare
    # consistency afterwards: mean NEES inside the 99% chi2 band of the 6-state, 200-run mean
    lo, hi = stats.chi2.ppf([0.005, 0.995], 6 * runs) / runs
    after = mc.times > t_bad
    assert np.mean((mc.nees_mean[after] > lo) & (mc.nees_mean[after] < hi)) >= 0.9
    # without monitoring the outlier corrupts every run
    rng_meas.threshold = None
    mc2 = combine_blocks(prep, [run_block(prob, 11, range(runs), 0, prep)])
    rng_meas.threshold = 5.0
    k = np.searchsorted(mc2.times, t_bad)
    assert mc2.nees_mean[k] > 100 * hi
