"""Scenario files (TOML): read, validate, and build the truth system and the filter design.

The file format is documented in ``docs/user-guide.md``. Every error names the file, the
table/key and what was expected, and is raised as :class:`navsofe.errors.ScenarioError`.
"""

from __future__ import annotations

import copy
import fnmatch
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from navsofe.config import OPTIONS, ConfigSource, Table, check_numbers, read_toml, resolve_file
from navsofe.errors import ScenarioError
from navsofe.estimation.faults import FAULT_KINDS, Fault, with_faults
from navsofe.estimation.nonlinear_truth import TRUTH_DYNAMICS
from navsofe.estimation.problem import (
    FILTER_PATHS,
    TIME_RULES,
    FilterDesign,
    InitialCondition,
    Problem,
)
from navsofe.estimation.second_order import SECOND_ORDER
from navsofe.estimation.system import Dynamics, Schedule, System
from navsofe.models.base import CompositeDynamics
from navsofe.models.generic import ReducedFilter, ReducedMeasurement
from navsofe.models.registry import (
    measurement_factory,
    measurement_names,
    model_factory,
    model_names,
)
from navsofe.scenarios.catalog import library_dir, list_scenarios  # noqa: F401 (re-exported)
from navsofe.scenarios.input_cache import cached
from navsofe.units import power_per_second

TOP_KEYS = {"scenario", "time", "trajectory", "truth", "filter", "measurements", "stages", "run", "initial",
            "faults", "budget", "cascade"}  # [budget]: navsofe.analysis.budget; [cascade]: scenarios/cascade.py
SCHEDULE_KEYS = {"name", "type", "period", "times", "start", "stop", "stages", "outages"}
FILTER_KEYS = {"states", "q_scale", "q_add", "sigma0", "R", "threshold", "update", "precision", "linearization",
               "path", "second_order", "model", "models", "options", "satellite_position", "los_q", "los_tau"}
RUN_KEYS = {"mode", "runs", "seed", "batch", "save_restart", "workers"}
#: The longest time line a scenario may ask for, in steps (10 h at 1 ms).
MAX_STEPS = 1e8


@dataclass
class RunSettings:
    mode: str = "covariance"
    runs: int = 100
    seed: int = 0
    batch: int = 50
    workers: int | None = None
    save_restart: bool = False


@dataclass
class Scenario:
    """A loaded scenario: truth system, filter design, time line and run settings.

    Modify it in code before :func:`navsofe.run` (for example ``sc.filter.update = "joseph"``
    or ``sc.run.runs = 500``).
    """

    name: str
    description: str
    source: str
    truth: System
    filter: FilterDesign
    t0: float
    t_end: float
    dt: float
    output_interval: float
    run: RunSettings = field(default_factory=RunSettings)
    trajectory: Any = None
    initial: InitialCondition | None = None
    stages: list[tuple[str, float, float]] = field(default_factory=list)
    spec: dict = field(default_factory=dict)
    faults: list[Fault] = field(default_factory=list)
    time_rule: str = "midpoint"
    #: ``[truth] dynamics``: "linear" (default) or "nonlinear" (Monte Carlo truth on each
    #: run's own trajectory, :mod:`navsofe.estimation.nonlinear_truth`)
    truth_dynamics: str = "linear"

    def problem(self) -> Problem:
        return Problem(
            truth=with_faults(self.truth, self.faults),
            filter=self.filter,
            t0=self.t0,
            t_end=self.t_end,
            dt=self.dt,
            output_interval=self.output_interval,
            initial=self.initial,
            name=self.name,
            keep_truth=self.run.save_restart,
            stages=list(self.stages),
            faults=list(self.faults),
            time_rule=self.time_rule,
            truth_dynamics=self.truth_dynamics,
        )

    def copy(self) -> Scenario:
        return copy.deepcopy(self)


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """The file of a scenario.

    Parameters
    ----------
    name_or_path : str or Path
        A TOML path, or the name of a shipped scenario.

    Returns
    -------
    Path
        The existing file.

    Raises
    ------
    navsofe.errors.ScenarioError
        If neither exists (the message lists the shipped names).
    """
    return resolve_file(name_or_path, library_dir(), "scenario")


