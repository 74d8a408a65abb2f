"""Registry of model and measurement factories that scenario files can name.

A *model factory* builds a :class:`~navsofe.estimation.system.Dynamics` from the scenario's
trajectory (an ``xarray.Dataset`` or None) and an options mapping (already unit-converted
where the factory asked for it)::

    @register_model("ln93")
    def build(trajectory, options) -> Dynamics: ...

A *measurement factory* builds a :class:`~navsofe.estimation.system.Measurement` from the
system's dynamics (its ``states`` give the names), the trajectory, the options of one
``[[measurements]]`` table, the parsed :class:`~navsofe.estimation.system.Schedule` and the
measurement's name::

    @register_measurement("state")
    def build(dynamics, trajectory, options, schedule, name) -> Measurement: ...

Factories raise :class:`navsofe.errors.ScenarioError` naming the offending key.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

MODEL_FACTORIES: dict[str, Callable] = {}
MEASUREMENT_FACTORIES: dict[str, Callable] = {}

#: Modules imported on first lookup so that their factories register themselves.
PLUGIN_MODULES = [
    "navsofe.models.demo",
    "navsofe.models.generic",
    "navsofe.models.ln93",
    "navsofe.models.gps",
]
_loaded = False


def register_model(name: str) -> Callable[[Callable], Callable]:
    """Register a model factory under ``name`` (a decorator).

    Parameters
    ----------
    name : str
        The name scenario files give as ``model = "<name>"``.

    Returns
    -------
    callable
        The decorator; it returns the factory unchanged.
    """
    def deco(fn: Callable) -> Callable:
        MODEL_FACTORIES[name] = fn
        return fn

    return deco


def register_measurement(name: str) -> Callable[[Callable], Callable]:
    """Register a measurement factory under ``name`` (a decorator).

    Parameters
    ----------
    name : str
        The name scenario files give as ``[[measurements]] type = "<name>"``.

    Returns
    -------
    callable
        The decorator; it returns the factory unchanged.
    """
    def deco(fn: Callable) -> Callable:
        MEASUREMENT_FACTORIES[name] = fn
        return fn

    return deco


def _load_plugins() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for mod in PLUGIN_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise


def model_factory(name: str) -> Callable:
    """The model factory registered under ``name`` (the plug-in modules are imported first).

    Parameters
    ----------
    name : str
        A registered model name.

    Returns
    -------
    callable
        ``factory(trajectory, options) -> Dynamics``.

    Raises
    ------
    KeyError
        If no factory has that name.
    """
    _load_plugins()
    return MODEL_FACTORIES[name]


def measurement_factory(name: str) -> Callable:
    """The measurement factory registered under ``name``.

    Parameters
    ----------
    name : str
        A registered measurement type.

    Returns
    -------
    callable
        ``factory(dynamics, trajectory, options, schedule, name) -> Measurement``.

    Raises
    ------
    KeyError
        If no factory has that name.
    """
    _load_plugins()
    return MEASUREMENT_FACTORIES[name]


def model_names() -> list[str]:
    """The registered model names.

    Returns
    -------
    list of str
        Sorted.
    """
    _load_plugins()
    return sorted(MODEL_FACTORIES)


def measurement_names() -> list[str]:
    """The registered measurement types.

    Returns
    -------
    list of str
        Sorted.
    """
    _load_plugins()
    return sorted(MEASUREMENT_FACTORIES)
