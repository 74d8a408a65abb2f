"""The system the engine runs: named state spaces, linear(ised) dynamics, measurement models.

This is the protocol between the estimation engine and the models: the engine sees only these
interfaces and knows nothing of INS or GPS; models (:mod:`navsofe.models`) implement them.

Dynamics (seed eq 2.21):  dx/dt = F(t) x + G(t) w,  E[w w^T] = Q(t) delta(tau).
Models return F(t) and the spectral density Qc(t) = G(t) Q(t) G(t)^T of the noise
entering the states.

Measurements (seed eq 2.28): z(t_i) = h(x(t_i), t_i) + v,  E[v v^T] = R(t_i), with
H = dh/dx (seed eq 2.48). Error-state models usually have h(x) = H x.
"""

from __future__ import annotations

import fnmatch
from abc import ABC, abstractmethod
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class State:
    """One state variable.

    Parameters
    ----------
    name : str
        Local name (a :class:`StateSpace` prefixes it).
    unit : str
        The state's unit (SI or the model's stated unit, e.g. "ft", "rad").
    group : str
        Group label for selection and plots.
    description : str
        What the state is (e.g. the seed's symbol and meaning).
    """

    name: str
    unit: str
    group: str = ""
    description: str = ""


class StateSpace:
    """An ordered set of named states; names are addressed with their full dotted name.

    Parameters
    ----------
    states : sequence of State
        The states, in order.
    prefix : str
        Prefix of every name and group (``prefix.name``).

    Examples
    --------
    >>> s = StateSpace([State("x", "m", "position")], prefix="veh")
    >>> s.names
    ['veh.x']
    """

    def __init__(self, states: Sequence[State], prefix: str = "") -> None:
        self._states = list(states)
        self.prefix = prefix
        self.names = [f"{prefix}.{s.name}" if prefix else s.name for s in self._states]
        if len(set(self.names)) != len(self.names):
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise ValueError(f"duplicate state names: {dup}")
        self._index = {n: i for i, n in enumerate(self.names)}
        self.units = [s.unit for s in self._states]
        self.groups = [
            f"{prefix}.{s.group}" if prefix and s.group else (s.group or prefix) for s in self._states
        ]
        self.descriptions = [s.description for s in self._states]

    def __len__(self) -> int:
        return len(self._states)

    def __iter__(self):
        return iter(self.names)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __repr__(self) -> str:
        return f"StateSpace({len(self)} states: {', '.join(self.names[:6])}{', ...' if len(self) > 6 else ''})"

    @property
    def states(self) -> list[State]:
        """The :class:`State` objects, in order (local names)."""
        return list(self._states)

    def index(self, name: str) -> int:
        """Position of the state called ``name`` (full dotted name)."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no state named {name!r}; states are {', '.join(self.names)}") from None

    def select(self, patterns: str | Iterable[str]) -> list[int]:
        """Indices of states whose full name or group matches any shell-style pattern."""
        if isinstance(patterns, str):
            patterns = [patterns]
        out: list[int] = []
        for pat in patterns:
            hits = [
                i
                for i, (n, g) in enumerate(zip(self.names, self.groups, strict=True))
                if fnmatch.fnmatchcase(n, pat) or fnmatch.fnmatchcase(g, pat)
            ]
            if not hits:
                raise KeyError(f"no state matches {pat!r}")
            out.extend(i for i in hits if i not in out)
        return out

    @staticmethod
    def concat(spaces: Sequence[StateSpace]) -> StateSpace:
        """One state space made of ``spaces`` in order (full names must be unique)."""
        states = []
        for sp in spaces:
            for st, name, group in zip(sp._states, sp.names, sp.groups, strict=True):
                states.append(State(name, st.unit, group, st.description))
        return StateSpace(states)


@dataclass(frozen=True)
class MatrixEntries:
    """F(t) and Qc(t) at k times, as their entries on fixed sparsity patterns.

    ``F(times[i])[f_rows, f_cols] = f_values[i]`` and every other entry of F is zero (likewise
    Qc with ``q_*``). A pattern may hold entries that are zero at some times.

    Parameters
    ----------
    times : ndarray, shape (k,)
        The times [s].
    f_rows, f_cols : ndarray of int, shape (m,)
        Positions of the entries of F.
    f_values : ndarray, shape (k, m)
        Their values [1/s].
    q_rows, q_cols : ndarray of int, shape (p,)
        Positions of the entries of Qc.
    q_values : ndarray, shape (k, p)
        Their values (states' units squared per second).
    """

    times: np.ndarray
    f_rows: np.ndarray
    f_cols: np.ndarray
    f_values: np.ndarray
    q_rows: np.ndarray
    q_cols: np.ndarray
    q_values: np.ndarray

    @staticmethod
    def from_dense(times: np.ndarray, F: Sequence[np.ndarray], Qc: Sequence[np.ndarray]) -> MatrixEntries:
        """The entries of dense F, Qc (each k matrices (n, n)) on their union of nonzeros."""
        F = np.asarray(F, dtype=float)
        Qc = np.asarray(Qc, dtype=float)
        fr, fc = np.nonzero(np.any(F != 0, axis=0))
        qr, qc = np.nonzero(np.any(Qc != 0, axis=0))
        return MatrixEntries(np.asarray(times, dtype=float), fr, fc, F[:, fr, fc], qr, qc, Qc[:, qr, qc])

    def dense(self, i: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(F, Qc) (n, n) at ``times[i]``."""
        F = np.zeros((n, n))
        Q = np.zeros((n, n))
        F[self.f_rows, self.f_cols] = self.f_values[i]
        Q[self.q_rows, self.q_cols] = self.q_values[i]
        return F, Q


class Dynamics(ABC):
    """Continuous-time linear(ised) dynamics of a state space: dx/dt = F(t) x + G(t) w.

    Subclasses set ``states`` (:class:`StateSpace`) and implement :meth:`matrices` (F [1/s]
    and Qc = G Q G^T in the states' units squared per second) and :meth:`initial_covariance`
    (P0). ``time_invariant = True`` lets the engine discretise once and reuse Phi and Qd. A
    model may declare states coupled before F shows it with a ``coupled_states()`` method, and
    give F and Qc at many times at once with :meth:`entries_at` (vectorised);
    ``pure_entries = True`` says that it touches no state (no cache of :meth:`matrices`), so
    that the engine may call it in a background thread.

    References
    ----------
    Seed eqs 2.21–2.27 (error-state dynamics, white noise of strength Q, initial P0).
    """

    states: StateSpace
    time_invariant: bool = False
    pure_entries: bool = False

    @abstractmethod
    def matrices(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(F(t), Qc(t)) with Qc = G Q G^T, both (n, n), in the states' units per second."""

    @abstractmethod
    def initial_covariance(self) -> np.ndarray:
        """P0 (n, n) in the states' units squared."""

    def entries_at(self, times: np.ndarray) -> MatrixEntries:
        """F and Qc at many times as :class:`MatrixEntries` (the engine discretises a
        time-varying model a stack of steps at a time). Default: :meth:`matrices` at each
        time; models with a vectorised form override it (it must give the same values)."""
        times = np.asarray(times, dtype=float)
        mats = [self.matrices(float(t)) for t in times]
        return MatrixEntries.from_dense(times, [m[0] for m in mats], [m[1] for m in mats])

    def initial_mean(self) -> np.ndarray:
        """Mean of the initial state (zero for error states, seed eq 2.26)."""
        return np.zeros(len(self.states))

    def reset(self, t: float) -> list[tuple[list[int], np.ndarray]]:
        """States to re-initialise at time t: a list of (indices, covariance block).

        Used, for example, when a receiver channel changes satellite. Default: none.
        """
        return []

    def reset_times(self) -> list[float]:
        """Times at which :meth:`reset` has something to do (default: none)."""
        return []

    def trajectory_sensitivity(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """How F depends on the trajectory it is evaluated on, for the extended Kalman filter.

        A model whose F is a function of the vehicle trajectory (an INS error model) returns
        ``(k, G)``: the indices k (m,) of the states whose errors move the trajectory and
        G (m, n, n) = dF/de_k at the reference trajectory, where the filter's own trajectory
        is the reference corrected by the estimation error e = x - x_hat (seed §2.6.1, §4.4.1,
        eqs 4.7-4.18). Default: None, F does not depend on the trajectory.
        """
        return None

    def matrices_along(self, t: float, errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(F (B, n, n), Qc) evaluated exactly on the filter trajectories given by the
        estimation errors ``errors`` (B, n) (see :meth:`trajectory_sensitivity`). Default: the
        trajectory-independent :meth:`matrices` for every run."""
        F, Qc = self.matrices(t)
        B = np.atleast_2d(errors).shape[0]
        return np.broadcast_to(F, (B,) + F.shape).copy(), Qc

    def error_sources(self) -> tuple[list[str], list[str]]:
        """Error-budget groups: for every state, the group of its initial error and the group
        of the process noise driving it (labels such as ``"ins.gyro_drift"``). Default: the
        states' groups for both. Models declare physical groups (LN-93 gyro drifts, GPS
        clock, ...); ``navsofe budget`` reports one contribution per group.
        """
        groups = list(self.states.groups)
        return groups, list(groups)

    def derived_outputs(self, t: float) -> list[tuple[str, str, np.ndarray]]:
        """Derived output variables as linear combinations of the states at time t.

        A list of ``(name, unit, row)`` with ``row`` of shape (n,): the output is row @ x,
        its sigma sqrt(row P row^T). Example: latitude error in feet from the INS tilts.
        """
        return []


@dataclass
class Schedule:
    """When a measurement type occurs: every ``period`` seconds from ``start`` to ``stop``.

    Parameters
    ----------
    period : float, optional
        Spacing [s].
    start, stop : float
        First and last possible time [s].
    times : sequence of float, optional
        Explicit times [s]; override the periodic rule.
    outages : sequence of (float, float)
        Removes the times in [a, b) [s].
    windows : sequence of (float, float), optional
        Keeps only the times inside one of the half-open (a, b] windows (stages: a time on a
        stage boundary belongs to the stage that ends there).
    """

    period: float | None = None
    start: float = 0.0
    stop: float = float("inf")
    times: Sequence[float] | None = None
    outages: Sequence[tuple[float, float]] = field(default_factory=list)
    windows: Sequence[tuple[float, float]] | None = None

    def times_in(self, t0: float, t1: float) -> np.ndarray:
        """Measurement times in the closed interval [t0, t1]."""
        if self.times is not None:
            t = np.asarray(self.times, dtype=float)
        else:
            if self.period is None or self.period <= 0:
                raise ValueError("a schedule needs a positive period or explicit times")
            lo = max(self.start, t0)
            k0 = np.ceil((lo - self.start) / self.period - 1e-9)
            hi = min(self.stop, t1)
            k1 = np.floor((hi - self.start) / self.period + 1e-9)
            t = self.start + self.period * np.arange(k0, k1 + 1)
        t = t[(t >= t0 - 1e-9) & (t <= t1 + 1e-9) & (t >= self.start - 1e-9) & (t <= self.stop + 1e-9)]
        if self.windows is not None:
            keep = np.zeros(t.shape, dtype=bool)
            for a, b in self.windows:
                keep |= (t > a + 1e-9) & (t <= b + 1e-9)
            t = t[keep]
        for a, b in self.outages:
            t = t[(t < a) | (t >= b)]
        return np.round(t, 9)


class Measurement(ABC):
    """A measurement type: predicted value h(x, t), Jacobian H, noise R, schedule.

    Subclasses set ``name``, ``schedule`` (:class:`Schedule`), ``unit`` and ``threshold``
    (the residual-monitoring k: reject |r| > k sqrt(H P H^T + R); None: off) and implement
    :meth:`components`, :meth:`h`, :meth:`jacobian` and :meth:`noise`. ``x`` may be a single
    state (n,) or a batch (runs, n); implementations must broadcast.

    References
    ----------
    Seed eqs 2.28–2.30 (z = H x + v, E[v v^T] = R) and eq 2.48 (H = dh/dx of a nonlinear h).
    """

    name: str
    schedule: Schedule
    threshold: float | None = None
    unit: str = ""

    @abstractmethod
    def components(self, t: float) -> list[str]:
        """Labels of the scalar components available at time t (may vary with time)."""

    @abstractmethod
    def h(self, x: np.ndarray, t: float) -> np.ndarray:
        """Predicted measurement, (..., m)."""

    @abstractmethod
    def jacobian(self, x: np.ndarray | None, t: float) -> np.ndarray:
        """H = dh/dx at x (None: the nominal, x = 0), shape (m, n) or (runs, m, n)."""

    @abstractmethod
    def noise(self, t: float) -> np.ndarray:
        """R (m, m)."""

    @property
    def linear(self) -> bool:
        """True when h(x) = H x with H independent of x."""
        return False

    @property
    def constant(self) -> bool:
        """True when the nominal H and R never change with time (the engine then caches them)."""
        return False

    @property
    def quantized(self) -> bool:
        """True when the computer stores this measurement and its prediction quantised
        (:meth:`quantize`); the Monte Carlo engine then forms each residual from the stored
        values. Default: exact."""
        return False

    def quantize(self, values: np.ndarray, t: float, j: int) -> np.ndarray:
        """Component j's values (runs,) as stored (default: unchanged)."""
        return values


@dataclass
class System:
    """A dynamics model and the measurement types it is observed by.

    Parameters
    ----------
    dynamics : Dynamics
        The state dynamics.
    measurements : list of Measurement
        The measurement types (names unique).
    """

    dynamics: Dynamics
    measurements: list[Measurement] = field(default_factory=list)

    @property
    def states(self) -> StateSpace:
        """The dynamics' state space."""
        return self.dynamics.states

    def measurement(self, name: str) -> Measurement:
        """The measurement type called ``name`` (KeyError if none)."""
        for m in self.measurements:
            if m.name == name:
                return m
        raise KeyError(f"no measurement named {name!r}")


class StateMap(ABC):
    """A time-varying map from truth to filter states: the filter estimates M(t) x_truth.

    The filter's estimation error is e(t) = M(t) x(t) − x̂(t) (docs/engine.md, "Filter states
    that are combinations of truth states"). M(t) is right-continuous: at a time where it jumps
    (a GPS channel changes satellite) :meth:`matrix` gives the value after the jump and
    :meth:`matrix_before` the limit from the left. A constant map is an ndarray
    (:attr:`FilterDesign.mapping <navsofe.estimation.problem.FilterDesign>`), not a StateMap.
    """

    @abstractmethod
    def matrix(self, t: float) -> np.ndarray:
        """M(t) (n_f, n_t), model orders, after any jump at t (filter states per truth unit)."""

    def matrix_before(self, t: float) -> np.ndarray:
        """lim M(s) for s ↑ t (n_f, n_t): the map before a jump at t (default :meth:`matrix`)."""
        return self.matrix(t)

    # A map may also declare ``jump_times() -> list of float``, the only times at which
    # :meth:`matrix_before` can differ from :meth:`matrix` (the engine then asks for the left
    # limit only there).
