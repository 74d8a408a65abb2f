"""GPS receiver error model and the GPS/INS measurements (seed ch. IV, §5.2; docs/gps-ins.md).

Scenario names:

* model ``"gps"`` (:class:`GPSErrorDynamics`), options (all optional, quantities with units):
  ``epoch`` (GPS time of t = 0: an ISO date-time on the GPS time scale, e.g.
  ``"2020-01-03T18:00:00"``, or seconds since 1980-01-06; default the almanac's time of
  applicability), ``channels`` (4), ``nav_channels`` (min(4, channels): the channels chosen by
  minimum GDOP), ``mask_angle`` ("5 deg"), ``reselect`` ("full" | "replace"),
  ``selection_interval`` ("1 s"), ``almanac`` (in a scenario file: a YUMA file, default the
  packaged one; the scenario loader reads it and hands this factory the almanac Dataset of
  :mod:`navsofe.io.almanac`, for models read no files),
  ``frozen_satellites`` (false; true holds the satellites at their epoch positions, as the
  seed's static simulation did), ``clock_bias_sigma0`` (3e7 ft), ``clock_drift_sigma0``
  (3e5 ft/s), ``atm_tau`` ("500 s"), ``atm_q`` ("0.004 ft^2/s"), ``atm_sigma0`` ("1 ft"),
  ``code_tau`` ("1 s"), ``code_q`` ("0.5 ft^2/s"), ``code_sigma0`` ("0.5 ft"), ``sat_sigma0``
  ("5 ft"), ``bias_drift`` (false: the per-satellite bias + drift pair of §5.2.1),
  ``sv_bias_sigma0`` ("100 ft"), ``sv_drift_sigma0`` ("0.1 ft/s"), ``prefix`` ("gps").
  Receiver error models beyond the seed (docs/gps-ins.md §10-§13; the defaults are the seed's):
  ``clock`` ("seed" | "tcxo" | "ocxo" | "rubidium" | "allan" with ``clock_h0`` [s],
  ``clock_hm1`` [1], ``clock_hm2`` [1/s]), ``clock_flicker_taus`` (list of times);
  ``atmosphere`` ("seed" | "iono-tropo") with ``iono_sigma`` ("klobuchar": the single-frequency
  residual, or a vertical sigma), ``iono_tau`` ("1800 s"), ``iono_shell_height`` ("350 km"),
  ``tropo_sigma`` ("0.12 m"), ``tropo_tau`` ("3600 s"), ``tropo_mapping`` ("black-eisner" |
  "niell"); ``multipath`` (false), ``multipath_tau`` ("100 s"); ``selective_availability``
  (false), ``sa_sigma`` ("23 m"), ``sa_omega`` ("0.012 rad/s"), ``sa_damping`` (0.7071).
  It needs the scenario's ``[trajectory]``.
* measurement ``"pseudorange"``: ``R`` ("1026 ft^2"), ``threshold``, ``gps`` / ``ins``
  (state-name prefixes, default "gps" / "ins"), ``quantization`` (none; "float32": the
  pseudorange stored in single precision in feet, as the seed's MSOFE runs (§4.4.3), or a
  step such as "4 ft"; Monte Carlo only).
* measurement ``"delta_range"``: ``R`` ("0.16 ft^2"), ``interval`` (count interval, "1 s"),
  ``model`` ("rate" | "difference"), ``threshold``, ``gps`` / ``ins``.
* measurement ``"baro"``: ``R`` ("1e-4 ft^2"), ``threshold``, ``ins``.

The measurements work on any system whose states include the LN-93 ``ins.*`` states and the
``gps.*`` states (typically ``[[truth.models]]`` = ln93, gps).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import xarray as xr

from navsofe.config import Table, options_table
from navsofe.errors import ScenarioError
from navsofe.estimation.system import Dynamics, Schedule
from navsofe.models.registry import register_measurement, register_model

from . import delays, parameters
from .clock import PRESETS, AllanClock
from .geometry import INS_LOCAL, NominalTrajectory, ins_indicated
from .measurements import ChannelMeasurement, DeltaRange, Pseudorange, baro_measurement
from .model import GPSErrorDynamics

__all__ = [
    "ChannelMeasurement",
    "DeltaRange",
    "GPSErrorDynamics",
    "INS_LOCAL",
    "NominalTrajectory",
    "Pseudorange",
    "baro_measurement",
    "build",
    "build_baro",
    "build_delta_range",
    "build_pseudorange",
    "find_gps",
    "ins_indicated",
    "parameters",
    "parse_epoch",
]

_FT = parameters.FT
_MODEL_OPTIONS = {
    "epoch", "channels", "nav_channels", "mask_angle", "reselect", "selection_interval", "almanac",
    "frozen_satellites", "clock_bias_sigma0", "clock_drift_sigma0", "atm_tau", "atm_q", "atm_sigma0",
    "code_tau", "code_q", "code_sigma0", "sat_sigma0", "bias_drift", "sv_bias_sigma0",
    "sv_drift_sigma0", "prefix",
    "clock", "clock_h0", "clock_hm1", "clock_hm2", "clock_flicker_taus",
    "atmosphere", "iono_sigma", "iono_tau", "iono_shell_height", "tropo_sigma", "tropo_tau", "tropo_mapping",
    "multipath", "multipath_tau", "selective_availability", "sa_sigma", "sa_omega", "sa_damping",
}
_CLOCKS = ("seed", "allan", *PRESETS)


def _qty(opts: Table, key: str, default_si: float, unit: str, positive: bool = True) -> float:
    """An option's quantity in SI (``default_si`` when absent), > 0 (or >= 0 with ``positive=False``)."""
    if key not in opts:
        return default_si
    v = opts.quantity(key, unit)
    if positive and not v > 0:
        raise opts.error(key, f"expected a positive value in {unit}, got {opts[key]!r}")
    if not positive and v < 0:
        raise opts.error(key, f"expected a non-negative value in {unit}, got {opts[key]!r}")
    return v


