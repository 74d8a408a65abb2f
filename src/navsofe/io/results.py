"""Results as ``xarray.Dataset`` and netCDF files (h5netcdf engine); restart files.

Layout (see docs/user-guide.md, "Output files"):

* dimension ``time`` [s]; coordinate ``state`` (filter state names) with ``state_units``;
* covariance mode: ``sigma_filter(time, state)``, ``sigma_true(time, state)``,
  derived ``sigma_<name>(time)`` (true) and ``sigma_filter_<name>(time)``;
* Monte Carlo: ``error_mean``, ``error_std``, ``sigma_filter`` (time, state), ``nees_mean(time)``,
  derived ``mean_<name>``, ``std_<name>``, ``sigma_filter_<name>``;
* residuals on dimension ``update`` (one entry per scalar measurement, coordinates
  ``update_time``, ``update_type``, ``update_component``): ``residual_sigma`` (filter
  predicted), ``rejected``; covariance mode adds ``residual_sigma_true``; Monte Carlo adds
  ``residual_mean``, ``residual_std``, ``nis_mean``;
* restart: ``restart_p_filter``, ``restart_p_ee`` (state, state_b), and when available
  ``restart_p_tt`` (truth_state, truth_state_b) and ``restart_p_te`` (truth_state, state);
* covariance-mode attributes: ``covariance_path`` (the path that ran), ``covariance_form`` (the
  same in words), ``covariance_handover_s`` (only when a U-D run went on in covariance form:
  from when), ``nonpositive_innovations`` (scalar updates with h P h^T + r <= 0).
"""

from __future__ import annotations

import functools
import gc
import json
import os
import sys
import uuid
from pathlib import Path

import numpy as np
import xarray as xr

from navsofe.errors import UserError
from navsofe.estimation.problem import InitialCondition
from navsofe.estimation.system import StateSpace

STATE_UNITS_NOTE = "per state: see the state_units coordinate"


def _coords(res) -> dict:
    """Coordinates of every result: time, state (with units and groups), the scalar updates."""
    names = list(res.state_names)
    groups = list(res.state_groups) if res.state_groups is not None else [n.rsplit(".", 1)[0] for n in names]
    return {
        "state_group": ("state", groups, {"long_name": "state group"}),
        "time": ("time", np.asarray(res.times, float), {"units": "s", "long_name": "time since scenario start"}),
        "state": ("state", names, {"long_name": "filter state"}),
        "state_units": ("state", list(res.state_units), {"long_name": "unit of each state"}),
        "update_time": ("update", np.asarray(res.scalar_times, float), {"units": "s"}),
        "update_type": ("update", list(res.scalar_types)),
        "update_component": ("update", list(res.scalar_components)),
    }


def covariance_dataset(res, truth_states: StateSpace | None = None) -> xr.Dataset:
    """The Dataset of a covariance analysis (built in one constructor call: assigning variables one
    by one re-aligns the dataset each time).

    Parameters
    ----------
    res : CovarianceResult
        From :func:`navsofe.estimation.run_covariance`.
    truth_states : StateSpace, optional
        Names of the truth states of the restart covariances.

    Returns
    -------
    xarray.Dataset
        ``sigma_filter``, ``sigma_true`` (time, state), derived sigmas, residual sigmas,
        restart covariances; attrs ``covariance_path``, ``covariance_form``,
        ``nonpositive_innovations`` (module docstring).
    """
    coords = _coords(res)
    v = {
        "sigma_filter": (("time", "state"), res.sigma_filter,
                         {"units": STATE_UNITS_NOTE, "long_name": "filter-computed standard deviation"}),
        "sigma_true": (("time", "state"), res.sigma_true,
                       {"units": STATE_UNITS_NOTE, "long_name": "true estimation-error standard deviation"}),
    }
    for name, (unit, s_true, s_filt) in res.derived.items():
        v[f"sigma_{name}"] = ("time", s_true, {"units": unit, "long_name": f"true sigma of {name}"})
        v[f"sigma_filter_{name}"] = ("time", s_filt, {"units": unit, "long_name": f"filter sigma of {name}"})
    v["residual_sigma"] = ("update", res.residual_sigma, {"long_name": "filter-predicted residual sigma sqrt(HPH'+R)",
                                                           "units": "measurement units"})
    v["residual_sigma_true"] = ("update", res.residual_sigma_true,
                                {"long_name": "true residual sigma", "units": "measurement units"})
    v["rejected"] = ("update", np.zeros(len(res.scalar_times), dtype=np.int64), {"units": "1", "long_name": "rejected count"})
    _restart_vars(v, coords, res.final, truth_states)
    ds = xr.Dataset(v, coords)
    ds.attrs["covariance_form"] = getattr(res, "form", "")
    ds.attrs["covariance_path"] = getattr(res, "path", "")
    if getattr(res, "handover_time", None) is not None:
        ds.attrs["covariance_handover_s"] = float(res.handover_time)
    ds.attrs["nonpositive_innovations"] = int(getattr(res, "nonpositive_innovations", 0))
    return ds


