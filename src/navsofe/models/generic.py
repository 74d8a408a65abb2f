"""Generic building blocks usable from scenario files.

* model ``"lti"``: a linear time-invariant model written out state by state, with
  per-state kind ``bias`` (random constant), ``random_walk`` (PSD q) or ``markov``
  (first-order Gauss–Markov: time constant tau and steady-state sigma, so
  F = -1/tau, Qc = 2 sigma^2 / tau), plus optional extra F entries.
* measurement ``"state"``: z = sum_i c_i x_i + v (one row) or several rows.
* :class:`ReducedFilter` / :class:`ReducedMeasurement`: a filter that keeps a subset of a
  model's states (reduced order) and retunes its Q, P0 and R, for filter design studies.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from navsofe.config import options_table
from navsofe.errors import ScenarioError
from navsofe.estimation.system import (
    Dynamics,
    MatrixEntries,
    Measurement,
    Schedule,
    State,
    StateSpace,
)
from navsofe.models.base import LinearMeasurement, LinearTimeInvariant
from navsofe.models.registry import register_measurement, register_model
from navsofe.units import power_per_second


@register_model("lti")
def build_lti(trajectory, options: Mapping) -> LinearTimeInvariant:
    """States from ``options['states']`` (a list of tables with name, unit, kind, ...)."""
    options = options_table(options, "lti", {"states", "F", "prefix"})
    specs = options.get("states")
    if not specs or not isinstance(specs, list):
        raise options.error("states", "expected a list of state tables")
    states = []
    n = len(specs)
    F = np.zeros((n, n))
    Q = np.zeros((n, n))
    P0 = np.zeros((n, n))
    allowed = {"name", "unit", "kind", "group", "sigma0", "q", "tau", "sigma", "description"}
    for i, raw in enumerate(specs):
        s = options.source.table(raw, f"{options.name}.states[{i}]", allowed, noun="key")
        if "name" not in s or "unit" not in s:
            raise s.error(None, "needs 'name' and 'unit'")
        unit = s.string("unit")
        kind = s.choice("kind", ("bias", "random_walk", "markov"), "bias")
        states.append(State(s.string("name"), unit, s.string("group", ""), s.string("description", "")))
        sig0 = s.quantity("sigma0", unit, 0.0)
        if sig0 < 0:
            raise s.error("sigma0", "expected a non-negative standard deviation")
        P0[i, i] = sig0**2
        if kind == "random_walk":
            q = s.quantity("q", power_per_second(unit), 0.0)
            if q < 0:
                raise s.error("q", "expected a non-negative spectral density")
            Q[i, i] = q
        elif kind == "markov":
            tau = s.quantity("tau", "s", 0.0)
            sigma = s.quantity("sigma", unit, 0.0)
            if tau <= 0:
                raise s.error("tau", "expected a positive time constant")
            F[i, i] = -1.0 / tau
            Q[i, i] = 2.0 * sigma**2 / tau
    space = StateSpace(states, options.get("prefix", ""))
    for row_name, cols in (options.get("F") or {}).items():
        try:
            i = space.index(row_name)
            for col_name, coef in cols.items():
                F[i, space.index(col_name)] += float(coef)
        except KeyError as exc:
            raise ScenarioError(f"F: {exc.args[0]}") from None
    return LinearTimeInvariant(space, F, Q, P0)


@register_measurement("state")
def build_state_measurement(dynamics, trajectory, options: Mapping, schedule: Schedule, name: str) -> LinearMeasurement:
    """z = H x + v with rows {state: coefficient}; R as variance(s) with units."""
    options = options_table(options, "state", {"rows", "states", "R", "threshold", "unit"})
    rows = options.get("rows")
    if rows is None and "states" in options:
        st = options["states"]
        rows = [{st: 1.0}] if isinstance(st, str) else [{s: 1.0} for s in st]
    if not rows:
        raise ScenarioError("expected 'states' (names) or 'rows' (tables of state = coefficient)")
    if isinstance(rows, Mapping):
        rows = [rows]
    R = options.get("R")
    if R is None:
        raise ScenarioError("missing key 'R' (measurement noise variance)")
    unit = options.get("unit")
    Rlist = R if isinstance(R, list) else [R] * len(rows)
    if len(Rlist) != len(rows):
        raise ScenarioError(f"'R' has {len(Rlist)} values for {len(rows)} rows")
    rv = []
    for j, r in enumerate(Rlist):
        v = options.convert("R", r, None)
        if v <= 0:
            raise options.error("R", f"element {j}: expected a positive variance, got {r!r}")
        rv.append(v)
    try:
        meas = LinearMeasurement.of_states(
            name, dynamics.states, rows, np.diag(rv), schedule,
            threshold=options.get("threshold"), unit=unit or "",
        )
    except KeyError as exc:
        raise ScenarioError(f"rows: {exc.args[0]}") from None
    return meas


class ReducedFilter(Dynamics):
    """The dynamics of ``parent`` restricted to the states ``keep`` and retuned.

    F_f = F[keep, keep], Qc_f = scale * Qc[keep, keep] + added, P0_f from overrides.
    """

    def __init__(
        self,
        parent: Dynamics,
        keep: Sequence[int],
        q_scale: np.ndarray | None = None,
        q_add: np.ndarray | None = None,
        p0_override: Mapping[int, float] | None = None,
    ) -> None:
        self.parent = parent
        self.keep = np.asarray(keep, dtype=int)
        ps = parent.states
        self.states = StateSpace(
            [State(ps.names[i], ps.units[i], ps.groups[i], ps.descriptions[i]) for i in self.keep]
        )
        n = len(self.keep)
        self.q_scale = np.ones(n) if q_scale is None else np.asarray(q_scale, float)
        self.q_add = np.zeros(n) if q_add is None else np.asarray(q_add, float)
        self.p0_override = dict(p0_override or {})
        self.time_invariant = parent.time_invariant
        self.pure_entries = bool(getattr(parent, "pure_entries", False))  # entries_at reads fixed arrays only
        self._ix = np.ix_(self.keep, self.keep)
        sq = np.sqrt(self.q_scale)
        self._qmul = np.outer(sq, sq)
        self._flat = (self.keep[:, None] * len(ps) + self.keep[None, :]).ravel()
        self._q_cache: tuple | None = None

    def matrices(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        F, Q = self.parent.matrices(t)
        n = len(self.keep)
        Ff = F.reshape(-1).take(self._flat).reshape(n, n)
        hit = self._q_cache
        if hit is not None and hit[0] is Q:  # a read-only Qc is the same while it is the same object
            return Ff, hit[1]
        Qf = Q.reshape(-1).take(self._flat).reshape(n, n) * self._qmul + np.diag(self.q_add)
        if not Q.flags.writeable:
            Qf.setflags(write=False)
            self._q_cache = (Q, Qf)
        return Ff, Qf

    def transition_restriction(self):
        """(parent, keep, rates, q) when F and Qc are the parent's on the kept states exactly (no
        retuning; the engine then takes the transitions from the parent's,
        :mod:`navsofe.estimation.shared_transitions`), else None."""
        if np.all(self.q_scale == 1.0) and not np.any(self.q_add):
            return self.parent, self.keep, np.zeros(0), np.zeros(0)
        return None

    def entries_at(self, times: np.ndarray) -> MatrixEntries:
        """The parent's entries on the kept states, Qc scaled and with the added Q (the values
        of :meth:`matrices`, vectorised)."""
        e = self.parent.entries_at(times)
        pos = np.full(len(self.parent.states), -1)
        pos[self.keep] = np.arange(len(self.keep))
        fs = (pos[e.f_rows] >= 0) & (pos[e.f_cols] >= 0)
        qs = (pos[e.q_rows] >= 0) & (pos[e.q_cols] >= 0)
        qr, qc = pos[e.q_rows[qs]], pos[e.q_cols[qs]]
        qv = np.asarray(e.q_values, dtype=float)[:, qs] * self._qmul[qr, qc]
        extra = []
        for i in np.flatnonzero(self.q_add):
            hit = np.flatnonzero((qr == i) & (qc == i))
            if hit.size:
                qv[:, hit[0]] += self.q_add[i]
            else:
                extra.append(i)
        if extra:
            ex = np.asarray(extra, dtype=int)
            qr, qc = np.concatenate([qr, ex]), np.concatenate([qc, ex])
            qv = np.concatenate([qv, np.broadcast_to(self.q_add[ex], (qv.shape[0], len(ex)))], axis=1)
        return MatrixEntries(e.times, pos[e.f_rows[fs]], pos[e.f_cols[fs]], np.asarray(e.f_values)[:, fs], qr, qc, qv)

    def trajectory_sensitivity(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The parent's dF/de_k restricted to the kept states (the errors of states the filter
        does not carry do not move its trajectory)."""
        sens = self.parent.trajectory_sensitivity(t)
        if sens is None:
            return None
        idx, G = sens
        pos = {int(j): i for i, j in enumerate(self.keep)}
        sel = [m for m, j in enumerate(np.asarray(idx).tolist()) if j in pos]
        if not sel:
            return None
        return np.array([pos[int(idx[m])] for m in sel]), np.asarray(G)[sel][:, self.keep][:, :, self.keep]

    @property
    def unmasked_sensitivity(self) -> tuple[int, ...]:
        """The parent's directions used whole by the EKF relinearisation, among the kept states."""
        pos = {int(j): i for i, j in enumerate(self.keep)}
        return tuple(pos[int(i)] for i in getattr(self.parent, "unmasked_sensitivity", ()) if int(i) in pos)

    def initial_covariance(self) -> np.ndarray:
        P = np.array(self.parent.initial_covariance()[self._ix])
        for i, var in self.p0_override.items():
            P[i, :] = 0.0
            P[:, i] = 0.0
            P[i, i] = var
        return P

    def initial_mean(self) -> np.ndarray:
        return self.parent.initial_mean()[self.keep]

    def reset(self, t: float):
        pos = {int(k): j for j, k in enumerate(self.keep)}
        out = []
        for idx, cov in self.parent.reset(t):
            sel = [j for j, i in enumerate(idx) if int(i) in pos]
            if sel:
                out.append(([pos[int(idx[j])] for j in sel], np.asarray(cov)[np.ix_(sel, sel)]))
        return out

    def reset_times(self) -> list[float]:
        return self.parent.reset_times()

    def derived_outputs(self, t: float):
        out = []
        for name, unit, row in self.parent.derived_outputs(t):
            out.append((name, unit, np.asarray(row)[self.keep]))
        return out

    def coupled_states(self):
        f = getattr(self.parent, "coupled_states", None)
        if f is None:
            return []
        pos = {int(k): j for j, k in enumerate(self.keep)}
        return [pos[i] for i in (f() if callable(f) else f) if i in pos]


