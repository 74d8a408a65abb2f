"""The evaluation problem the engine solves: a truth system, a filter design, a time line.

The filter's states are mapped onto the truth's by a matrix T (n_f x n_t): the filter
estimates T x_truth. Its estimation error is e = T x - x_hat (seed §2.6 sign: the error
states are "true minus indicated"; the estimation error is "true minus estimated").
"""

from __future__ import annotations

import contextlib
import gc
import math
from dataclasses import dataclass, field

import numpy as np

from navsofe.estimation.discretize import Discretizer, Structure, Transition
from navsofe.estimation.system import Measurement, StateMap, System

#: How a covariance analysis carries the filter covariance (:attr:`FilterDesign.path`).
FILTER_PATHS = ("auto", "ud-carried", "covariance-form", "event-loop")
#: How time-varying models are discretised (:attr:`Problem.discretization`).
DISCRETIZATIONS = ("series", "expm")
#: The rule in time of a time-varying model's step (:attr:`Problem.time_rule`).
TIME_RULES = ("magnus4", "midpoint", "magnus6", "magnus6x3", "adaptive")


@dataclass
class FilterDesign:
    """The Kalman filter under evaluation.

    Parameters
    ----------
    system : System
        The filter's own dynamics and measurement models (the same measurement names as the
        truth's).
    mapping : ndarray, shape (n_f, n_t), or StateMap
        T: the filter estimates T x_truth; or a :class:`~navsofe.estimation.system.StateMap`,
        a time-varying M(t) (filter states that are combinations of truth states: the filter
        estimates M(t) x_truth; docs/engine.md).
    matched : bool
        The filter *is* the truth model (full order, same F, Q, R, H), so its computed
        covariance is the true one.
    update : {"ud", "joseph"}
        Scalar measurement update: Bierman's on U-D factors (seed §2.6, eqs 2.34–2.42, the
        seed's choice) or the Joseph form of the covariance update.
    dtype : type
        ``np.float64`` or ``np.float32`` (a single-precision filter; the truth stays float64).
    linearization : {"estimate", "nominal"}
        Monte Carlo: an extended Kalman filter (covariance and H per run, about each run's
        estimate) or one gain sequence about the nominal, as MSOFE's covariance mode
        analyses it.
    path : {"auto", "ud-carried", "covariance-form", "event-loop"}
        Covariance mode: how the filter covariance is carried (docs/engine.md, "Covariance
        paths"). ``"ud-carried"``: U-D factors carried through the whole run on the compiled
        epoch loop (``update="ud"``; hands over to the covariance form if the factors leave
        the floating-point range); ``"covariance-form"``: P in block form on the compiled
        loop with the conventional update P+ = P - K H P (seed eq 2.33; ``update="joseph"``);
        ``"event-loop"``: the NumPy loop that propagates P and, with ``update="ud"``,
        factors it at each update epoch and re-forms it after (MSOFE's procedure).
        ``"auto"``: the compiled path of ``update`` for a matched filter when numba is
        available and no truth covariance is kept, else the event loop. Monte Carlo filters
        always run the event loop (``"auto"`` or ``"event-loop"``).
    second_order : {"auto", "on", "off"}
        Monte Carlo EKF: add the Gaussian second-order filter's covariance of the error's
        second-order remainder (:mod:`navsofe.estimation.second_order`); ``"auto"``: against
        the nonlinear truth only. The linearised filter never.
    """

    system: System
    mapping: np.ndarray | StateMap
    matched: bool = False
    update: str = "ud"
    dtype: type = np.float64
    linearization: str = "estimate"
    path: str = "auto"
    second_order: str = "auto"


@dataclass
class InitialCondition:
    """Joint initial statistics, for restarts: truth mean/covariance, error cross terms.

    Parameters
    ----------
    p_tt : ndarray, shape (n_t, n_t)
        Truth covariance (truth states' units squared), model order.
    p_te : ndarray, shape (n_t, n_f)
        Cross covariance of the truth x and the estimation error e = T x - x_hat.
    p_ee : ndarray, shape (n_f, n_f)
        True covariance of the estimation error.
    p_filter : ndarray, shape (n_f, n_f)
        The filter's own covariance.
    x_mean : ndarray, shape (n_t,), optional
        Truth mean (zero for error states, seed eq 2.26).
    """

    p_tt: np.ndarray
    p_te: np.ndarray
    p_ee: np.ndarray
    p_filter: np.ndarray
    x_mean: np.ndarray | None = None