def load_scenario(name_or_path: str | Path | Scenario) -> Scenario:
    """Load and validate a scenario.

    Parameters
    ----------
    name_or_path : str, Path or Scenario
        A shipped scenario's name, a TOML path, or a Scenario (returned as is).

    Returns
    -------
    Scenario
        Truth system, filter design, time line and run settings (SI units).

    Raises
    ------
    navsofe.errors.ScenarioError
        One line naming the file, the table and the key of the first mistake.
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    path = resolve_scenario_path(name_or_path)
    return build_scenario(read_toml(path), source=str(path))


def build_scenario(spec: dict, source: str = "<scenario>") -> Scenario:
    """Build a Scenario from an already-parsed TOML mapping.

    Parameters
    ----------
    spec : dict
        The parsed scenario file (docs/user-guide.md); quantities carry units.
    source : str
        How messages name the file.

    Returns
    -------
    Scenario
        The validated scenario; the models are built through :mod:`navsofe.models.registry`
        and the files they need (trajectory, almanac) are read here.

    Raises
    ------
    navsofe.errors.ScenarioError
        One line naming the file, the table and the key.
    """
    ctx = ConfigSource(source)
    check_numbers(spec, source)  # a spec built in code has not been through read_toml
    ctx.table(spec, "", TOP_KEYS, noun="table")
    meta = ctx.subtable(spec, "scenario", {"name", "description"})
    name = str(meta.get("name", Path(source).stem))
    description = str(meta.get("description", ""))

    # ---- time line and stages ----
    tt = ctx.subtable(spec, "time", {"start", "duration", "end", "step", "output_interval", "rule"})
    t0 = tt.quantity("start", "s", 0.0)
    stages = []
    stage_specs = spec.get("stages", [])
    if not isinstance(stage_specs, list):
        raise ctx.error("expected an array of tables [[stages]]", "stages")
    t = t0
    for i, st in enumerate(stage_specs):
        st = ctx.table(st, f"stages[{i}]", {"name", "duration", "measurements"})
        if "name" not in st or "duration" not in st:
            raise st.error(None, "each stage needs 'name' and 'duration'")
        dur = st.quantity("duration", "s")
        if dur <= 0:
            raise st.error("duration", "expected a positive duration")
        stages.append((str(st["name"]), t, t + dur, st.get("measurements")))
        t += dur
    if "end" in tt:
        t_end = tt.quantity("end", "s")
    elif "duration" in tt:
        t_end = t0 + tt.quantity("duration", "s")
    elif stages:
        t_end = t
    else:
        raise tt.error(None, "needs 'duration' or 'end' (or [[stages]])")
    if stages and abs(t - t_end) > 1e-6:
        raise tt.error(None, f"the stages last until {t} s but the run ends at {t_end} s")
    if t_end <= t0:
        raise tt.error(None, "the run must end after it starts")
    dt = tt.quantity("step", "s", 1.0)
    out_int = tt.quantity("output_interval", "s", 10.0 * dt)
    if dt <= 0 or out_int <= 0:
        raise tt.error(None, "'step' and 'output_interval' must be positive")
    if (t_end - t0) / dt > MAX_STEPS:
        raise tt.error(None, f"the run would take {(t_end - t0) / dt:.3g} steps (at most {MAX_STEPS:.0e})")
    time_rule = str(tt.get("rule", "midpoint"))
    if time_rule not in TIME_RULES:
        raise tt.error("rule", f"expected one of {', '.join(sorted(TIME_RULES))}, got {time_rule!r}")

    # ---- trajectory ----
    trajectory = None
    if "trajectory" in spec:
        trajectory = cached("trajectory", [ctx.source, spec["trajectory"], t0, t_end],
                            lambda: _load_trajectory(ctx, spec["trajectory"], t0, t_end))

    # ---- truth ----
    truth_spec = spec.get("truth")
    if not isinstance(truth_spec, dict):
        raise ctx.error("missing [truth] table (model = ...)", "truth")
    truth_spec = dict(truth_spec)
    truth_dynamics = truth_spec.pop("dynamics", "linear")
    if truth_dynamics not in TRUTH_DYNAMICS:
        raise ctx.error(f"dynamics: expected 'linear' or 'nonlinear', got {truth_dynamics!r}", "truth")
    dyn = _build_truth_dynamics(ctx, truth_spec, trajectory)

    # ---- measurements ----
    meas_specs = spec.get("measurements", [])
    if not isinstance(meas_specs, list):
        raise ctx.error("expected an array of tables [[measurements]]", "measurements")
    meas_specs = [ctx.table(ms, f"measurements[{i}]") for i, ms in enumerate(meas_specs)]
    stage_names = {s[0] for s in stages}
    seen = set()
    for ms in meas_specs:
        if "name" not in ms or "type" not in ms:
            raise ms.error(None, "each measurement needs 'name' and 'type'")
        if str(ms["name"]) in seen:
            raise ms.error("name", f"duplicate measurement name {ms['name']!r}")
        seen.add(str(ms["name"]))

    def build_measurements(dynamics):
        out = []
        for ms in meas_specs:
            sched = _schedule(ms, t0, t_end, stages, stage_names)
            opts = ConfigSource(ctx.source, style=OPTIONS).table(
                {k: v for k, v in ms.items() if k not in SCHEDULE_KEYS}, ms.name)
            try:
                factory = measurement_factory(str(ms["type"]))
            except KeyError:
                raise ms.error("type", f"unknown measurement type {ms['type']!r}; known: {measurement_names()}") from None
            try:
                out.append(factory(dynamics, trajectory, opts, sched, str(ms["name"])))
            except ScenarioError as exc:
                if getattr(exc, "located", False):
                    raise
                raise ms.error(None, str(exc)) from None
            except OverflowError:
                raise ms.error(None, "a value is out of range (it overflows)") from None
        return out

    measurements = build_measurements(dyn)
    for ms, m in zip(meas_specs, measurements, strict=True):
        m.threshold = check_threshold(ms, "threshold", m.threshold)
    truth = System(dyn, measurements)

    # ---- filter ----
    fspec = spec.get("filter", {})
    fdyn = None
    if isinstance(fspec, dict) and ("model" in fspec or "models" in fspec):
        mspec = {k: fspec[k] for k in ("model", "models", "options") if k in fspec}
        fdyn = _build_truth_dynamics(ctx, mspec, trajectory, where="filter")
    design = _build_filter(ctx, fspec, truth, fdyn, t0=t0)

    # ---- run settings ----
    rs = ctx.subtable(spec, "run", RUN_KEYS)
    run = RunSettings()
    run.mode = rs.choice("mode", ("covariance", "montecarlo"), run.mode)
    for key in ("runs", "seed", "batch", "workers"):
        setattr(run, key, rs.integer(key, getattr(run, key), minimum=0 if key == "seed" else 1))
    if "save_restart" in rs:
        run.save_restart = bool(rs["save_restart"])

    # ---- initial conditions (restart) ----
    initial = None
    ini = ctx.subtable(spec, "initial", {"restart"})
    if "restart" in ini:
        rpath = ctx.relative(ini["restart"])
        from navsofe.io.results import read_restart

        initial = read_restart(rpath, truth.states, design.system.states)
        check_restart(ctx, initial, rpath)

    return Scenario(
        name=name, description=description, source=source, truth=truth, filter=design,
        t0=t0, t_end=t_end, dt=dt, output_interval=out_int, run=run, trajectory=trajectory,
        initial=initial, stages=[(s[0], s[1], s[2]) for s in stages], spec=spec,
        faults=_faults(ctx, spec, truth, t0, t_end), time_rule=time_rule, truth_dynamics=truth_dynamics,
    )


FAULT_KEYS = {"kind", "time", "size", "rate", "measurement", "component", "state"}


def _faults(ctx: ConfigSource, spec: dict, truth: System, t0: float, t_end: float) -> list[Fault]:
    """The ``[[faults]]`` tables: faults injected in the truth (:mod:`navsofe.estimation.faults`)."""
    specs = spec.get("faults", [])
    if not isinstance(specs, list):
        raise ctx.error("expected an array of tables [[faults]]", "faults")
    out = []
    for i, fs in enumerate(specs):
        ft = ctx.table(fs, f"faults[{i}]", FAULT_KEYS)
        kind = ft.choice("kind", FAULT_KINDS)
        time = ft.quantity("time", "s")
        if not t0 <= time <= t_end:
            raise ft.error("time", f"expected a time within the run ({t0:g} to {t_end:g} s), got {time:g} s")
        if kind == "state_jump":
            name = ft.string("state")
            if name not in truth.states:
                raise ft.error("state", f"no truth state {name!r}")
            idx = truth.states.index(name)
            out.append(Fault(kind, time, size=ft.quantity("size", truth.states.units[idx] or None), state=idx,
                             label=f"{kind} of {name} at {time:g} s"))
            continue
        mname = ft.string("measurement")
        try:
            m = truth.measurement(mname)
        except KeyError:
            raise ft.error("measurement", f"no such measurement {mname!r}") from None
        comp = ft.lookup("component", 0)
        if isinstance(comp, bool) or not isinstance(comp, int | str) or (isinstance(comp, int) and comp < 0):
            raise ft.error("component", f"expected a component label or a non-negative position, got {comp!r}")
        unit = getattr(m, "unit", "") or None
        size = rate = 0.0
        if kind == "ramp":
            rate = ft.quantity("rate", f"{unit}/s" if unit else None)
        else:
            size = ft.quantity("size", unit)
        out.append(Fault(kind, time, size=size, rate=rate, measurement=mname, component=comp,
                         label=f"{kind} on {mname} {comp} at {time:g} s"))
    return out


def _load_trajectory(ctx: ConfigSource, tspec: dict, t0: float, t_end: float):
    tspec = ctx.table(tspec, "trajectory", {"type", "lat", "lon", "alt", "heading", "profile", "file", "rate",
                                            "prepend_hold"})
    kind = tspec.choice("type", ("static", "profile", "file"))
    rate = tspec.quantity("rate", "Hz", 1.0)
    if kind == "static":
        from navsofe.trajectory.generator import static_trajectory

        lat = tspec.quantity("lat", "rad")
        lon = tspec.quantity("lon", "rad")
        alt = tspec.quantity("alt", "m", 0.0)
        heading = tspec.quantity("heading", "rad", 0.0)
        if not -np.pi / 2 < lat < np.pi / 2:
            raise tspec.error("lat", "latitude must be strictly between -90 and 90 deg")
        return static_trajectory(lat, lon, alt, duration=t_end, rate=rate, heading=heading)
    if kind == "profile":
        from navsofe.trajectory.generator import generate_profile

        if "profile" not in tspec:
            raise tspec.error(None, "type 'profile' needs 'profile' (a shipped name or a TOML path)")
        prof = str(tspec["profile"])
        if Path(prof).suffix == ".toml":
            prof = str(ctx.relative(prof))
        ds = generate_profile(prof, rate=rate, imu_rate=rate)  # the models need no IMU increments
    else:
        from navsofe.io.trajectory import read_trajectory

        if "file" not in tspec:
            raise tspec.error(None, "type 'file' needs 'file'")
        ds = read_trajectory(ctx.relative(tspec["file"]))
    if "prepend_hold" in tspec:
        hold = tspec.quantity("prepend_hold", "s")
        if hold < 0:
            raise tspec.error("prepend_hold", "expected a non-negative duration")
        ds = prepend_hold(ds, hold)
    tmax = float(ds["time"].values[-1])
    if tmax < t_end - 1e-6:
        raise tspec.error(None, f"the trajectory ends at {tmax:g} s, before the run ends ({t_end:g} s)")
    return ds


def prepend_hold(ds, duration: float):
    """The trajectory preceded by ``duration`` seconds at rest at its first sample.

    For an alignment on the ground before a flight profile: the first sample must be at rest
    (zero velocity and attitude rates), and is repeated at the trajectory's own rate; the
    profile's times are shifted by ``duration``. IMU-rate variables are dropped.
    """
    from navsofe.errors import ScenarioError

    if duration <= 0:
        return ds
    first = ds.isel(time=0)
    speed = float(np.sqrt(sum(float(first[v]) ** 2 for v in ("vel_east", "vel_north", "vel_up"))))
    rates = max(abs(float(first[v])) for v in ("roll_rate", "pitch_rate", "yaw_rate"))
    if speed > 1e-9 or rates > 1e-12:
        raise ScenarioError("[trajectory] prepend_hold: the trajectory does not start at rest")
    t = ds["time"].values
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    n = int(round(duration / dt))
    imu_vars = [v for v in ds.data_vars if "time_imu" in ds[v].dims]
    body = ds.drop_vars(imu_vars + (["time_imu"] if "time_imu" in ds.coords else []))
    # one indexed selection (sample 0 n times, then every sample), not a concatenation of n copies
    rows = np.concatenate([np.zeros(n, dtype=int), np.arange(len(t))])
    times = np.concatenate([np.arange(n) * dt, t + n * dt])
    out = body.isel(time=rows).assign_coords(time=("time", times, body["time"].attrs))
    out.attrs = dict(ds.attrs, prepend_hold_s=n * dt)
    return out


def _build_truth_dynamics(ctx: ConfigSource, tspec: dict, trajectory, where: str = "truth") -> Dynamics:
    if "models" in tspec:
        ctx.table(tspec, where, {"models"})
        parts = []
        for i, m in enumerate(tspec["models"]):
            parts.append(_one_model(ctx, m, f"{where}.models[{i}]", trajectory))
        return parts[0] if len(parts) == 1 else CompositeDynamics(parts)
    ctx.table(tspec, where, {"model", "options"})
    return _one_model(ctx, tspec, where, trajectory)


def _one_model(ctx: ConfigSource, m: dict, where: str, trajectory) -> Dynamics:
    m = ctx.table(m, where, {"model", "options"})
    if "model" not in m:
        raise m.error(None, "missing key 'model'")
    try:
        factory = model_factory(str(m["model"]))
    except KeyError:
        raise m.error("model", f"unknown model {m['model']!r}; known: {model_names()}") from None
    opts = dict(m.sub("options"))  # not a table: one line naming it
    if str(m["model"]) == "gps":  # the loader reads the files models need; models read none
        alm = opts.get("almanac")
        opts["almanac"] = cached("almanac", [ctx.source, alm], lambda: _read_almanac(ctx, alm, f"{where}.options"))
    try:
        dyn = factory(trajectory, ConfigSource(ctx.source, style=OPTIONS).table(opts, f"{where}.options"))
    except ScenarioError as exc:
        if getattr(exc, "located", False):  # the options' reader named the file, table and option
            raise
        raise m.error("options", str(exc)) from None
    except OverflowError:  # a finite option whose square or product is not (sigma0 = "1e200 m")
        raise m.error("options", "P0 is not finite (a value overflows)") from None
    _check_p0(ctx, dyn.initial_covariance(), f"{where}: P0")
    return dyn


def _read_almanac(ctx: ConfigSource, path, where: str):
    """The almanac Dataset of the YUMA file ``path`` (None: the almanac shipped with navsofe); a
    relative path starts at the scenario file's folder, as trajectory files do."""
    from navsofe.io.almanac import read_default_almanac, read_yuma

    if path is None:
        return read_default_almanac()
    p = ctx.relative(str(path))
    if not p.exists():
        raise ctx.error(f"gps: option 'almanac': no such file {p}", where)
    return read_yuma(p)