class ReducedMeasurement(Measurement):
    """A truth measurement seen by a reduced filter: h_f(x_f) = h(embed(x_f)), retuned R."""

    def __init__(self, parent: Measurement, keep: Sequence[int], n_truth: int,
                 R: np.ndarray | None = None, threshold: float | None = None) -> None:
        self.parent = parent
        self.name = parent.name
        self.schedule = parent.schedule
        self.unit = parent.unit
        self.keep = np.asarray(keep, dtype=int)
        self.n_truth = n_truth
        self._R = None if R is None else np.atleast_2d(np.asarray(R, float))
        self.threshold = parent.threshold if threshold is None else threshold

    @property
    def linear(self) -> bool:
        return self.parent.linear

    @property
    def constant(self) -> bool:
        """The parent's: H restricted to the kept states and R (its own or a fixed retuned one)."""
        return self.parent.constant

    def _embed(self, x):
        x = np.asarray(x, dtype=float)
        full = np.zeros(x.shape[:-1] + (self.n_truth,))
        full[..., self.keep] = x
        return full

    def components(self, t: float) -> list[str]:
        return self.parent.components(t)

    @property
    def quantized(self) -> bool:
        return self.parent.quantized

    def quantize(self, values, t: float, j: int):
        return self.parent.quantize(values, t, j)

    def h(self, x, t):
        return self.parent.h(self._embed(x), t)

    def jacobian(self, x, t):
        H = self.parent.jacobian(None if x is None else self._embed(x), t)
        return H[..., self.keep]

    def noise(self, t: float) -> np.ndarray:
        R = self.parent.noise(t)
        if self._R is None:
            return R
        if self._R.shape == (1, 1):
            return self._R[0, 0] * np.eye(np.atleast_2d(R).shape[0])
        return self._R
