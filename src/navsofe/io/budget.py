"""Error budgets as ``xarray.Dataset`` (the layout of ``navsofe budget`` files).

* dimension ``time`` [s]; ``source`` with coordinates ``source_kind`` (initial, process,
  measurement) and ``source_group``; labels ``<kind>:<group>`` such as
  ``initial:ins.gyro_drift``, ``process:gps.clock``, ``measurement:pseudorange``;
* for every derived output and every filter state ``<name>``: ``budget_<name>(time, source)``,
  the contribution of each source to the true error variance (the output's unit squared),
  ``sigma_<name>(time)`` the true sigma and ``sigma_filter_<name>(time)`` the filter's; the
  sum of ``budget_<name>`` over ``source`` is ``sigma_<name>**2``;
* the covariance-mode arrays ``sigma_true(time, state)``, ``sigma_filter(time, state)`` with
  the ``state``, ``state_units``, ``state_group`` coordinates;
* attributes: ``mode = "budget"``, ``budget_sources`` (JSON: source label -> truth states),
  ``budget_outputs`` (JSON: the derived output names, in the models' order), ``budget_note``
  (what the split means) and the provenance of ``navsofe run`` files.
"""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from navsofe.io.results import STATE_UNITS_NOTE

#: What a budget means, stored with every budget file.
BUDGET_NOTE = ("variance contributions of independent error sources to the true estimation-error variance, "
               "with the filter's gain sequence of the nominal covariance run held fixed (every scalar "
               "update accepted); they sum to sigma^2")


def squared_unit(unit: str) -> str:
    """The unit of a variance: ``ft`` -> ``ft^2``, ``ft/s`` -> ``(ft/s)^2``, ``1`` -> ``1``."""
    unit = unit.strip()
    if unit in ("", "1"):
        return unit or "1"
    if any(c in unit for c in "/* ^"):
        return f"({unit})^2"
    return f"{unit}^2"


def budget_dataset(res, truth_names: list[str]) -> xr.Dataset:
    """Dataset of a :class:`~navsofe.estimation.budget.BudgetResult` (layout: module docstring).

    ``truth_names``: the truth model's state names (model order), to name each source's states.
    """
    labels = [s.label for s in res.sources]
    coords = {
        "time": ("time", np.asarray(res.times, float), {"units": "s", "long_name": "time since scenario start"}),
        "source": ("source", labels, {"long_name": "error source (<kind>:<group>)"}),
        "source_kind": ("source", [s.kind for s in res.sources], {"long_name": "initial, process or measurement"}),
        "source_group": ("source", [s.group for s in res.sources], {"long_name": "error-source group"}),
        "state": ("state", list(res.state_names), {"long_name": "filter state"}),
        "state_units": ("state", list(res.state_units), {"long_name": "unit of each state"}),
        "state_group": ("state", list(res.state_groups), {"long_name": "state group"}),
    }
    v: dict = {
        "sigma_true": (("time", "state"), res.sigma_true,
                       {"units": STATE_UNITS_NOTE, "long_name": "true estimation-error standard deviation"}),
        "sigma_filter": (("time", "state"), res.sigma_filter,
                         {"units": STATE_UNITS_NOTE, "long_name": "filter-computed standard deviation"}),
    }

    def add(name: str, unit: str, contrib: np.ndarray, s_true: np.ndarray, s_filt: np.ndarray) -> None:
        v[f"budget_{name}"] = (("time", "source"), contrib,
                               {"units": squared_unit(unit), "long_name": f"variance contribution of each source to {name}"})
        v[f"sigma_{name}"] = ("time", s_true, {"units": unit, "long_name": f"true sigma of {name}"})
        v[f"sigma_filter_{name}"] = ("time", s_filt, {"units": unit, "long_name": f"filter sigma of {name}"})

    for name, (unit, contrib) in res.derived.items():
        _u, s_true, s_filt = res.derived_sigma[name]
        add(name, unit, contrib, s_true, s_filt)
    for i, (name, unit) in enumerate(zip(res.state_names, res.state_units, strict=True)):
        add(name, unit, res.budget[:, i, :], res.sigma_true[:, i], res.sigma_filter[:, i])
    ds = xr.Dataset(v, coords)
    ds.attrs["mode"] = "budget"
    ds.attrs["budget_note"] = BUDGET_NOTE
    ds.attrs["budget_outputs"] = json.dumps(list(res.derived))
    ds.attrs["budget_sources"] = json.dumps(
        {s.label: ([truth_names[i] for i in s.states] if s.kind != "measurement" else [s.measurement])
         for s in res.sources})
    ds.attrs["nonpositive_innovations"] = int(res.nonpositive_innovations)
    return ds


def budget_names(ds: xr.Dataset) -> list[str]:
    """The derived outputs of a budget file, in the models' order (then nothing else)."""
    try:
        return list(json.loads(ds.attrs.get("budget_outputs", "[]")))
    except (TypeError, ValueError):
        return []


def budget_table(ds: xr.Dataset, name: str, time: float | None = None) -> list[tuple[str, float, float]]:
    """(source, sigma contribution sqrt(variance), share of the total variance) at ``time``
    [s] (None: the last output; otherwise the nearest output time), largest first."""
    var = ds[f"budget_{name}"]
    k = -1 if time is None else int(np.argmin(np.abs(ds["time"].values - time)))
    vals = np.asarray(var.values[k], dtype=float)
    total = float(np.sum(vals))
    order = np.argsort(-vals, kind="stable")
    labels = [str(s) for s in ds["source"].values]
    return [(labels[i], float(np.sqrt(max(vals[i], 0.0))), vals[i] / total if total > 0 else 0.0) for i in order]
