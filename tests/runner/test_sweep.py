"""Parameter sweeps: the grid, points equal to single runs, workers, resume, errors before any run."""

import json

import numpy as np
import pytest

import navsofe
from navsofe.config import read_toml
from navsofe.errors import UserError
from navsofe.io.results import read_results, write_results
from navsofe.runner.sweep import SweepCheckpoint, grid, sweep
from navsofe.scenarios.loader import build_scenario, resolve_scenario_path

PARAMS = {"measurements[range].R": ["1 m^2", "16 m^2"], "truth.options.q_accel": "1e-3,1e-2 m^2/s^3"}


def single(r: str, q: str):
    """One point run by hand: the file edited as a user would, then navsofe.run."""
    path = resolve_scenario_path("demo")
    spec = read_toml(path)
    spec["measurements"][0]["R"] = r
    spec["truth"]["options"]["q_accel"] = q
    return navsofe.run(build_scenario(spec, str(path)), progress=False)


def test_points_equal_single_runs_and_two_workers_equal_one(tmp_path):
    two = sweep("demo", PARAMS, workers=2, out=tmp_path / "s.nc", progress=False)
    assert list(two["sigma_true"].dims[:2]) == ["measurements_range_R", "truth_options_q_accel"]
    c = two["measurements_range_R"]
    assert c.attrs["units"] == "m^2" and c.attrs["toml_key"] == "measurements[range].R"
    assert np.allclose(c.values, [1.0, 16.0])
    assert two["truth_options_q_accel"].attrs["units"] == "m^2/s^3"
    ref = single("16 m^2", "1e-2 m^2/s^3")
    pt = two.isel(measurements_range_R=1, truth_options_q_accel=1)
    for v in ("sigma_true", "sigma_filter", "residual_sigma", "residual_sigma_true"):
        assert np.array_equal(pt[v].values, ref[v].values), v
    assert not np.array_equal(two["sigma_true"][0, 0].values, two["sigma_true"][1, 1].values)
    back = read_results(tmp_path / "s.nc")  # the file: the same numbers, keys and units
    assert np.array_equal(back["sigma_true"].values, two["sigma_true"].values)
    assert json.loads(back.attrs["sweep_keys"]) == list(PARAMS)
    assert back["truth_options_q_accel"].attrs["units"] == "m^2/s^3"
    assert not (tmp_path / "s.nc.partial").exists()


def test_resume_runs_only_the_missing_points(tmp_path):
    out = tmp_path / "r.nc"
    params = {"measurements[range].R": ["1 m^2", "4 m^2", "9 m^2"]}
    full = sweep("demo", params, workers=1, progress=False)
    # an interrupted sweep: its manifest and one finished point, marked so that reuse shows
    import navsofe.runner.sweep as sw

    spec = read_toml(resolve_scenario_path("demo"))
    manifest = {"scenario": str(resolve_scenario_path("demo")), "spec": json.dumps(spec, sort_keys=True, default=str),
                "parameters": json.dumps({k: [str(v) for v in vs] for k, vs in params.items()}),
                "mode": "covariance", "runs": None, "seed": None, "batch": None}
    ck = SweepCheckpoint(out, manifest, resume=False)
    marked = full.isel(measurements_range_R=1).drop_vars("measurements_range_R")
    marked = marked.drop_vars("point_run_time_s")
    marked["sigma_true"] = marked["sigma_true"] * 0 + 42.0
    write_results(marked, ck.path(1))
    ran = []
    real = sw.run_point
    sw.run_point = lambda sc, *a: ran.append(sc) or real(sc, *a)
    try:
        res = sweep("demo", params, workers=1, out=out, resume=True, progress=False)
    finally:
        sw.run_point = real
    assert len(ran) == 2  # points 0 and 2
    assert np.all(res["sigma_true"].isel(measurements_range_R=1).values == 42.0)
    assert np.array_equal(res["sigma_true"].isel(measurements_range_R=2).values,
                          full["sigma_true"].isel(measurements_range_R=2).values)
    assert not (tmp_path / "r.nc.partial").exists()  # finished: the checkpoints are gone
    SweepCheckpoint(out, manifest, resume=False)
    with pytest.raises(UserError, match="cannot resume, the sweep differs in parameters"):
        SweepCheckpoint(out, dict(manifest, parameters="x"), resume=True)


def test_a_bad_value_fails_before_any_point_runs(tmp_path):
    out = tmp_path / "bad.nc"
    params = {"measurements[range].R": ["1 m^2", "4 m^2", "-4 m^2", "9 m^2"]}
    with pytest.raises(UserError) as exc:
        sweep("demo", params, workers=2, out=out, progress=False)
    msg = str(exc.value)
    assert "measurements[range].R=-4 m^2" in msg and "positive" in msg and "\n" not in msg
    assert not list((tmp_path / "bad.nc.partial").glob("point_*"))  # no point ran
    with pytest.raises(UserError, match="truth.options.q_acel=1"):
        sweep("demo", {"truth.options.q_acel": [1, 2]}, workers=1, progress=False)
    with pytest.raises(UserError, match="out of range"):
        sweep("demo", {"measurements[3].R": [1, 2]}, workers=1, progress=False)


def test_grid_order_first_key_slowest():
    pts = grid({"a": [1, 2], "b": ["x", "y", "z"]})
    assert [p.position for p in pts][:4] == [(0, 0), (0, 1), (0, 2), (1, 0)]
    assert pts[4].settings == (("a", 2), ("b", "y"))


def test_montecarlo_sweep_on_dask_equals_local():
    import distributed

    kw = dict(mode="montecarlo", runs=8, seed=3, batch=4, progress=False)
    params = {"measurements[range].R": ["1 m^2", "16 m^2"]}
    local = sweep("demo", params, workers=1, **kw)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cl:
        remote = sweep("demo", params, scheduler=cl.scheduler_address, **kw)
    for v in ("error_std", "error_mean", "sigma_filter"):
        assert np.array_equal(local[v].values, remote[v].values), v
    assert not np.array_equal(local["error_std"][0].values, local["error_std"][1].values)


def test_points_with_other_update_records_are_padded():
    ds = sweep("demo", {"measurements[range].period": ["1 s", "2 s"]}, workers=1, progress=False)
    n1 = 4 * 300  # four beacons every second; every 2 s gives half as many scalar updates
    assert ds.sizes["update"] == n1 and ds["update_time"].dims == ("measurements_range_period", "update")
    t2 = ds["update_time"].isel(measurements_range_period=1).values
    assert np.all(np.isfinite(t2[: n1 // 2])) and np.all(np.isnan(t2[n1 // 2:]))
    assert list(ds["update_type"].isel(measurements_range_period=1).values[-2:]) == ["", ""]
    ref = navsofe.run(build_scenario(
        {**read_toml(resolve_scenario_path("demo")),
         "measurements": [{**read_toml(resolve_scenario_path("demo"))["measurements"][0], "period": "2 s"}]},
        str(resolve_scenario_path("demo"))), progress=False)
    assert np.array_equal(ds["sigma_true"].isel(measurements_range_period=1).values, ref["sigma_true"].values)
