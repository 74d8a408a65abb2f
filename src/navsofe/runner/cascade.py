"""Run a cascade scenario (a ``[cascade]`` table: receiver filter -> INS filter) in covariance or
Monte Carlo mode and return the Dataset (docs/architectures.md).

Covariance mode: the usual layout of :func:`navsofe.io.results.covariance_dataset` for the INS
filter (``sigma_true``, ``sigma_filter``, ``sigma_<name>``, ``sigma_filter_<name>``), plus
``mean_<name>`` (the deterministic mean error the vehicle's motion leaves through the
receiver's constant-velocity model) and the receiver filter's ``receiver_sigma_<name>``,
``receiver_sigma_filter_<name>``, ``receiver_mean_<name>``. Monte Carlo: ``error_mean``,
``error_std``, ``sigma_filter`` (time, state), ``mean_<name>``, ``std_<name>``,
``sigma_filter_<name>`` and the same with the ``receiver_`` prefix.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from navsofe.errors import ScenarioError, UserError
from navsofe.estimation.chain import (
    ChainBlockResult,
    combine_chain_blocks,
    prepare_chain,
    run_chain_block,
    run_chain_covariance,
    run_chain_montecarlo,
)
from navsofe.io.results import STATE_UNITS_NOTE, covariance_dataset
from navsofe.scenarios.cascade import build_chain

__all__ = ["cascade_covariance_dataset", "cascade_montecarlo_dataset", "run_cascade"]


def cascade_covariance_dataset(res) -> xr.Dataset:
    """The Dataset of a chain covariance analysis.

    Parameters
    ----------
    res : ChainResult
        From :func:`navsofe.estimation.chain.run_chain_covariance`.

    Returns
    -------
    xarray.Dataset
        The covariance layout plus ``mean_*`` and ``receiver_*`` variables (module docstring).
    """
    ds = covariance_dataset(res)
    new = {"error_mean_predicted": (("time", "state"), res.mean,
                                    {"units": STATE_UNITS_NOTE, "long_name": "deterministic mean estimation error"})}
    for name, m in res.derived_mean.items():
        unit = res.derived[name][0]
        new[f"mean_{name}"] = ("time", m, {"units": unit, "long_name": f"deterministic mean error of {name}"})
    for name, (unit, s, f, m) in res.first_derived.items():
        new[f"receiver_sigma_{name}"] = ("time", s, {"units": unit, "long_name": f"receiver filter true sigma of {name}"})
        new[f"receiver_sigma_filter_{name}"] = ("time", f, {"units": unit,
                                                           "long_name": f"receiver filter's own sigma of {name}"})
        new[f"receiver_mean_{name}"] = ("time", m, {"units": unit, "long_name": f"receiver mean error of {name}"})
    return ds.assign(new)


def cascade_montecarlo_dataset(res) -> xr.Dataset:
    """The Dataset of a chain Monte Carlo study.

    Parameters
    ----------
    res : ChainMonteCarloResult
        From :func:`navsofe.estimation.chain.run_chain_montecarlo`.

    Returns
    -------
    xarray.Dataset
        Ensemble statistics of both filters (module docstring).
    """
    coords = {
        "time": ("time", np.asarray(res.times, float), {"units": "s"}),
        "state": ("state", list(res.state_names)),
        "state_units": ("state", list(res.state_units)),
        "state_group": ("state", list(res.state_groups)),
    }
    u = STATE_UNITS_NOTE
    v = {
        "error_mean": (("time", "state"), res.error_mean, {"units": u, "long_name": "ensemble mean estimation error"}),
        "error_std": (("time", "state"), res.error_std, {"units": u, "long_name": "ensemble std of the estimation error"}),
        "sigma_filter": (("time", "state"), res.sigma_filter, {"units": u, "long_name": "filter-computed sigma"}),
    }
    for prefix, der in (("", res.derived), ("receiver_", res.first_derived)):
        for name, (unit, m, s, sf) in der.items():
            v[f"{prefix}mean_{name}"] = ("time", m, {"units": unit, "long_name": f"ensemble mean of {name}"})
            v[f"{prefix}std_{name}"] = ("time", s, {"units": unit, "long_name": f"ensemble std of {name}"})
            v[f"{prefix}sigma_filter_{name}"] = ("time", sf, {"units": unit, "long_name": f"filter sigma of {name}"})
    ds = xr.Dataset(v, coords)
    ds.attrs["runs"] = int(res.n_runs)
    return ds


def run_cascade(sc, mode: str, runs: int, seed: int, batch: int, progress=None, farm=None) -> xr.Dataset:
    """Covariance analysis or Monte Carlo of a cascade scenario.

    Parameters
    ----------
    sc : Scenario
        A loaded scenario with a ``[cascade]`` table.
    mode : {"covariance", "montecarlo"}
        What to run.
    runs, seed, batch : int
        Monte Carlo settings (runs in blocks of ``batch``; run r draws from the seed and r only).
    progress : callable, optional
        Called with the time [s] (covariance mode).
    farm : callable, optional
        ``farm(chain, (prepare, run), block_type)`` -> every block's result: runs the blocks on
        the runner's executors with checkpoints (``navsofe.run``); default: in this process.

    Returns
    -------
    xarray.Dataset
        The results (module docstring); attrs ``state_count_receiver``, ``state_count_ins``.

    Raises
    ------
    navsofe.errors.UserError
        A bad ``[cascade]`` table (one line).
    """
    chain = build_chain(sc)
    try:
        if mode == "covariance":
            ds = cascade_covariance_dataset(run_chain_covariance(chain, progress=progress))
        elif farm is None:
            ds = cascade_montecarlo_dataset(run_chain_montecarlo(chain, runs=runs, seed=seed, batch=batch))
        else:
            blocks = farm(chain, (prepare_chain, run_chain_block), ChainBlockResult)
            ds = cascade_montecarlo_dataset(combine_chain_blocks(prepare_chain(chain), blocks))
    except ValueError as exc:
        raise ScenarioError(f"{sc.source}: [cascade]: {exc}") from None
    except np.linalg.LinAlgError as exc:
        raise UserError(f"{sc.source}: [cascade]: the receiver's claimed covariance is not positive definite ({exc})") from None
    ds.attrs["state_count_receiver"] = len(chain.first.filter.system.states)
    ds.attrs["state_count_ins"] = len(chain.second.dynamics.states)
    ds.attrs["architecture"] = "cascade: receiver navigation filter -> INS filter"
    return ds
