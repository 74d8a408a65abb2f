"""The ``[cascade]`` table of a scenario: the receiver's navigation filter feeding an INS filter
(seed §1.2-1.3; docs/architectures.md), built as a :class:`~navsofe.estimation.chain.FilterChain`.

Keys (quantities with units; every key optional):

* ``receiver_measurements`` (["pseudorange", "delta_range"]): the truth's GPS measurements the
  receiver filter processes (their ``period`` is its rate, e.g. "1 s");
* ``ins_measurements`` (["vel_x", "vel_y", "baro"]): truth measurements the INS filter processes
  itself (alignment, baro);
* ``[cascade.receiver]``: ``accel_psd`` ("1 m^2/s^3", white acceleration per axis),
  ``position_sigma0`` ("100 m"), ``velocity_sigma0`` ("1 m/s"), ``clock`` ("truth": the GPS
  model's clock F, Q and P0), ``R_pseudorange`` / ``R_delta_range`` (default the truth's);
* ``[cascade.ins]``: ``states`` (LN-93 state patterns, default the navigation errors and the
  correlated and trend sensor states, 29), ``interval`` ("10 s"), ``start`` ("490 s"), ``outputs``
  (["position", "velocity"]), ``R`` ("receiver": the receiver's claimed covariance, or "fixed"),
  ``r_scale`` (1), ``position_sigma`` ("10 m") / ``velocity_sigma`` ("0.1 m/s") for ``R =
  "fixed"``, ``markov`` (false), ``markov_tau`` ("300 s"), ``markov_position_sigma`` ("10 m"),
  ``markov_velocity_sigma`` ("0.1 m/s"), ``outages`` (list of [start, end]: no receiver output),
  ``[cascade.ins.q_add]`` (state pattern -> added spectral density).
"""

from __future__ import annotations

import fnmatch

import numpy as np

from navsofe.config import ConfigSource, Table
from navsofe.errors import ScenarioError
from navsofe.estimation.chain import FilterChain, SecondFilter
from navsofe.estimation.problem import FilterDesign, Problem
from navsofe.estimation.system import Schedule, System
from navsofe.units import power_per_second

__all__ = ["CASCADE_KEYS", "build_chain", "is_cascade"]

CASCADE_KEYS = {"receiver_measurements", "ins_measurements", "receiver", "ins"}
RECEIVER_KEYS = {"accel_psd", "position_sigma0", "velocity_sigma0", "clock", "R_pseudorange", "R_delta_range"}
INS_KEYS = {"states", "interval", "start", "outputs", "R", "r_scale", "position_sigma", "velocity_sigma", "markov",
            "markov_tau", "markov_position_sigma", "markov_velocity_sigma", "outages", "q_add"}
DEFAULT_INS_STATES = ("ins.general", "ins.correlated", "ins.trend")


def is_cascade(sc) -> bool:
    """True when the scenario has a ``[cascade]`` table."""
    return isinstance(getattr(sc, "spec", None), dict) and "cascade" in sc.spec


def _names(tab: Table, key: str, default: list[str]) -> list[str]:
    v = tab.get(key, default)
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
        raise tab.error(key, f"expected a list of names, got {v!r}")
    return list(v)


