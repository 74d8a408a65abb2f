"""Faults injected in the truth, in the results: detection times, and in covariance mode the
fault response (the noise-free run of the linearised filter, :mod:`navsofe.estimation.faults`)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import xarray as xr

from navsofe.estimation.faults import detection_times
from navsofe.estimation.montecarlo import MonteCarloResult, combine_blocks, run_block
from navsofe.estimation.problem import Prepared, Problem


def fault_response(problem: Problem) -> MonteCarloResult:
    """The deterministic response to the faults: one noise-free run (x0 = mean, w = v = 0) of the
    filter linearised about the nominal, with its residual monitoring."""
    design = dataclasses.replace(problem.filter, linearization="nominal", path="auto")
    prob = dataclasses.replace(problem, filter=design)
    prep = Prepared(prob)
    return combine_blocks(prep, [run_block(prob, 0, range(1), 0, prep, noise_free=True)])


def add_fault_results(ds: xr.Dataset, problem: Problem, mc: MonteCarloResult | None = None) -> xr.Dataset:
    """``ds`` with the faults' labels and detection times (attributes ``faults``,
    ``fault_detection_time_s``: the first update on the faulted component at or after the onset
    that at least half the runs rejected, null if none) and, in covariance mode (``mc`` None),
    the fault response: ``fault_error_mean`` (time, state), ``fault_residual_mean`` and
    ``fault_rejected`` (update)."""
    if not problem.faults:
        return ds
    if mc is None:
        resp = fault_response(problem)
        ds = ds.assign(
            fault_error_mean=(("time", "state"), resp.error_mean,
                              {"long_name": "estimation error caused by the faults (noise-free run)"}),
            fault_residual_mean=(("update",), resp.residual_mean,
                                 {"long_name": "residual of the noise-free run with the faults"}),
            fault_rejected=(("update",), resp.rejected.astype(np.int64),
                            {"long_name": "1 where the noise-free run's monitor rejected the update"}),
        )
        src, n = resp, 1
    else:
        src, n = mc, mc.n_runs
    det = detection_times(problem.faults, problem.truth, src.scalar_times, src.scalar_types,
                          src.scalar_components, src.rejected, n)
    ds.attrs["faults"] = json.dumps([f.label for f in problem.faults])
    ds.attrs["fault_detection_time_s"] = json.dumps(det)
    return ds