def parse_epoch(value: Any) -> float:
    """GPS seconds of the ``epoch`` option.

    Parameters
    ----------
    value : str or float
        An ISO date-time on the GPS time scale ("2020-01-03T18:00:00") or GPS seconds.

    Returns
    -------
    float
        Seconds since the GPS epoch (1980-01-06).

    Raises
    ------
    navsofe.errors.ScenarioError
        Neither a date-time nor a number.
    """
    from navsofe.gpstime import datetime64_to_gps_seconds

    if isinstance(value, bool):
        raise ScenarioError(f"option 'epoch': expected a GPS date-time or GPS seconds, got {value!r}")
    if isinstance(value, int | float):
        return float(value)
    try:
        return float(datetime64_to_gps_seconds(np.datetime64(str(value).replace("Z", ""), "ns")))
    except (ValueError, TypeError):
        raise ScenarioError(
            f"option 'epoch': expected an ISO date-time on the GPS time scale (e.g. "
            f"'2020-01-03T18:00:00') or GPS seconds, got {value!r}"
        ) from None


def _constellation(almanac: Any):
    """The satellites of the almanac Dataset the scenario loader read (models read no files)."""
    from navsofe.gnss.almanac import Constellation

    if not isinstance(almanac, xr.Dataset):
        raise ScenarioError("gps: option 'almanac': expected the almanac Dataset of navsofe.io.almanac "
                            f"(the scenario loader reads the file), got {type(almanac).__name__}")
    return Constellation(almanac)