def montecarlo_dataset(res) -> xr.Dataset:
    """The Dataset of a Monte Carlo study.

    Parameters
    ----------
    res : MonteCarloResult
        From :func:`navsofe.estimation.combine_blocks`.

    Returns
    -------
    xarray.Dataset
        ``error_mean``, ``error_std``, ``sigma_filter`` (time, state), ``nees_mean``, derived
        statistics, residual statistics and rejection counts (module docstring).
    """
    coords = _coords(res)
    u = STATE_UNITS_NOTE
    v = {
        "error_mean": (("time", "state"), res.error_mean, {"units": u, "long_name": "ensemble mean estimation error"}),
        "error_std": (("time", "state"), res.error_std, {"units": u, "long_name": "ensemble std of the estimation error"}),
        "sigma_filter": (("time", "state"), res.sigma_filter, {"units": u, "long_name": "mean filter-computed sigma"}),
        "nees_mean": ("time", res.nees_mean, {"units": "1", "long_name": "mean normalised estimation error squared"}),
    }
    for name, (unit, m, s, sf) in res.derived.items():
        v[f"mean_{name}"] = ("time", m, {"units": unit, "long_name": f"ensemble mean of {name}"})
        v[f"std_{name}"] = ("time", s, {"units": unit, "long_name": f"ensemble std of {name}"})
        v[f"sigma_filter_{name}"] = ("time", sf, {"units": unit, "long_name": f"filter sigma of {name}"})
    mu = "measurement units"
    v["residual_mean"] = ("update", res.residual_mean, {"units": mu, "long_name": "ensemble mean residual"})
    v["residual_std"] = ("update", res.residual_std, {"units": mu, "long_name": "ensemble std of the residual"})
    v["residual_sigma"] = ("update", res.residual_sigma, {"units": mu, "long_name": "mean filter-predicted residual sigma"})
    v["nis_mean"] = ("update", res.nis_mean, {"units": "1", "long_name": "mean normalised innovation squared"})
    v["rejected"] = ("update", np.asarray(res.rejected, dtype=np.int64), {"units": "1", "long_name": "runs rejecting"})
    ds = xr.Dataset(v, coords)
    ds.attrs["runs"] = int(res.n_runs)
    return ds


def _restart_vars(v: dict, coords: dict, final: dict, truth_states: StateSpace | None) -> None:
    if not final:
        return
    coords["state_b"] = ("state_b", list(coords["state"][1]))
    v["restart_p_filter"] = (("state", "state_b"), final["p_filter"], {"units": "state units squared",
                                                                        "long_name": "final filter covariance"})
    v["restart_p_ee"] = (("state", "state_b"), final["p_ee"], {"units": "state units squared",
                                                                "long_name": "final true error covariance"})
    if "p_tt" in final and truth_states is not None:
        coords["truth_state"] = ("truth_state", list(truth_states.names))
        coords["truth_state_b"] = ("truth_state_b", list(truth_states.names))
        v["restart_p_tt"] = (("truth_state", "truth_state_b"), final["p_tt"],
                             {"units": "state units squared", "long_name": "final truth covariance"})
        v["restart_p_te"] = (("truth_state", "state"), final["p_te"],
                             {"units": "state units squared", "long_name": "final truth/error cross covariance"})