@dataclass
class Problem:
    """The evaluation problem: a truth system, a filter design and a time line.

    Parameters
    ----------
    truth : System
        The truth model (seed §2.6: the "real world" error model).
    filter : FilterDesign
        The filter under evaluation.
    t0, t_end : float
        Start and end [s].
    dt : float
        Longest propagation step of a time-varying model [s] (models are evaluated at the
        step's midpoint).
    output_interval : float
        Output spacing [s] (the end time is always an output).
    measurement_names : list of str, optional
        The measurements processed, in this order (default: all of the filter's).
    initial : InitialCondition, optional
        Joint initial statistics (a restart); default: P0 of the models.
    name : str
        Label for messages.
    keep_truth : bool
        Also propagate the truth covariance (restart files need it).
    merge_steps : bool
        For time-invariant models propagate straight from event to event (exact).
    stages : list of (name, start, end)
        Labels of consecutive phases, recorded with the results.
    faults : list of Fault
        Faults injected in the truth (:mod:`navsofe.estimation.faults`).
    """

    truth: System
    filter: FilterDesign
    t0: float
    t_end: float
    dt: float
    output_interval: float
    measurement_names: list[str] | None = None
    initial: InitialCondition | None = None
    name: str = "scenario"
    keep_truth: bool = False  # also propagate the truth covariance (for restart files)
    #: For time-invariant truth and filter models, propagate straight from event to event
    #: (exact: Phi(a + b) = Phi(a) Phi(b)); ``dt`` then only bounds steps of time-varying models.
    merge_steps: bool = True
    stages: list[tuple[str, float, float]] = field(default_factory=list)
    #: How a time-varying model's steps are discretised (docs/engine.md, "Time-varying
    #: models"): ``"series"``, a window of steps per compiled call (balanced Taylor series with
    #: doubling); ``"expm"``, the Van Loan exponential step by step (the reference).
    discretization: str = "series"
    #: How a time-varying model is sampled over a step (docs/engine.md, "Time-varying
    #: models"): ``"midpoint"``, F and Qc at the step's midpoint (global error h^2);
    #: ``"magnus4"`` / ``"magnus6"``, the fourth- / sixth-order Magnus step from two / three
    #: Gauss points (h^4 / h^6; :func:`~navsofe.estimation.batch_discretize.magnus_blocks`);
    #: ``"magnus6x3"``, each step as three sixth-order Magnus sub-steps (3^6 = 729 times less
    #: error, three times the work; :mod:`~navsofe.estimation.compose`); ``"adaptive"``, the
    #: midpoint rule on the steps where F is still and ``"magnus6x3"`` where it moves, its Qd
    #: made positive semi-definite (:mod:`~navsofe.estimation.adaptive_rule`).
    time_rule: str = "midpoint"
    #: Faults injected in the truth (:mod:`navsofe.estimation.faults`); the truth's measurements
    #: already carry theirs, the state jumps are applied by the Monte Carlo propagation.
    faults: list = field(default_factory=list)
    #: The truth's error dynamics in Monte Carlo (:mod:`navsofe.estimation.nonlinear_truth`):
    #: ``"linear"``, x+ = Phi(true trajectory) x + w; ``"nonlinear"``, each run on its own
    #: trajectory (true + x), x+ = Phi(x/2) x + w, w ~ N(0, Qd(x)).
    truth_dynamics: str = "linear"

    def active_measurements(self) -> list[tuple[Measurement, Measurement]]:
        """(truth, filter) measurement pairs in processing order."""
        names = self.measurement_names
        if names is None:
            names = [m.name for m in self.filter.system.measurements]
        pairs = []
        for n in names:
            pairs.append((self.truth.measurement(n), self.filter.system.measurement(n)))
        return pairs

    def output_times(self) -> np.ndarray:
        """Output times [s]: t0, t0 + output_interval, ..., and t_end."""
        k = int(np.floor((self.t_end - self.t0) / self.output_interval + 1e-9))
        t = self.t0 + self.output_interval * np.arange(k + 1)
        if t[-1] < self.t_end - 1e-9:
            t = np.append(t, self.t_end)
        return np.round(t, 9)


@dataclass
class Event:
    """Everything that happens at one time [s]: resets, scalar updates (measurement index
    and the components available), an output record (its index)."""

    time: float
    updates: list[tuple[int, list[str]]] = field(default_factory=list)  # (measurement idx, components)
    output: int | None = None
    reset: bool = False