@register_model("gps")
def build(trajectory: xr.Dataset | None, options: Mapping[str, Any] | None) -> GPSErrorDynamics:
    """Model factory of ``model = "gps"`` (the receiver error states, seed ch. IV).

    Parameters
    ----------
    trajectory : xarray.Dataset
        The scenario's trajectory (required: it fixes the satellite geometry).
    options : mapping
        The options of the module docstring, quantities with units; ``almanac`` is the almanac
        Dataset the scenario loader read.

    Returns
    -------
    GPSErrorDynamics
        The GPS error model (clock, per-channel atmosphere/code/satellite states and the
        receiver error models beyond the seed that the options choose).

    Raises
    ------
    navsofe.errors.ScenarioError
        An unknown option or a bad value (one line naming the option).
    """
    opts = options_table(options, "gps", _MODEL_OPTIONS)
    if trajectory is None:
        raise ScenarioError("gps: needs the scenario's [trajectory] (type = 'static', 'profile' or 'file')")
    reselect = opts.choice("reselect", ("full", "replace"), "full")
    channels = opts.integer("channels", parameters.N_CHANNELS)
    nav = opts.integer("nav_channels", min(4, channels))
    if not channels >= nav >= 4:
        raise ScenarioError(f"gps: need channels >= nav_channels >= 4, got channels={channels}, nav_channels={nav}")

    def sig2(key: str, var_si: float, unit: str) -> float:
        return _qty(opts, key, float(np.sqrt(var_si)), unit, positive=False) ** 2

    try:
        return GPSErrorDynamics(
            trajectory,
            parse_epoch(opts["epoch"]) if "epoch" in opts else None,
            channels=channels,
            nav_channels=nav,
            mask_angle=_qty(opts, "mask_angle", np.deg2rad(parameters.MASK_ANGLE_DEG), "rad", positive=False),
            reselect=reselect,
            selection_interval=_qty(opts, "selection_interval", 1.0, "s"),
            frozen_satellites=opts.boolean("frozen_satellites", False),
            clock_bias_var0=sig2("clock_bias_sigma0", parameters.CLOCK_BIAS_VAR0, "m"),
            clock_drift_var0=sig2("clock_drift_sigma0", parameters.CLOCK_DRIFT_VAR0, "m/s"),
            atm_tau=_qty(opts, "atm_tau", parameters.ATM_TAU, "s"),
            atm_q=_qty(opts, "atm_q", parameters.ATM_Q, "m^2/s", positive=False),
            atm_var0=sig2("atm_sigma0", parameters.ATM_VAR0, "m"),
            code_tau=_qty(opts, "code_tau", parameters.CODE_TAU, "s"),
            code_q=_qty(opts, "code_q", parameters.CODE_Q, "m^2/s", positive=False),
            code_var0=sig2("code_sigma0", parameters.CODE_VAR0, "m"),
            sat_var0=sig2("sat_sigma0", parameters.SAT_VAR0, "m"),
            bias_drift=opts.boolean("bias_drift", False),
            sv_bias_var0=sig2("sv_bias_sigma0", parameters.SV_BIAS_VAR0, "m"),
            sv_drift_var0=sig2("sv_drift_sigma0", parameters.SV_DRIFT_VAR0, "m/s"),
            prefix=str(opts.get("prefix", "gps")),
            **_receiver_options(opts),
            constellation=_constellation(opts.get("almanac")),  # last: the option values are checked first
        )
    except (KeyError, ValueError) as exc:
        raise ScenarioError(f"gps: {exc}") from None


def _clock(opts: Table) -> AllanClock | None:
    """The clock model of the options: None (the seed's noiseless bias and drift), a preset or h-coefficients."""
    kind = opts.choice("clock", _CLOCKS, "seed")
    h_keys = [k for k in ("clock_h0", "clock_hm1", "clock_hm2") if k in opts]
    if h_keys and kind != "allan":
        raise ScenarioError(f"option(s) {h_keys} need clock = 'allan' (clock is {kind!r})")
    if kind == "seed":
        if "clock_flicker_taus" in opts:
            raise ScenarioError("option 'clock_flicker_taus' needs a clock model (clock = 'tcxo', 'ocxo', 'rubidium' or 'allan')")
        return None
    kw = {}
    if "clock_flicker_taus" in opts:
        taus = opts["clock_flicker_taus"]
        if not isinstance(taus, list) or not taus:
            raise ScenarioError(f"option 'clock_flicker_taus': expected a list of times, got {taus!r}")
        kw["flicker_taus"] = tuple(opts.convert("clock_flicker_taus", v, "s") for v in taus)
    if kind == "allan":
        if not h_keys:
            raise ScenarioError("clock = 'allan' needs clock_h0, clock_hm1 and/or clock_hm2")
        h = [_qty(opts, k, 0.0, u, positive=False) for k, u in (("clock_h0", "s"), ("clock_hm1", "1"), ("clock_hm2", "1/s"))]
        return AllanClock(*h, **kw)
    return AllanClock.preset(kind, **kw)