def check_restart(ctx: ConfigSource, initial: InitialCondition, path: Path) -> None:
    """A restart file's covariances pass the checks of a P0 from the scenario file
    (:func:`_check_p0`): the filter's P, and the joint truth/error covariance when saved."""
    where = f"initial.restart ({path})"
    _check_p0(ctx, np.asarray(initial.p_filter, float), f"{where}: restart_p_filter")
    joint = np.block([[initial.p_tt, initial.p_te], [np.asarray(initial.p_te).T, initial.p_ee]])
    _check_p0(ctx, np.asarray(joint, float), f"{where}: restart_p_tt/p_te/p_ee")


def check_threshold(tab: Table, key: str, value) -> float | None:
    """A residual-monitoring threshold k (reject |r| > k sigma): None (no monitoring) or a finite
    number > 0; ``nan`` or ``-1`` would reject every update and let the filter diverge silently."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise tab.error(key, f"expected a positive number of sigmas, got {value!r}")
    if not (np.isfinite(value) and value > 0):
        raise tab.error(key, f"expected a finite positive number of sigmas, got {value!r}")
    return float(value)


def _check_p0(ctx: ConfigSource, P0: np.ndarray, where: str) -> None:
    d = np.diagonal(P0)
    if not np.all(np.isfinite(P0)):
        raise ctx.error("the initial covariance has entries that are not finite (NaN or inf)", where)
    if np.any(d < 0):
        raise ctx.error("negative variance in the initial covariance", where)
    if not np.allclose(P0, P0.T, rtol=1e-10, atol=0):
        raise ctx.error("the initial covariance is not symmetric", where)
    w = np.linalg.eigvalsh(0.5 * (P0 + P0.T))
    if w.min() < -1e-9 * max(w.max(), 1e-300):
        raise ctx.error(f"the initial covariance is not positive semi-definite (eigenvalue {w.min():.3g})", where)


def _schedule(ms: Table, t0, t_end, stages, stage_names) -> Schedule:
    if "times" in ms:
        times = ms.quantities("times", "s")
        sched = Schedule(times=[float(v) for v in np.atleast_1d(times)])
    else:
        if "period" not in ms:
            raise ms.error(None, "needs 'period' (or explicit 'times')")
        period = ms.quantity("period", "s")
        if period <= 0:
            raise ms.error("period", "expected a positive period")
        start = ms.quantity("start", "s", t0)
        stop = ms.quantity("stop", "s", float("inf"))
        if stop < start:
            raise ms.error("stop", f"{stop:g} s is before 'start' ({start:g} s)")
        sched = Schedule(period=period, start=start, stop=stop)
    outs = []
    for j, o in enumerate(ms.get("outages", [])):
        if not isinstance(o, list) or len(o) != 2:
            raise ms.error(f"outages[{j}]", "expected [start, end]")
        window = ms.source.table({"start": o[0], "end": o[1]}, f"{ms.name}.outages[{j}]")
        a, b = window.quantity("start", "s"), window.quantity("end", "s")
        if b <= a:
            raise ms.error(f"outages[{j}]", f"the outage must end after it starts, got [{a:g} s, {b:g} s]")
        outs.append((a, b))
    sched.outages = outs
    mname = str(ms["name"])
    active = ms.get("stages")
    if active is not None:
        unknown = set(active) - stage_names
        if unknown:
            raise ms.error("stages", f"unknown stage(s) {sorted(unknown)}")
        sched.windows = [(s[1], s[2]) for s in stages if s[0] in active]
    elif any(s[3] is not None for s in stages):
        sched.windows = [(s[1], s[2]) for s in stages if s[3] is not None and mname in s[3]]
    return sched


def _match(states, pattern: str, where: str, ctx: ConfigSource) -> list[int]:
    hits = [i for i, n in enumerate(states.names) if fnmatch.fnmatchcase(n, pattern)]
    if not hits:
        hits = [i for i, g in enumerate(states.groups) if fnmatch.fnmatchcase(g, pattern)]
    if not hits:
        raise ctx.error(f"no state matches {pattern!r}", where)
    return hits


def _build_filter(ctx: ConfigSource, fspec: dict, truth: System, own=None, t0: float = 0.0) -> FilterDesign:
    """The filter design: the truth model itself, a subset of it, or its own dynamics (``own``,
    built from ``[filter] model``; its states must carry truth state names, and it sees the
    truth's measurement models through that mapping, h_f(x_f) = h(T^T x_f)), retuned by the
    override tables; with ``satellite_position = "los"`` or ``"los+atm"`` each GPS channel's
    satellite (and atmosphere) states become one combination state along the line of sight
    (:mod:`navsofe.models.gps.los`)."""
    fspec = ctx.table(fspec, "filter", FILTER_KEYS)
    if own is not None:
        if "states" in fspec:
            raise fspec.error("states", "give either a filter 'model' or 'states' (a subset of the truth)")
        missing = [nm for nm in own.states.names if nm not in truth.states]
        if missing:
            raise fspec.error("model", f"filter states not in the truth model: {missing[:5]}")
        idx = [truth.states.index(nm) for nm in own.states.names]
        base = System(own, [ReducedMeasurement(m, idx, len(truth.states)) for m in truth.measurements])
    else:
        base = truth
    ts = base.states
    n = len(ts)
    sel = fspec.get("states", "all")
    if sel == "all":
        keep = list(range(n))
    else:
        if isinstance(sel, str):
            sel = [sel]
        keep = []
        for pat in sel:
            for i in _match(ts, pat, "filter.states", ctx):
                if i not in keep:
                    keep.append(i)
        keep.sort()
    combos = _los_states(ctx, fspec, truth, own, keep) if "satellite_position" in fspec else None
    pos = {k: j for j, k in enumerate(keep)}
    q_scale = np.ones(len(keep))
    q_add = np.zeros(len(keep))
    p0 = {}
    tab = fspec.sub("q_scale")
    for pat in tab:
        f = tab.quantity(pat, "1")
        if f < 0:
            raise tab.error(pat, "expected a non-negative factor")
        for i in _match(ts, pat, f"filter.q_scale.{pat}", ctx):
            if i in pos:
                q_scale[pos[i]] = f
    tab = fspec.sub("q_add")
    for pat in tab:
        for i in _match(ts, pat, f"filter.q_add.{pat}", ctx):
            if i in pos:
                q = tab.quantity(pat, power_per_second(ts.units[i]))
                if q < 0:
                    raise tab.error(pat, "expected a non-negative spectral density")
                q_add[pos[i]] = q
    tab = fspec.sub("sigma0")
    for pat in tab:
        for i in _match(ts, pat, f"filter.sigma0.{pat}", ctx):
            if i in pos:
                s = tab.quantity(pat, ts.units[i])
                if s < 0:
                    raise tab.error(pat, "expected a non-negative standard deviation")
                p0[pos[i]] = s * s
    R_over = {}
    tab = fspec.sub("R")
    for mname in tab:
        try:
            truth.measurement(mname)
        except KeyError:
            raise tab.error(mname, "no such measurement") from None
        r = tab.quantity(mname, None)
        if r <= 0:
            raise tab.error(mname, "expected a positive variance")
        R_over[mname] = r
    thr = {}
    tab = fspec.sub("threshold")
    for mname in tab:
        try:
            truth.measurement(mname)
        except KeyError:
            raise tab.error(mname, "no such measurement") from None
        thr[mname] = check_threshold(tab, mname, tab.quantity(mname, "1"))
    update = fspec.choice("update", ("ud", "joseph"), "ud")
    prec = fspec.choice("precision", ("float64", "float32"), "float64")
    lin = fspec.choice("linearization", ("estimate", "nominal"), "estimate")
    path = fspec.choice("path", FILTER_PATHS, "auto")
    second = fspec.choice("second_order", SECOND_ORDER, "auto")
    if second == "on" and lin != "estimate":
        raise fspec.error("second_order", "the second-order term is the extended Kalman filter's "
                          "(linearization = 'estimate')")
    for mname, k in thr.items():  # residual monitoring is a filter setting, not a model change
        base.measurement(mname).threshold = k
    tuned = bool(len(keep) != n or np.any(q_scale != 1) or np.any(q_add) or p0 or R_over)
    nt = len(truth.states)
    T = np.zeros((len(keep), nt))
    T[np.arange(len(keep)), [truth.states.index(ts.names[k]) for k in keep]] = 1.0
    if combos:
        from navsofe.models.combination import CombinationFilter, CombinationMeasurement

        fd = CombinationFilter(base.dynamics, keep, combos, q_scale, q_add, p0, t0=t0)
        fm = [CombinationMeasurement(m, fd, R_over.get(m.name)) for m in base.measurements]
        _check_p0(ctx, fd.initial_covariance(), "filter: P0")
        return FilterDesign(system=System(fd, fm), mapping=fd.map, matched=False, update=update,
                            dtype=np.float32 if prec == "float32" else np.float64, linearization=lin, path=path,
                        second_order=second)
    if not tuned:
        system = base
    else:
        fd = ReducedFilter(base.dynamics, keep, q_scale, q_add, p0)
        fm = [ReducedMeasurement(m, keep, n, R_over.get(m.name)) for m in base.measurements]
        system = System(fd, fm)
        _check_p0(ctx, fd.initial_covariance(), "filter: P0")
    matched = not tuned and own is None
    return FilterDesign(system=system, mapping=T, matched=matched, update=update,
                        dtype=np.float32 if prec == "float32" else np.float64, linearization=lin, path=path,
                        second_order=second)


def _los_states(ctx: ConfigSource, fspec, truth: System, own, keep: list[int]) -> list:
    """``[filter] satellite_position``: "xyz" (the truth's three states per channel) or one
    combination state per GPS channel ("los", "los+atm"); removes the states they replace
    from ``keep`` (in place) and returns the combination states (empty for "xyz")."""
    kind = fspec.choice("satellite_position", ("xyz", "los", "los+atm"), "xyz")
    if kind == "xyz":
        return []
    from navsofe.models.gps.los import los_combinations
    from navsofe.models.gps.model import GPSErrorDynamics

    if own is not None:
        raise fspec.error("satellite_position", "takes a filter built from the truth's states, not a filter 'model'")
    dyn = truth.dynamics
    parts = getattr(dyn, "parts", [dyn])
    gps = [p for p in parts if isinstance(p, GPSErrorDynamics)]
    if len(gps) != 1:
        raise fspec.error("satellite_position", "needs a truth with one 'gps' model")
    gps = gps[0]
    q = fspec.quantity("los_q", "m^2/s", 0.0)
    if q < 0:
        raise fspec.error("los_q", "expected a non-negative spectral density")
    tau = fspec.quantity("los_tau", "s", 0.0) if "los_tau" in fspec else None
    if tau is not None and tau <= 0:
        raise fspec.error("los_tau", "expected a positive time constant")
    combos = los_combinations(truth.states, gps, kind, gps.states.prefix, q=q, tau=tau)
    replaced = {int(i) for c in combos for i in c.support}
    keep[:] = [k for k in keep if k not in replaced]
    return combos