def build_chain(sc) -> FilterChain:
    """The filter chain of a cascade scenario.

    Parameters
    ----------
    sc : Scenario
        A loaded scenario with a ``[cascade]`` table, a GPS truth (models ln93 + gps) and a
        trajectory.

    Returns
    -------
    FilterChain
        Truth + receiver filter (first) and the INS filter (second).

    Raises
    ------
    navsofe.errors.ScenarioError
        One line naming the table and key of a bad setting.
    """
    from navsofe.models.cascade import (
        ReceiverMeasurement,
        ReceiverNavDynamics,
        ReceiverOutput,
        ReceiverTruthMeasurement,
        ins_filter,
        ins_local_indices,
        receiver_output_measurement,
        truth_measurement_link,
    )
    from navsofe.models.gps import DeltaRange, NominalTrajectory, find_gps

    ctx = ConfigSource(sc.source)
    cas = ctx.subtable(sc.spec, "cascade", CASCADE_KEYS)
    truth = sc.truth
    states = truth.states
    if sc.trajectory is None:
        raise ctx.error("a cascade needs a [trajectory]", "cascade")
    try:
        gps = find_gps(truth.dynamics)
        ins_idx = ins_local_indices(states)
    except (ScenarioError, KeyError):
        raise ctx.error("a cascade needs the truth models ln93 and gps", "cascade") from None
    nominal = NominalTrajectory(sc.trajectory)
    known = [m.name for m in truth.measurements]

    def measurement(tab, key, name):
        if name not in known:
            raise tab.error(key, f"no measurement named {name!r}; the scenario has {known}")
        return truth.measurement(name)

    # ---- receiver filter ----
    rc = cas.sub("receiver", RECEIVER_KEYS)
    q_a = rc.quantity("accel_psd", "m^2/s^3", 1.0)
    sp0 = rc.quantity("position_sigma0", "m", 100.0)
    sv0 = rc.quantity("velocity_sigma0", "m/s", 1.0)
    for k, v in (("accel_psd", q_a), ("position_sigma0", sp0), ("velocity_sigma0", sv0)):
        if not v >= 0 or not np.isfinite(v):
            raise rc.error(k, f"expected a non-negative value, got {rc[k]!r}")
    rc.choice("clock", ("truth",), "truth")
    i_b, i_d = states.index(f"{gps.states.prefix}.clock_bias"), states.index(f"{gps.states.prefix}.clock_drift")
    F, Q = truth.dynamics.matrices(sc.t0)
    P0 = truth.dynamics.initial_covariance()
    nominal_first = ReceiverNavDynamics(nominal, q_a, (Q[i_b, i_b], Q[i_d, i_d]),
                                        [sp0 ** 2] * 3 + [sv0 ** 2] * 3 + [P0[i_b, i_b], P0[i_d, i_d]])
    rnames = _names(cas, "receiver_measurements", ["pseudorange", "delta_range"])
    if not rnames:
        raise cas.error("receiver_measurements", "the receiver filter needs at least one measurement")
    t_meas, f_meas = [], []
    for nm in rnames:
        m = measurement(cas, "receiver_measurements", nm)
        if not hasattr(m, "geometry"):
            raise cas.error("receiver_measurements", f"{nm!r} is not a GPS channel measurement (pseudorange, delta_range)")
        rkey = "R_delta_range" if isinstance(m, DeltaRange) else "R_pseudorange"
        R = rc.quantity(rkey, None, None) if rkey in rc else None
        if R is not None and not R > 0:
            raise rc.error(rkey, "expected a positive variance")
        t_meas.append(ReceiverTruthMeasurement(m, ins_idx))
        f_meas.append(ReceiverMeasurement(m, nominal, ins_idx, i_b, i_d, R))
    T1 = np.zeros((8, len(states)))
    T1[6, i_b] = T1[7, i_d] = 1.0
    first = Problem(System(truth.dynamics, t_meas), FilterDesign(System(nominal_first, f_meas), T1),
                    sc.t0, sc.t_end, sc.dt, sc.output_interval, name=sc.name, stages=list(sc.stages))

    # ---- INS filter ----
    it = cas.sub("ins", INS_KEYS)
    pats = _names(it, "states", list(DEFAULT_INS_STATES))
    keep = []
    for p in pats:
        hits = [i for i, (n, g) in enumerate(zip(states.names, states.groups, strict=True))
                if (fnmatch.fnmatchcase(n, p) or fnmatch.fnmatchcase(g, p)) and n.startswith("ins.")]
        if not hits:
            raise it.error("states", f"no LN-93 state matches {p!r}")
        keep.extend(i for i in hits if i not in keep)
    keep = sorted(keep)
    q_add = np.zeros(len(keep))
    qt = it.sub("q_add")
    for p in qt:
        hits = [j for j, i in enumerate(keep) if fnmatch.fnmatchcase(states.names[i], p)
                or fnmatch.fnmatchcase(states.groups[i], p)]
        if not hits:
            raise qt.error(p, "no state of the INS filter matches")
        for j in hits:
            q = qt.quantity(p, power_per_second(states.units[keep[j]]))
            if not q >= 0 or not np.isfinite(q):
                raise qt.error(p, "expected a non-negative spectral density")
            q_add[j] = q
    markov = None
    if it.boolean("markov", False):
        tau = it.quantity("markov_tau", "s", 300.0)
        msp = it.quantity("markov_position_sigma", "m", 10.0)
        msv = it.quantity("markov_velocity_sigma", "m/s", 0.1)
        for k, v in (("markov_tau", tau), ("markov_position_sigma", msp), ("markov_velocity_sigma", msv)):
            if not v > 0 or not np.isfinite(v):
                raise it.error(k, "expected a positive value")
        markov = (tau, msp, msv)
    dyn2, n_mk = ins_filter(truth.dynamics, keep, q_add, markov)
    n2 = len(dyn2.states)
    Tx = np.zeros((n2, len(states)))
    Tx[np.arange(len(keep)), keep] = 1.0
    Tr = np.zeros((n2, 8))
    if n_mk:
        Tr[len(keep):, 0:6] = np.eye(6)  # mk = the receiver's output error (estimate - truth), ECEF
    interval = it.quantity("interval", "s", 10.0)
    start = it.quantity("start", "s", 490.0)
    if not interval > 0 or not np.isfinite(interval):
        raise it.error("interval", f"expected a positive interval, got {it.get('interval')!r}")
    if not sc.t0 <= start <= sc.t_end:
        raise it.error("start", f"the first INS update must lie in the run [{sc.t0:g} s, {sc.t_end:g} s]")
    outs = []
    for j, o in enumerate(it.get("outages", [])):
        if not isinstance(o, list) or len(o) != 2:
            raise it.error(f"outages[{j}]", "expected [start, end]")
        w = ctx.table({"start": o[0], "end": o[1]}, f"cascade.ins.outages[{j}]")
        a, b = w.quantity("start", "s"), w.quantity("end", "s")
        if not b > a:
            raise it.error(f"outages[{j}]", "the outage must end after it starts")
        outs.append((a, b))
    r_mode = it.choice("R", ("receiver", "fixed"), "receiver")
    r_scale = it.quantity("r_scale", "1", 1.0)
    if not r_scale > 0 or not np.isfinite(r_scale):
        raise it.error("r_scale", f"expected a positive factor, got {it.get('r_scale')!r}")
    sched = Schedule(period=interval, start=start, stop=sc.t_end, outages=outs)
    links = []
    for nm in _names(cas, "ins_measurements", [n for n in ("vel_x", "vel_y", "baro") if n in known]):
        links.append(truth_measurement_link(measurement(cas, "ins_measurements", nm), keep, n2))
    outputs = _names(it, "outputs", ["position", "velocity"])
    if not outputs:
        raise it.error("outputs", "the INS filter needs the receiver's position or velocity")
    for q in outputs:
        if q not in ("position", "velocity"):
            raise it.error("outputs", f"expected 'position' and/or 'velocity', got {q!r}")
        sig = it.quantity(f"{q}_sigma", "m" if q == "position" else "m/s", 10.0 if q == "position" else 0.1)
        if not sig > 0:
            raise it.error(f"{q}_sigma", "expected a positive sigma")
        ro = ReceiverOutput(q, nominal, ins_idx, np.asarray(keep), n_mk, r_mode, r_scale, sig, len(states))
        links.append(receiver_output_measurement(f"receiver_{q}", ro, sched))
    return FilterChain(first, SecondFilter(dyn2, Tx, Tr, links))