def _receiver_options(opts: Table) -> dict[str, Any]:
    """The keyword arguments of the receiver error models beyond the seed (docs/gps-ins.md §10-§13)."""
    kw: dict[str, Any] = {"clock": _clock(opts)}
    kw["atmosphere"] = opts.choice("atmosphere", ("seed", "iono-tropo"), "seed")
    atm_keys = [k for k in ("iono_sigma", "iono_tau", "iono_shell_height", "tropo_sigma", "tropo_tau", "tropo_mapping")
                if k in opts]
    if atm_keys and kw["atmosphere"] != "iono-tropo":
        raise ScenarioError(f"option(s) {atm_keys} need atmosphere = 'iono-tropo'")
    iono = opts.get("iono_sigma", "klobuchar")
    kw["iono_sigma"] = None if iono == "klobuchar" else _qty(opts, "iono_sigma", 0.0, "m", positive=False)
    kw["iono_tau"] = _qty(opts, "iono_tau", parameters.IONO_TAU, "s")
    kw["iono_shell_height"] = _qty(opts, "iono_shell_height", delays.IONO_SHELL_HEIGHT, "m")
    kw["tropo_sigma"] = _qty(opts, "tropo_sigma", delays.TROPO_SIGMA_ZENITH, "m", positive=False)
    kw["tropo_tau"] = _qty(opts, "tropo_tau", parameters.TROPO_TAU, "s")
    kw["tropo_mapping"] = opts.choice("tropo_mapping", ("black-eisner", "niell"), "black-eisner")
    kw["multipath"] = opts.boolean("multipath", False)
    if "multipath_tau" in opts and not kw["multipath"]:
        raise ScenarioError("option 'multipath_tau' needs multipath = true")
    kw["multipath_tau"] = _qty(opts, "multipath_tau", parameters.MULTIPATH_TAU, "s")
    kw["selective_availability"] = opts.boolean("selective_availability", False)
    sa_keys = [k for k in ("sa_sigma", "sa_omega", "sa_damping") if k in opts]
    if sa_keys and not kw["selective_availability"]:
        raise ScenarioError(f"option(s) {sa_keys} need selective_availability = true")
    kw["sa_sigma"] = _qty(opts, "sa_sigma", parameters.SA_SIGMA, "m")
    kw["sa_omega"] = _qty(opts, "sa_omega", parameters.SA_OMEGA, "rad/s")
    kw["sa_damping"] = _qty(opts, "sa_damping", parameters.SA_DAMPING, "1")
    if not 0 < kw["sa_damping"] < 1:
        raise ScenarioError(f"option 'sa_damping': expected a damping ratio between 0 and 1, got {opts['sa_damping']!r}")
    return kw


def find_gps(dynamics: Dynamics, prefix: str = "gps") -> GPSErrorDynamics:
    """The GPS error model inside a (composite) dynamics model.

    Parameters
    ----------
    dynamics : Dynamics
        A model or a composite of models.
    prefix : str
        The GPS model's state prefix ("" : the first one).

    Returns
    -------
    GPSErrorDynamics
        The model.

    Raises
    ------
    navsofe.errors.ScenarioError
        If there is none.
    """
    stack = [dynamics]
    while stack:
        d = stack.pop(0)
        if isinstance(d, GPSErrorDynamics) and (d.states.prefix == prefix or not prefix):
            return d
        stack.extend(getattr(d, "parts", []))
        if hasattr(d, "parent"):
            stack.append(d.parent)
    raise ScenarioError(f"GPS measurements need a 'gps' model (prefix {prefix!r}) in the truth models")


_CH_KEYS = {"R", "threshold", "gps", "ins"}


def _threshold(opts: Mapping) -> float | None:
    thr = opts.get("threshold")
    if thr is None:
        return None
    if isinstance(thr, bool) or not isinstance(thr, int | float) or thr <= 0:
        raise ScenarioError(f"key 'threshold': expected a positive number of sigmas, got {thr!r}")
    return float(thr)


