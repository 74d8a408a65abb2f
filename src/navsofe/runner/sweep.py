"""``navsofe.sweep``: one scenario run over a grid of parameter values, as one Dataset.

The grid is the Cartesian product of the swept keys' values (the first key varies slowest).
Every point is the scenario file with those scalars replaced (:mod:`navsofe.scenarios.overrides`)
and is run exactly as :func:`navsofe.run` runs it; the Dataset stacks the points' outputs
along one dimension per key (coordinates in SI with ``units``; ``toml_key`` names the key).

Order of work: every point is *built* (loaded and validated) before any point runs, so a bad
key or value fails at once, naming the key. Local workers build their share of the points in
parallel, wait until all have built, then run them; with Dask the build is a first round of
tasks. A finished point is checkpointed as ``OUT.nc.partial/point_NNNNN.nc``; ``resume=True``
reruns only the missing points.
"""

from __future__ import annotations

import gc
import itertools
import json
import multiprocessing as mp
import os
import sys
import time
import traceback
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from navsofe.config import read_toml
from navsofe.errors import UserError
from navsofe.io.results import read_results, write_results
from navsofe.scenarios.input_cache import shared_inputs
from navsofe.scenarios.loader import Scenario, build_scenario, resolve_scenario_path
from navsofe.scenarios.overrides import (
    OverrideError,
    coordinate,
    dimension_name,
    parse_key,
    parse_values,
    set_value,
)


@dataclass(frozen=True)
class Point:
    """One point of the grid: its number, its (key, value) settings and its grid position."""

    index: int
    settings: tuple[tuple[str, Any], ...]
    position: tuple[int, ...]

    def label(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.settings)


def grid(params: Mapping[str, Sequence[Any]]) -> list[Point]:
    """The points of the Cartesian product (first key slowest)."""
    keys = list(params)
    ranges = [range(len(params[k])) for k in keys]
    return [Point(i, tuple((k, params[k][j]) for k, j in zip(keys, pos, strict=True)), pos)
            for i, pos in enumerate(itertools.product(*ranges))]


def point_spec(spec: dict, point: Point) -> dict:
    for key, value in point.settings:
        spec = set_value(spec, key, value)
    return spec


def build_point(spec: dict, source: str, point: Point) -> Scenario:
    """The scenario of one point; a bad value raises a one-line error naming the point's keys."""
    try:
        return build_scenario(point_spec(spec, point), source=source)
    except UserError as exc:
        raise OverrideError(f"--set {point.label()}: {exc}") from None


def run_point(sc: Scenario, mode: str, runs, seed, batch) -> xr.Dataset:
    from navsofe.runner.api import run

    return run(sc, mode=mode, runs=runs, seed=seed, batch=batch, workers=1, progress=False)


# ---- local workers -----------------------------------------------------------------------------
def _local_worker(conn, go, spec, source, points, mode, runs, seed, batch) -> None:
    """Build this worker's points, report, wait for the go, then run them one by one."""
    try:
        with shared_inputs():
            built = [(p, build_point(spec, source, p)) for p in points]
        conn.send(("built", None))
    except UserError as exc:
        conn.send(("error", str(exc)))
        return
    except Exception:  # noqa: BLE001 -- a bug: hand the traceback to the parent
        conn.send(("crash", traceback.format_exc()))
        return
    go.wait()
    if conn.recv() != "run":
        return
    try:
        for p, sc in built:
            conn.send(("done", (p.index, run_point(sc, mode, runs, seed, batch))))
    except Exception:  # noqa: BLE001
        conn.send(("crash", traceback.format_exc()))