@dataclass
class ScalarEvent:
    """One scalar measurement in the study's fixed order: time [s], type and component."""

    time: float
    mtype: str
    component: str


class Prepared:
    """Internal orders, discretisers and the event time line of a problem.

    Parameters
    ----------
    problem : Problem
        The problem to prepare (its models are evaluated at ``t0`` to find the coupled and
        diagonal states, :class:`~navsofe.estimation.discretize.Structure`).

    Attributes
    ----------
    nt, nf : int
        Truth and filter state counts.
    st, sf : Structure
        Truth and filter partitions (internal order: coupled states first).
    T : ndarray, shape (nf, nt)
        The filter mapping in internal orders.
    events : list of Event
        The time line; ``scalars`` lists its scalar updates in processing order.
    """

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        tdyn = problem.truth.dynamics
        fdyn = problem.filter.system.dynamics
        self.nt = len(tdyn.states)
        self.nf = len(fdyn.states)
        t0 = problem.t0
        Ft, Qt = tdyn.matrices(t0)
        Ff, Qf = fdyn.matrices(t0)
        self.st = Structure.detect(Ft, Qt, _force(tdyn))
        self.sf = Structure.detect(Ff, Qf, _force(fdyn))
        self.disc_t = Discretizer(self.st, tdyn.time_invariant)
        self.disc_f = Discretizer(self.sf, fdyn.time_invariant)
        mapping = problem.filter.mapping
        #: the time-varying map M(t) (None: the constant T)
        self.state_map = mapping if isinstance(mapping, StateMap) else None
        self._map_cache: dict[tuple[float, bool], np.ndarray] = {}
        T = np.asarray(mapping.matrix(t0) if self.state_map is not None else mapping, dtype=float)
        if T.shape != (self.nf, self.nt):
            raise ValueError(f"filter mapping must be {self.nf}x{self.nt}, got {T.shape}")
        self.T = T[np.ix_(self.sf.order, self.st.order)]  # internal orders (at t0 for a StateMap)
        self.matched = problem.filter.matched
        self.pairs = problem.active_measurements()
        self.output_times = problem.output_times()
        with gc_paused():  # tens of thousands of small lasting objects (the events)
            self.events = self._timeline()
        self._rows_cache: dict[int, tuple] = {}
        self.step_limit = problem.dt
        if problem.merge_steps and tdyn.time_invariant and fdyn.time_invariant:
            self.step_limit = float("inf")
        if problem.discretization not in DISCRETIZATIONS:
            raise ValueError(f"discretization must be one of {DISCRETIZATIONS}, got {problem.discretization!r}")
        if problem.time_rule not in TIME_RULES:
            raise ValueError(f"time_rule must be one of {TIME_RULES}, got {problem.time_rule!r}")
        self._planned_t = self._planned_f = None
        from navsofe.estimation.shared_transitions import RestrictedTransitions

        #: the filter's transitions cut from the truth's (a reduced filter without retuning)
        self.shared = RestrictedTransitions.build(problem, self.st, self.sf)
        planned = problem.discretization == "series" or problem.time_rule != "midpoint"
        #: the planned discretisers are made at the first :meth:`transitions` (a chain's compiled
        #: path discretises along its own plan and never asks)
        self._plan_pending = planned and not (tdyn.time_invariant and fdyn.time_invariant)

    def _plan_time_varying(self, tdyn, fdyn) -> None:
        """Discretise the time-varying models a window of planned steps at a time (compiled;
        without numba, the midpoint rule stays on the step-by-step Van Loan reference and the
        Magnus rule runs the reference per step)."""
        from navsofe._numba import HAVE_NUMBA
        from navsofe.estimation.batch_discretize import PlannedDiscretizer

        rule, method = self.problem.time_rule, self.problem.discretization
        if not HAVE_NUMBA and rule == "midpoint":
            return
        plan = self.step_plan()
        if not tdyn.time_invariant:
            self._planned_t = PlannedDiscretizer(tdyn, self.st, self.disc_t, plan, rule=rule, method=method)
        if not fdyn.time_invariant and not self.matched and self.shared is None:
            self._planned_f = PlannedDiscretizer(fdyn, self.sf, self.disc_f, plan, rule=rule, method=method)

    def step_plan(self) -> list[tuple[float, float]]:
        """(start, length) [s] of every propagation step of the time line, in order."""
        plan: list[tuple[float, float]] = []
        t = self.problem.t0
        for ev in self.events:
            plan.extend(substeps(t, ev.time, self.step_limit))
            t = ev.time
        return plan

    # ----- time line -----------------------------------------------------------------
    def _timeline(self) -> list[Event]:
        p = self.problem
        table: dict[float, Event] = {}

        def ev(t: float) -> Event:
            t = round(t, 9)
            e = table.get(t)
            if e is None:
                e = table[t] = Event(t)
            return e

        for k, t in enumerate(self.output_times.tolist()):
            ev(t).output = k
        for i, (mt, _mf) in enumerate(self.pairs):
            times = [t for t in mt.schedule.times_in(p.t0, p.t_end).tolist()
                     if not (t <= p.t0 + 1e-9 and t < p.t_end)]  # no update at the initial instant
            many = getattr(mt, "components_at", None)  # all epochs at once (the GPS channels)
            for t, comps in zip(times, many(times) if many is not None else map(mt.components, times), strict=True):
                if comps:
                    ev(t).updates.append((i, comps))
        resets = set(p.truth.dynamics.reset_times()) | set(p.filter.system.dynamics.reset_times())
        for t in resets:
            if p.t0 < t <= p.t_end:
                ev(t).reset = True
        return [table[t] for t in sorted(table)]

    @property
    def scalars(self) -> list[ScalarEvent]:
        """Every scalar update of the time line, in order (formed on first use)."""
        got = self.__dict__.get("_scalars")
        if got is None:
            got = self._scalars = [ScalarEvent(e.time, self.pairs[i][0].name, c)
                                   for e in self.events for i, comps in e.updates for c in comps]
        return got

    # ----- model evaluation in internal order ----------------------------------------
    def transitions(self, t: float, h: float) -> tuple[Transition, Transition]:
        """Truth and filter transitions over [t, t+h], models evaluated at the midpoint."""
        tm = t + 0.5 * h
        if self._plan_pending:
            self._plan_pending = False
            self._plan_time_varying(self.problem.truth.dynamics, self.problem.filter.system.dynamics)
        if self._planned_t is not None:
            tr_t = self._planned_t(t, h)
        else:
            Ft, Qt = self.problem.truth.dynamics.matrices(tm)
            tr_t = self.disc_t(Ft, Qt, h)
        if self.matched:
            return tr_t, tr_t
        if self.shared is not None:
            tr_f = self.shared(tr_t, h)
            if tr_f is not None:
                return tr_t, tr_f
        if self._planned_f is not None:
            return tr_t, self._planned_f(t, h)
        Ff, Qf = self.problem.filter.system.dynamics.matrices(tm)
        return tr_t, self.disc_f(Ff, Qf, h)

    def mapping_at(self, t: float, before: bool = False) -> np.ndarray:
        """The filter-to-truth map at t [s] in internal orders: the constant T, or M(t) of a
        :class:`~navsofe.estimation.system.StateMap` (``before``: its limit from the left, the
        map before a jump at t)."""
        if self.state_map is None:
            return self.T
        if before and not self.map_may_jump(t):
            before = False  # the map is continuous there: its left limit is its value
        key = (round(float(t), 9), bool(before))
        hit = self._map_cache.get(key)
        if hit is None:
            m = self.state_map.matrix_before(t) if before else self.state_map.matrix(t)
            flat = self.__dict__.get("_map_flat")
            if flat is None:
                flat = self._map_flat = (self.sf.order[:, None] * self.nt + self.st.order[None, :]).ravel()
            hit = np.asarray(m, dtype=float).reshape(-1).take(flat).reshape(self.nf, self.nt)
            if len(self._map_cache) > 64:
                self._map_cache.clear()
            self._map_cache[key] = hit
        return hit

    def map_may_jump(self, t: float) -> bool:
        """Whether the StateMap may jump at t [s]: at one of its ``jump_times()`` when it
        declares them (a combination filter: its reset times), else anywhere."""
        jumps = self.__dict__.get("_jumps")
        if jumps is None:
            declare = getattr(self.state_map, "jump_times", None)
            jumps = self._jumps = (None if not callable(declare)
                                   else {round(float(x), 9) for x in declare()})
        return jumps is None or round(float(t), 9) in jumps

    def truth_initial(self) -> tuple[np.ndarray, np.ndarray]:
        """Truth initial mean (n_t,) and covariance P0 (n_t, n_t), internal order."""
        d = self.problem.truth.dynamics
        P0 = d.initial_covariance()
        return d.initial_mean()[self.st.order], self.st.permute(P0)

    def filter_initial(self) -> np.ndarray:
        """The filter's P0 (n_f, n_f), internal order."""
        return self.sf.permute(self.problem.filter.system.dynamics.initial_covariance())

    def measurement_rows(self, i: int, t: float, x_t=None, x_f=None):
        """Internal-order H rows of truth and filter, and R of each, for pair i at t.

        ``x_t``/``x_f``: model-ordered linearisation points (None: nominal).
        Returns (Ht (m, nt) or (B, m, nt), Rt (m, m), Hf, Rf).
        """
        mt, mf = self.pairs[i]
        constant = x_t is None and x_f is None and _constant(mt) and _constant(mf)
        if constant and i in self._rows_cache:
            return self._rows_cache[i]
        Ht = mt.jacobian(x_t, t)[..., self.st.order]
        Hf = mf.jacobian(x_f, t)[..., self.sf.order]
        out = (Ht, np.atleast_2d(mt.noise(t)), Hf, np.atleast_2d(mf.noise(t)))
        if constant:
            self._rows_cache[i] = out
        return out

    def derived_rows(self, t: float, which: str = "filter") -> list[tuple[str, str, np.ndarray]]:
        """(name, unit, row) of the derived outputs at t [s], rows in internal order."""
        dyn = self.problem.filter.system.dynamics if which == "filter" else self.problem.truth.dynamics
        order = self.sf.order if which == "filter" else self.st.order
        return [(n, u, np.asarray(r)[order]) for n, u, r in dyn.derived_outputs(t)]

    def result_labels(self) -> dict:
        """The labels every result carries: filter state names/units/groups, the scalar updates."""
        fs = self.problem.filter.system.states
        return {
            "state_names": list(fs.names),
            "state_units": list(fs.units),
            "state_groups": list(fs.groups),
            "scalar_times": np.array([s.time for s in self.scalars]),
            "scalar_types": [s.mtype for s in self.scalars],
            "scalar_components": [s.component for s in self.scalars],
        }

    def resets(self, t: float):
        """Reset maps for truth and filter at time t, in internal order."""
        rt = [(self.st.inverse[np.asarray(idx)], cov) for idx, cov in self.problem.truth.dynamics.reset(t)]
        rf = [(self.sf.inverse[np.asarray(idx)], cov) for idx, cov in self.problem.filter.system.dynamics.reset(t)]
        return rt, rf