def write_results(ds: xr.Dataset, path: str | Path) -> Path:
    """Write results to netCDF atomically: a temporary file of a name unique to this call, in
    the same folder, renamed into place (``os.replace``). Concurrent writers of one path never
    share a temporary file, and a reader sees either the old file or a complete new one.

    Parameters
    ----------
    ds : xarray.Dataset
        Results of :func:`covariance_dataset` or :func:`montecarlo_dataset`.
    path : str or Path
        The file to write (its folder is created).

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:12]}.tmp")
    out = ds.copy()
    for k, v in list(out.attrs.items()):
        if isinstance(v, dict | list):
            out.attrs[k] = json.dumps(v)
        elif isinstance(v, bool):
            out.attrs[k] = int(v)
        elif v is None:
            out.attrs[k] = ""
    try:
        out.to_netcdf(tmp, engine=netcdf_write_engine())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


@functools.cache
def netcdf_write_engine() -> str:
    """netCDF4-python writes these files about 4x faster than h5netcdf (one HDF5 call per
    variable instead of many); both produce netCDF-4 files that either reads."""
    try:
        import netCDF4  # noqa: F401
    except ImportError:  # pragma: no cover
        return "h5netcdf"
    return "netcdf4"



def read_results(path: str | Path) -> xr.Dataset:
    """Open a results file written by :func:`write_results` (loaded into memory, file closed).

    Parameters
    ----------
    path : str or Path
        A navsofe netCDF results file.

    Returns
    -------
    xarray.Dataset
        The results (layout: module docstring).

    Raises
    ------
    navsofe.errors.UserError
        If the file is missing or not netCDF.
    """
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such file")
    # a failed open leaves half-built h5netcdf objects whose __del__ prints an "Exception
    # ignored" traceback when collected: silence that (only) while this file is being read
    hook = sys.unraisablehook
    sys.unraisablehook = _ignore_unraisable
    try:
        try:
            with xr.open_dataset(path, engine="h5netcdf") as ds:
                return ds.load()
        except Exception as exc:  # HDF5 raises OSError, RuntimeError, KeyError, ... on a corrupt file
            msg = " ".join(str(exc).split()) or type(exc).__name__
        gc.collect()
    finally:
        sys.unraisablehook = hook
    raise UserError(f"{path}: not a navsofe netCDF file, or a corrupt one ({msg})")


def _ignore_unraisable(_unraisable) -> None:
    return None


def read_restart(path: str | Path, truth_states: StateSpace, filter_states: StateSpace) -> InitialCondition:
    """Initial statistics for a new run from the final covariances saved in ``path``.

    Parameters
    ----------
    path : str or Path
        A covariance-mode results file with ``restart_*`` variables.
    truth_states, filter_states : StateSpace
        The new scenario's states: the file's must be the same, in order.

    Returns
    -------
    InitialCondition
        P_tt, P_te, P_ee and the filter's P (model order, states' units squared).

    Raises
    ------
    navsofe.errors.UserError
        No restart covariances, or states that differ (one line).
    """
    ds = read_results(path)
    if "restart_p_filter" not in ds:
        raise UserError(f"{path}: has no restart covariances (was it a covariance-mode run?)")
    names = [str(s) for s in ds["state"].values]
    if names != list(filter_states.names):
        raise UserError(f"{path}: its filter states differ from this scenario's")
    pf = ds["restart_p_filter"].values
    pee = ds["restart_p_ee"].values
    if "restart_p_tt" in ds:
        tn = [str(s) for s in ds["truth_state"].values]
        if tn != list(truth_states.names):
            raise UserError(f"{path}: its truth states differ from this scenario's")
        ptt = ds["restart_p_tt"].values
        pte = ds["restart_p_te"].values
    else:
        if list(truth_states.names) != names:
            raise UserError(f"{path}: saved without the truth covariance; set [run] save_restart = true there")
        ptt, pte = pee.copy(), pee.copy()
    return InitialCondition(p_tt=ptt, p_te=pte, p_ee=pee, p_filter=pf)