def run_local(spec: dict, source: str, points: Sequence[Point], mode: str, runs, seed, batch,
              workers: int) -> Iterator[tuple[int, xr.Dataset]]:
    """Build every point (in parallel), then run them on ``workers`` processes (points dealt
    round-robin); yields (point index, Dataset) as points finish."""
    if workers <= 1 or len(points) <= 1:
        with shared_inputs():
            built = [(p, build_point(spec, source, p)) for p in points]
        for p, sc in built:
            yield p.index, run_point(sc, mode, runs, seed, batch)
        return
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    ctx = mp.get_context(method)
    go = ctx.Event()
    if method == "fork":  # the parent's objects go to the permanent generation: the workers'
        gc.freeze()       # collections then do not write to (and copy) every inherited page
    procs, conns = [], []
    for k in range(workers):
        mine = list(points[k::workers])
        parent, child = ctx.Pipe()
        pr = ctx.Process(target=_local_worker, args=(child, go, spec, source, mine, mode, runs, seed, batch),
                         daemon=True)
        pr.start()
        child.close()
        procs.append(pr)
        conns.append(parent)
    try:
        errors, ready = [], []
        for c in conns:
            kind, msg = _recv(c)
            if kind != "built":
                errors.append((kind, msg))
            else:
                ready.append(c)
        go.set()
        for c in ready:  # a worker that failed to build has exited
            c.send("stop" if errors else "run")
        if errors:
            kind, msg = errors[0]
            if kind == "crash":
                raise RuntimeError(f"a sweep worker failed while building:\n{msg}")
            raise OverrideError(msg)
        live = list(conns)
        counts = {id(c): len(points[k::workers]) for k, c in enumerate(conns)}
        while live:
            for c in mp.connection.wait(live):
                kind, msg = _recv(c)
                if kind == "crash":
                    raise RuntimeError(f"a sweep worker failed:\n{msg}")
                yield msg
                counts[id(c)] -= 1
                if counts[id(c)] == 0:
                    live.remove(c)
    finally:
        for pr in procs:
            if pr.is_alive():
                pr.terminate()
            pr.join()
        if method == "fork":
            gc.unfreeze()


def _recv(conn):
    try:
        return conn.recv()
    except EOFError:
        return ("crash", "the worker process died")


# ---- Dask ----------------------------------------------------------------------------------------
def _dask_build(spec, source, point) -> str | None:
    try:
        build_point(spec, source, point)
    except UserError as exc:
        return str(exc)
    return None


def _dask_run(spec, source, point, mode, runs, seed, batch):
    return point.index, run_point(build_point(spec, source, point), mode, runs, seed, batch)


def run_dask(spec: dict, source: str, points: Sequence[Point], mode: str, runs, seed, batch,
             scheduler) -> Iterator[tuple[int, xr.Dataset]]:
    """Build every point as one round of Dask tasks, then run them (``scheduler``: address or Client)."""
    from distributed import Client
    from distributed import as_completed as das_completed

    own = not isinstance(scheduler, Client)
    client = Client(scheduler) if own else scheduler
    try:
        checks = client.gather([client.submit(_dask_build, spec, source, p, pure=False) for p in points])
        bad = [m for m in checks if m]
        if bad:
            raise OverrideError(bad[0])
        futs = [client.submit(_dask_run, spec, source, p, mode, runs, seed, batch, pure=False) for p in points]
        for f in das_completed(futs):
            yield f.result()
    finally:
        if own:
            client.close()


# ---- checkpoints ---------------------------------------------------------------------------------
class SweepCheckpoint:
    """``OUT.nc.partial/``: ``manifest.json`` (what the sweep is) and one netCDF file per point."""

    def __init__(self, out: str | Path, manifest: dict, resume: bool) -> None:
        import shutil

        self.dir = Path(str(out) + ".partial")
        mpath = self.dir / "manifest.json"
        if self.dir.exists() and not resume:
            shutil.rmtree(self.dir)
        if resume and mpath.exists():
            old = json.loads(mpath.read_text())
            if old != manifest:
                diff = sorted(k for k in set(old) | set(manifest) if old.get(k) != manifest.get(k))
                raise UserError(f"{self.dir}: cannot resume, the sweep differs in {', '.join(diff)}")
        self.dir.mkdir(parents=True, exist_ok=True)
        mpath.write_text(json.dumps(manifest, indent=1, sort_keys=True))

    def path(self, index: int) -> Path:
        return self.dir / f"point_{index:05d}.nc"

    def done(self) -> dict[int, xr.Dataset]:
        out = {}
        for p in sorted(self.dir.glob("point_*.nc")):
            try:
                out[int(p.stem.split("_")[1])] = read_results(p)
            except (UserError, ValueError):
                p.unlink(missing_ok=True)  # cut short while being written: run it again
        return out

    def save(self, index: int, ds: xr.Dataset) -> None:
        write_results(ds, self.path(index))  # written to a temporary name and renamed

    def finish(self) -> None:
        import shutil

        shutil.rmtree(self.dir, ignore_errors=True)


# ---- the Dataset ---------------------------------------------------------------------------------
_PER_POINT_ATTRS = ("run_time_s", "created", "covariance_path", "covariance_form", "covariance_handover_s",
                    "nonpositive_innovations")


