"""``navsofe.budget``: the error budget of a scenario by source (issue 10, section 1).

The groups come from what the truth models declare (:meth:`Dynamics.error_sources`: LN-93
navigation errors, gyro drifts, accelerometer biases, scale factors, misalignments, gravity,
vertical channel, baro; GPS clock, atmosphere, code loop, satellite position; one source per
measurement type). A ``[budget]`` table, in the scenario file or in a file given with
``groups=`` / ``--groups``, redefines groups by state-name patterns::

    [budget.groups]
    "ins.gyro" = ["ins.b_*", "ins.F_*"]          # shell patterns of truth state names or groups
    "gps.ranging" = ["gps.ch*.atm", "gps.ch*.code"]

A state takes the first listed group whose pattern matches it (initial error and process
noise alike); the others keep their default group. The engine
(:mod:`navsofe.estimation.budget`) then splits the true covariance exactly, with the gains of
the nominal run held fixed.
"""

from __future__ import annotations

import fnmatch
import json
import os
import platform
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import xarray as xr

from navsofe.config import ConfigSource, read_toml
from navsofe.errors import ScenarioError, UserError
from navsofe.estimation.budget import Source, make_sources, run_budget
from navsofe.estimation.problem import Problem
from navsofe.io.budget import budget_dataset
from navsofe.io.results import write_results
from navsofe.scenarios.loader import Scenario, load_scenario


def default_groups(problem: Problem) -> tuple[list[str], list[str]]:
    """Per truth state: the initial and process group the models declare."""
    dyn = problem.truth.dynamics
    f = getattr(dyn, "error_sources", None)
    if f is None:  # a duck-typed dynamics: its state groups
        groups = list(dyn.states.groups)
        return groups, list(groups)
    a, b = f()
    return list(a), list(b)


def read_group_table(table: Any, source: str) -> dict[str, list[str]]:
    """A ``[budget]`` table (``{"groups": {name: [patterns]}}``) checked: group name -> patterns."""
    ctx = ConfigSource(source)
    t = ctx.table(table, "budget", {"groups"})
    g = t.sub("groups")
    out: dict[str, list[str]] = {}
    for name, pats in g.data.items():
        if not name or ":" in name:
            raise g.error(name, "a group name must be non-empty and without ':'")
        if isinstance(pats, str):
            pats = [pats]
        if not isinstance(pats, list) or not pats or not all(isinstance(p, str) and p for p in pats):
            raise g.error(name, "expected a list of state-name patterns (strings)")
        out[str(name)] = list(pats)
    return out


def apply_groups(problem: Problem, labels: tuple[list[str], list[str]], table: dict[str, list[str]],
                 where: str = "budget.groups") -> tuple[list[str], list[str]]:
    """Relabel the truth states that the patterns of ``table`` match (first group wins)."""
    states = problem.truth.dynamics.states
    initial, process = list(labels[0]), list(labels[1])
    taken = [False] * len(states)
    for name, pats in table.items():
        for pat in pats:
            hits = [i for i, (n, g) in enumerate(zip(states.names, states.groups, strict=True))
                    if fnmatch.fnmatchcase(n, pat) or fnmatch.fnmatchcase(g, pat)]
            if not hits:
                raise ScenarioError(f"{where}.{name}: no truth state matches {pat!r}")
            for i in hits:
                if not taken[i]:
                    initial[i] = process[i] = name
                    taken[i] = True
    return initial, process


def budget_sources(sc: Scenario, problem: Problem, groups: str | Path | dict | None = None) -> list[Source]:
    """The sources of ``sc``'s budget: model groups, then the scenario's ``[budget]`` table,
    then ``groups`` (a ``{name: [patterns]}`` mapping or a TOML file with a ``[budget]`` table)."""
    labels = default_groups(problem)
    if "budget" in sc.spec:
        labels = apply_groups(problem, labels, read_group_table(sc.spec["budget"], sc.source),
                              f"{sc.source}: [budget.groups]")
    if groups is not None:
        if isinstance(groups, dict):
            table, where = read_group_table({"groups": groups}, "groups"), "groups"
        else:
            path = Path(groups)
            if not path.exists():
                raise UserError(f"{path}: no such file")
            spec = read_toml(path)
            if "budget" not in spec:
                raise ScenarioError(f"{path}: has no [budget] table")
            table, where = read_group_table(spec["budget"], str(path)), f"{path}: [budget.groups]"
        labels = apply_groups(problem, labels, table, where)
    return make_sources(problem, *labels)


def budget(scenario: str | Path | Scenario, groups: str | Path | dict | None = None,
           out: str | Path | None = None, progress=None) -> xr.Dataset:
    """The error budget of ``scenario`` by source, as an ``xarray.Dataset``.

    Parameters
    ----------
    scenario : str, Path or Scenario
        A shipped scenario name, a TOML path or a loaded scenario.
    groups : dict, str or Path, optional
        Regroup the truth states: ``{group: [state-name patterns]}`` or a TOML file with a
        ``[budget.groups]`` table (applied after the scenario's own ``[budget]`` table).
    out : str or Path, optional
        Also write the netCDF file there.
    progress : callable, optional
        Called with the current time [s].

    Returns
    -------
    xarray.Dataset
        ``budget_<name>(time, source)`` for every derived output and state, ``sigma_<name>``
        (true) and ``sigma_filter_<name>``; layout in :mod:`navsofe.io.budget`.

    Notes
    -----
    The gains are those of the nominal covariance run (the filter's own covariance on the
    event loop), held fixed: every scalar update is taken as accepted and the resets and
    stage changes of the scenario's time line happen as in the nominal run. A Monte Carlo run
    of a filter that rejects a residual is, for that run, a different filter: the budget
    describes the nominal one.
    """
    sc = load_scenario(scenario)
    problem = sc.problem()
    if problem.initial is not None:
        raise UserError(f"{sc.name}: an error budget starts from the models' P0; this scenario starts from a restart file")
    sources = budget_sources(sc, problem, groups)
    t_start = time.perf_counter()
    try:
        res = run_budget(problem, sources, progress=progress)
    except RuntimeError as exc:  # groups that the models' inputs couple
        raise UserError(f"{sc.name}: {exc}") from None
    ds = budget_dataset(res, list(problem.truth.dynamics.states.names))
    from navsofe import __version__

    ds.attrs.update({
        "title": f"navsofe error budget of {sc.name}",
        "scenario": sc.name,
        "scenario_description": sc.description,
        "scenario_source": sc.source,
        "scenario_spec": json.dumps(sc.spec, sort_keys=True, default=str),
        "filter_update": problem.filter.update,
        "filter_precision": str(getattr(problem.filter.dtype, "__name__", problem.filter.dtype)),
        "filter_matched": int(problem.filter.matched),
        "stages": json.dumps([list(s) for s in sc.stages]),
        "navsofe_version": __version__,
        "run_time_s": round(time.perf_counter() - t_start, 4),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.node()} {platform.machine()} ({os.cpu_count()} CPUs)",
    })
    if out is not None:
        write_results(ds, out)
    return ds