def _channel_args(dynamics, options: Table, schedule, name, default_R):
    gp = str(options.get("gps", "gps"))
    ins = str(options.get("ins", "ins"))
    gps = find_gps(dynamics, gp)
    R = _qty(options, "R", default_R, "m^2")
    kw = {"threshold": _threshold(options), "ins_prefix": ins, "gps_prefix": gp}
    return (name, dynamics.states, gps, R, schedule), kw


def _quantization(options: Table) -> str | float | None:
    """The pseudorange's ``quantization``: None, "float32" or a step in m."""
    q = options.get("quantization")
    if q is None or q == "float32":
        return q
    return _qty(options, "quantization", 0.0, "m")


@register_measurement("pseudorange")
def build_pseudorange(dynamics: Dynamics, trajectory, options: Mapping, schedule: Schedule, name: str) -> Pseudorange:
    """Measurement factory of ``type = "pseudorange"``: one per tracking channel (seed eqs
    4.19-4.26).

    Parameters
    ----------
    dynamics : Dynamics
        The system's dynamics; it must hold a ``gps`` model and the LN-93 ``ins.*`` states.
    trajectory : xarray.Dataset
        The scenario's trajectory.
    options : mapping
        The ``[[measurements]]`` table's keys (module docstring), quantities with units.
    schedule : Schedule
        When the measurement is taken.
    name : str
        The measurement's name.

    Returns
    -------
    Pseudorange
        z = rho_INS - rho_GPS per channel [m], R default 1026 ft^2.
    """
    options = options_table(options, "pseudorange", _CH_KEYS | {"quantization"})
    args, kw = _channel_args(dynamics, options, schedule, name, parameters.PSEUDORANGE_R)
    kw["quantization"] = _quantization(options)
    try:
        return Pseudorange(*args, **kw)
    except KeyError as exc:
        raise ScenarioError(f"pseudorange: {exc.args[0]}") from None


@register_measurement("delta_range")
def build_delta_range(dynamics: Dynamics, trajectory, options: Mapping, schedule: Schedule, name: str) -> DeltaRange:
    """Measurement factory of ``type = "delta_range"``: one per tracking channel (seed eqs
    4.27-4.31).

    Parameters
    ----------
    dynamics : Dynamics
        The system's dynamics; it must hold a ``gps`` model and the LN-93 ``ins.*`` states.
    trajectory : xarray.Dataset
        The scenario's trajectory.
    options : mapping
        The ``[[measurements]]`` table's keys (module docstring), quantities with units.
    schedule : Schedule
        When the measurement is taken.
    name : str
        The measurement's name.

    Returns
    -------
    DeltaRange
        Range change over the count interval per channel [m], R default 0.16 ft^2.
    """
    options = options_table(options, "delta_range", _CH_KEYS | {"interval", "model"})
    args, kw = _channel_args(dynamics, options, schedule, name, parameters.DELTA_RANGE_R)
    model = options.choice("model", ("rate", "difference"), "rate")
    try:
        return DeltaRange(*args, interval=_qty(options, "interval", 1.0, "s"), model=model, **kw)
    except KeyError as exc:
        raise ScenarioError(f"delta_range: {exc.args[0]}") from None


@register_measurement("baro")
def build_baro(dynamics: Dynamics, trajectory, options: Mapping, schedule: Schedule, name: str):
    """Measurement factory of ``type = "baro"`` (seed eqs 4.32-4.33).

    Parameters
    ----------
    dynamics : Dynamics
        The system's dynamics; it must hold a ``gps`` model and the LN-93 ``ins.*`` states.
    trajectory : xarray.Dataset
        The scenario's trajectory.
    options : mapping
        The ``[[measurements]]`` table's keys (module docstring), quantities with units.
    schedule : Schedule
        When the measurement is taken.
    name : str
        The measurement's name.

    Returns
    -------
    LinearMeasurement
        z = h_INS - h_baro = delta h + v [m], R default 1e-4 ft^2.
    """
    options = options_table(options, "baro", {"R", "threshold", "ins"})
    ins = str(options.get("ins", "ins"))
    try:
        return baro_measurement(name, dynamics.states, _qty(options, "R", parameters.BARO_R, "m^2"),
                                schedule, _threshold(options), ins)
    except KeyError as exc:
        raise ScenarioError(f"baro: {exc.args[0]}") from None