def _align_updates(dss: list[xr.Dataset]) -> list[xr.Dataset]:
    """Points whose scalar-update records differ (other schedules, rejections): the update
    coordinates become variables, padded to the longest record (NaN / "")."""
    if "update" not in dss[0].dims:
        return dss
    ref = dss[0]
    names = ("update_time", "update_type", "update_component")
    same = all(d.sizes.get("update") == ref.sizes["update"] and all(
        np.array_equal(d[n].values, ref[n].values) for n in names if n in ref.coords) for d in dss)
    if same:
        return dss
    m = max(d.sizes.get("update", 0) for d in dss)
    out = []
    for d in dss:
        d = d.reset_coords([n for n in names if n in d.coords])
        n = d.sizes.get("update", 0)
        if n < m:
            pads = {}
            for k, v in d.data_vars.items():
                if "update" in v.dims:
                    fill = "" if v.dtype.kind in "US" else (np.nan if v.dtype.kind == "f" else -1)
                    if v.dtype.kind == "f" or v.dtype.kind in "US":
                        a = v.values
                    else:
                        a = v.values.astype(np.int64)
                    width = [(0, m - n) if dim == "update" else (0, 0) for dim in v.dims]
                    pads[k] = (v.dims, np.pad(a, width, constant_values=fill), v.attrs)
            d = d.drop_dims("update").assign(pads)
        out.append(d)
    return out


def _stack_same(dss: list[xr.Dataset], points: Sequence[Point], dims: list[str], shape: list[int]):
    """The points stacked with NumPy when they share every coordinate and variable (the usual
    case: xarray's general concatenation re-aligns and compares each variable, and costs as
    much as a point); None when they do not."""
    ref = dss[0]
    for d in dss[1:]:
        if set(d.data_vars) != set(ref.data_vars) or set(d.coords) != set(ref.coords) or dict(d.sizes) != dict(ref.sizes):
            return None
        dv = d.variables
        for name in ref.coords:
            if not np.array_equal(dv[name].values, ref.variables[name].values):
                return None
    order = np.empty(len(points), dtype=int)
    for k, p in enumerate(points):
        order[k] = int(np.ravel_multi_index(p.position, shape))
    by_flat = [None] * len(points)
    for k, d in enumerate(dss):
        by_flat[order[k]] = d
    attrs = dict(ref.attrs)
    for d in dss[1:]:
        for k in list(attrs):
            if k not in d.attrs or str(d.attrs[k]) != str(attrs[k]):
                del attrs[k]
    data = {}
    for name in ref.data_vars:
        v = ref.variables[name]
        arr = np.stack([d.variables[name].values for d in by_flat]).reshape([*shape, *v.shape])
        data[name] = ([*dims, *v.dims], arr, dict(v.attrs))
    coords = {name: ref.variables[name] for name in ref.coords}
    return xr.Dataset(data, coords, attrs)


def combine_points(points: Sequence[Point], results: Mapping[int, xr.Dataset],
                   params: Mapping[str, Sequence[Any]]) -> xr.Dataset:
    """One Dataset with a dimension per swept key (grid order), the points' outputs stacked."""
    keys = list(params)
    dss = []
    times = []
    for p in points:
        d = results[p.index]
        times.append(float(d.attrs.get("run_time_s", np.nan)))
        d = d.copy()
        d.attrs = {k: v for k, v in d.attrs.items() if k not in _PER_POINT_ATTRS}
        dss.append(d)
    dss = _align_updates(dss)
    shape = [len(params[k]) for k in keys]
    nested: Any = np.empty(shape, dtype=object)
    for p, d in zip(points, dss, strict=True):
        nested[p.position] = d
    dims = [dimension_name(k) for k in keys]
    if len(set(dims)) != len(dims):
        raise OverrideError(f"two swept keys have the same dimension name: {', '.join(keys)}")
    ds = _stack_same(dss, points, dims, shape)
    if ds is None:  # the points differ in their coordinates (states, times, updates): align them
        ds = xr.combine_nested(nested.tolist(), concat_dim=dims, data_vars="all", coords="different",
                               compat="equals", join="outer", combine_attrs="drop_conflicts")
    for key, dim in zip(keys, dims, strict=True):
        values, unit = coordinate(key, list(params[key]))
        attrs = {"toml_key": key, "long_name": f"swept {key}", "values_given": json.dumps([str(v) for v in params[key]])}
        if unit:
            attrs["units"] = unit
        ds = ds.assign_coords({dim: (dim, np.asarray(values), attrs)})
    ds = ds.transpose(*dims, ...)
    ds["point_run_time_s"] = (dims, np.asarray(times).reshape(shape),
                              {"units": "s", "long_name": "run time of each point (its own process)"})
    return ds