def _constant(m: Measurement) -> bool:
    """A measurement whose nominal H and R never change (:attr:`Measurement.constant`;
    duck-typed measurements without it are taken as varying)."""
    return bool(getattr(m, "constant", False))


def substeps(t: float, t_next: float, dt: float) -> list[tuple[float, float]]:
    """Split [t, t_next] into equal steps no longer than dt.

    Parameters
    ----------
    t, t_next : float
        The interval [s].
    dt : float
        Longest step [s] (``inf``: one step).

    Returns
    -------
    list of (float, float)
        (start, length) of each step [s]; empty for an empty interval.
    """
    span = t_next - t
    if span <= 1e-12:
        return []
    n = 1 if not math.isfinite(dt) else max(1, math.ceil(span / dt - 1e-9))  # math: the same, without NumPy scalars
    h = span / n
    return [(t + k * h, h) for k in range(n)]


def _force(dyn) -> np.ndarray | None:
    """States a model declares coupled even if F(t0) shows no coupling yet."""
    f = getattr(dyn, "coupled_states", None)
    if f is None:
        return None
    mask = np.zeros(len(dyn.states), dtype=bool)
    mask[list(f() if callable(f) else f)] = True
    return mask


@contextlib.contextmanager
def gc_paused():
    """Context without the cyclic garbage collector: for building many small objects that all
    last (a time line's events, a row table's index), where its full passes over the heap,
    triggered by the allocations alone, find nothing to free (about 0.1 s of a fighter
    cascade's set-up). Restores the collector's previous state."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def blas_single_thread():
    """Context limiting BLAS to one thread: faster for the small matrices of these models
    (thread start-up costs more than a 115 x 115 product), and it keeps worker processes
    from oversubscribing the cores."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")