# ---- the API -------------------------------------------------------------------------------------
def _params(parameters: Mapping[str, Any]) -> dict[str, list[Any]]:
    if not parameters:
        raise UserError("a sweep needs at least one key with values")
    out = {}
    for key, vals in parameters.items():
        parse_key(key)
        if isinstance(vals, str):
            vals = parse_values(key, vals)
        vals = list(vals) if isinstance(vals, list | tuple | np.ndarray) else [vals]
        if not vals:
            raise OverrideError(f"{key}: no values")
        out[key] = [v.item() if isinstance(v, np.generic) else v for v in vals]
        coordinate(key, out[key])  # values of different dimensions fail here
    return out


def sweep(
    scenario: str | Path,
    parameters: Mapping[str, Any],
    mode: str | None = None,
    runs: int | None = None,
    seed: int | None = None,
    batch: int | None = None,
    workers: int | None = None,
    scheduler=None,
    out: str | Path | None = None,
    resume: bool = False,
    progress: bool | None = None,
) -> xr.Dataset:
    """Run ``scenario`` at every point of a grid of scenario parameters.

    Every point uses the same seed (common random numbers), so differences between points are
    the parameters' effect, not sampling noise.

    Parameters
    ----------
    scenario : str or Path
        A shipped scenario's name or a TOML path.
    parameters : mapping
        {TOML key: values}; values as in the file (``["50 s", "100 s"]``) or one string
        (``"50,100 s"``).
    mode, runs, seed, batch
        As :func:`navsofe.run`.
    workers : int, optional
        Local processes (default: the CPUs, at most the number of points).
    scheduler : str or distributed.Client, optional
        A Dask scheduler address or client.
    out : str or Path, optional
        The netCDF file; points are checkpointed beside it.
    resume : bool
        Continue an interrupted sweep from its checkpoints.
    progress : bool, optional
        Show a progress bar.

    Returns
    -------
    xarray.Dataset
        The results of every point along the grid's dimensions.

    Raises
    ------
    navsofe.errors.UserError
        A bad parameter path, value or setting (one line).
    """
    params = _params(parameters)
    path = resolve_scenario_path(scenario)
    spec = read_toml(path)
    source = str(path)
    points = grid(params)
    for p in points[:1]:  # bad paths fail here, before any worker starts
        point_spec(spec, p)
    mode = mode or str(spec.get("run", {}).get("mode", "covariance"))
    if mode not in ("covariance", "montecarlo"):
        raise UserError(f"mode must be 'covariance' or 'montecarlo', got {mode!r}")
    for name, v in (("runs", runs), ("batch", batch), ("workers", workers)):
        if v is not None and int(v) < 1:
            raise UserError(f"{name} must be a positive integer, got {v}")
    t0 = time.perf_counter()
    ck = None
    results: dict[int, xr.Dataset] = {}
    if out is not None:
        manifest = {"scenario": source, "spec": json.dumps(spec, sort_keys=True, default=str),
                    "parameters": json.dumps({k: [str(v) for v in vs] for k, vs in params.items()}),
                    "mode": mode, "runs": runs, "seed": seed, "batch": batch}
        ck = SweepCheckpoint(out, manifest, resume)
        results = ck.done() if resume else {}
    todo = [p for p in points if p.index not in results]
    if scheduler is not None:
        it = run_dask(spec, source, todo, mode, runs, seed, batch, scheduler)
    else:
        nw = workers if workers is not None else (os.cpu_count() or 1)
        it = run_local(spec, source, todo, mode, runs, seed, batch, max(1, min(int(nw), len(todo))))
    show = progress if progress is not None else sys.stderr.isatty()
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=len(points), initial=len(results), unit="point", desc=f"{path.stem} sweep", leave=False)
    for index, ds in it:
        results[index] = ds
        if ck is not None:
            ck.save(index, ds)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    ds = combine_points(points, results, params)
    ds.attrs.update({
        "title": f"navsofe {mode} sweep of {ds.attrs.get('scenario', path.stem)}",
        "navsofe_kind": "sweep",
        "scenario_source": source,
        "scenario_spec": json.dumps(spec, sort_keys=True, default=str),
        "sweep_keys": json.dumps(list(params)),
        "sweep_dims": json.dumps([dimension_name(k) for k in params]),
        "sweep_points": len(points),
        "sweep_workers": "dask" if scheduler is not None else int(max(1, min(int(workers or os.cpu_count() or 1),
                                                                             max(len(todo), 1)))),
        "run_time_s": round(time.perf_counter() - t0, 4),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S+00:00", time.gmtime()),
    })
    if out is not None:
        write_results(ds, out)
        ck.finish()
    return ds
