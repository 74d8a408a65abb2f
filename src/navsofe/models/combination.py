"""Filters whose states are linear combinations of truth states (docs/engine.md, "Filter
states that are combinations of truth states").

A :class:`CombinationFilter` keeps some truth states as they are (a :class:`ReducedFilter` of
the truth, retuned) and adds states c_j = m_j(t) · x_truth, each modelled by the filter as a
random walk or a first-order Markov process of its own. The filter estimates M(t) x_truth, with
M(t) the kept states' unit rows stacked over the rows m_j(t) (:class:`CombinationMap`, the
engine's :class:`~navsofe.estimation.system.StateMap`). It sees the truth's measurements through
an embedding E(t) (n_t, n_f) with M E = I: h_f(x_f, t) = h(E(t) x_f, t), H_f = H E
(:class:`CombinationMeasurement`); a combination state's column of E is the minimum-norm
vector v_j = m_jᵀ/|m_j|² unless the model gives one. The GPS satellite-position state along
the line of sight (seed §6.1) is built in :mod:`navsofe.models.gps.los`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from navsofe.estimation.system import (
    Dynamics,
    MatrixEntries,
    Measurement,
    State,
    StateMap,
    StateSpace,
)
from navsofe.models.generic import ReducedFilter

__all__ = ["CombinationState", "CombinationFilter", "CombinationMap", "CombinationMeasurement"]

#: row(t, before) -> m_j(t) (n_t,): a combination state's coefficients on the truth states
RowFunction = Callable[[float, bool], np.ndarray]


@dataclass
class CombinationState:
    """One filter state c = m(t) · x_truth and the filter's model of it.

    Parameters
    ----------
    state : State
        Name, unit, group and description of the filter state.
    row : callable
        ``row(t, before)`` -> m(t) (n_t,) [filter unit per truth unit], model order of the
        truth; ``before``: the limit from the left at a jump (a channel changing satellite).
    support : sequence of int
        Truth states m(t) may involve (a reset of any of them resets this state).
    q : float
        Random-walk spectral density the filter assigns [unit²/s] (its added Q).
    tau : float or None
        First-order Markov time constant [s] (None: a random walk, F = 0).
    var0 : float or None
        The filter's initial variance [unit²] (None: m(t0) P0_truth m(t0)ᵀ).
    embed : callable or None
        ``embed(t, before)`` -> v (n_t,) with m · v = 1, the truth state the filter takes the
        state to be (None: v = mᵀ/|m|²).
    rows_many : callable or None
        ``rows_many(times, before)`` -> m(t)[support] (K, len(support)) at K times at once
        (``before``: bool per time; None: ``row`` time by time).
    """

    state: State
    row: RowFunction
    support: Sequence[int]
    q: float = 0.0
    tau: float | None = None
    var0: float | None = None
    embed: RowFunction | None = None
    rows_many: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None


class CombinationFilter(Dynamics):
    """Filter dynamics: truth states ``keep`` (retuned as :class:`ReducedFilter`) followed by
    the combination states (block diagonal: F_c = -1/tau or 0, Qc_c = q).

    Parameters
    ----------
    parent : Dynamics
        The truth dynamics.
    keep : sequence of int
        Truth states the filter carries as they are.
    combos : sequence of CombinationState
        The combination states, in filter order after the kept ones.
    q_scale, q_add : ndarray, optional
        Retuning of the kept states (:class:`ReducedFilter`).
    p0_override : mapping, optional
        Initial variances of kept states (filter index -> variance).
    t0 : float
        Start time [s] (the combination states' initial statistics are m(t0)'s).
    """

    def __init__(self, parent: Dynamics, keep: Sequence[int], combos: Sequence[CombinationState],
                 q_scale: np.ndarray | None = None, q_add: np.ndarray | None = None,
                 p0_override: Mapping[int, float] | None = None, t0: float = 0.0) -> None:
        self.parent = parent
        self.t0 = float(t0)
        self.base = ReducedFilter(parent, keep, q_scale, q_add, p0_override)
        self.keep = self.base.keep
        self.combos = list(combos)
        self.nk = len(self.keep)
        self.n_truth = len(parent.states)
        self.states = StateSpace(list(self.base.states.states) + [c.state for c in self.combos])
        self.time_invariant = parent.time_invariant
        nc = len(self.combos)
        self._fc = np.array([0.0 if c.tau is None else -1.0 / c.tau for c in self.combos])
        self._qc = np.array([c.q for c in self.combos], dtype=float)
        self.map = CombinationMap(self)
        self._rows: dict[tuple[float, bool], np.ndarray] = {}
        self._emb: dict[tuple[float, bool], np.ndarray] = {}
        self._ecols: dict[tuple[float, bool], np.ndarray] = {}
        self._nc = nc
        #: :meth:`entries_at` reads the kept states' (the parent's) and constants only
        self.pure_entries = self.base.pure_entries

    # -- the map and its embedding --
    def combination_rows(self, t: float, before: bool = False) -> np.ndarray:
        """The rows m_j(t) of the combination states (n_c, n_t), cached per time."""
        key = (round(float(t), 9), bool(before))
        hit = self._rows.get(key)
        if hit is None:
            hit = np.array([np.asarray(c.row(t, before), dtype=float) for c in self.combos]).reshape(self._nc, self.n_truth)
            if len(self._rows) > 256:
                self._rows.clear()
            self._rows[key] = hit
        return hit

    def matrix(self, t: float, before: bool = False) -> np.ndarray:
        """M(t) (n_f, n_t): unit rows of the kept states over the combination rows."""
        base = self.__dict__.get("_unit_rows")
        if base is None:
            base = self._unit_rows = np.zeros((len(self.states), self.n_truth))
            base[np.arange(self.nk), self.keep] = 1.0
        M = base.copy()
        M[self.nk:] = self.combination_rows(t, before)
        return M

    def map_pattern(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(I, J): the entries of M(t) that may be nonzero (model orders; the kept states' unit
        entries, then each combination state's support), or None where a support repeats a state."""
        I = [np.arange(self.nk)] + [np.full(len(c.support), self.nk + j) for j, c in enumerate(self.combos)]
        J = [np.asarray(self.keep, dtype=int)] + [np.asarray(c.support, dtype=int) for c in self.combos]
        if any(len(set(map(int, c.support))) != len(c.support) for c in self.combos):
            return None
        return np.concatenate(I).astype(np.int64), np.concatenate(J).astype(np.int64)

    def map_values(self, times: np.ndarray, before: np.ndarray) -> np.ndarray:
        """M(t_k) (or its left limit where ``before[k]``) on :meth:`map_pattern` (K, nnz):
        1 on the kept states' entries, m_j(t_k)[support_j] on the combination rows."""
        times = np.asarray(times, dtype=float)
        before = np.asarray(before, dtype=bool)
        cols = [np.ones((len(times), self.nk))]
        for c in self.combos:
            if c.rows_many is not None:
                cols.append(np.asarray(c.rows_many(times, before), dtype=float).reshape(len(times), len(c.support)))
            else:
                sup = np.asarray(c.support, dtype=int)
                cols.append(np.array([np.asarray(c.row(float(t), bool(b)), dtype=float)[sup]
                                      for t, b in zip(times, before, strict=True)]).reshape(len(times), len(sup)))
        return np.concatenate(cols, axis=1)

    def embedding(self, t: float, before: bool = False) -> np.ndarray:
        """E(t) (n_t, n_f) with M(t) E(t) = I: the truth state a filter state is taken to be."""
        key = (round(float(t), 9), bool(before))
        hit = self._emb.get(key)
        if hit is None:
            hit = np.zeros((self.n_truth, len(self.states)))
            hit[self.keep, np.arange(self.nk)] = 1.0
            hit[:, self.nk:] = self.combination_columns(t, before)
            hit.setflags(write=False)
            if len(self._emb) > 256:
                self._emb.clear()
            self._emb[key] = hit
        return hit

    def combination_columns(self, t: float, before: bool = False) -> np.ndarray:
        """The combination states' columns of E(t) (n_t, n_c), cached per time: the model's
        ``embed`` or the minimum-norm v_j = m_jᵀ/|m_j|²."""
        key = (round(float(t), 9), bool(before))
        cache = self._ecols
        hit = cache.get(key)
        if hit is None:
            hit = np.zeros((self.n_truth, self._nc))
            rows = self.combination_rows(t, before)
            for j, c in enumerate(self.combos):
                if c.embed is not None:
                    hit[:, j] = np.asarray(c.embed(t, before), dtype=float)
                else:
                    nn = float(rows[j] @ rows[j])
                    if nn > 0:
                        hit[:, j] = rows[j] / nn
            hit.setflags(write=False)
            if len(cache) > 256:
                cache.clear()
            cache[key] = hit
        return hit

    def embed_rows(self, rows: np.ndarray, t: float, before: bool = False) -> np.ndarray:
        """rows E(t) for rows (..., n_t) on the truth states: the kept states' columns of E are
        unit vectors, so their part is a gather, rows[..., keep]; the combination columns a
        product (the same numbers as ``rows @ E`` to round-off)."""
        rows = np.asarray(rows, dtype=float)
        kept = rows[..., self.keep]
        if not self._nc:
            return kept
        return np.concatenate([kept, rows @ self.combination_columns(t, before)], axis=-1)

    # -- Dynamics --
    def matrices(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        Fk, Qk = self.base.matrices(t)
        n = len(self.states)
        F = np.zeros((n, n))
        F[: self.nk, : self.nk] = Fk
        i = np.arange(self.nk, n)
        F[i, i] = self._fc
        hit = getattr(self, "_q_cache", None)
        if hit is not None and hit[0] is Qk:  # the kept states' Qc is read-only: the same object, the same Qc
            return F, hit[1]
        Q = np.zeros((n, n))
        Q[: self.nk, : self.nk] = Qk
        Q[i, i] = self._qc
        if not Qk.flags.writeable:
            Q.setflags(write=False)
            self._q_cache = (Qk, Q)
        return F, Q

    def transition_restriction(self):
        """The kept states' :meth:`ReducedFilter.transition_restriction` with the combination
        states as extra diagonal states (their F = -1/tau or 0 and Qc = q), else None."""
        r = self.base.transition_restriction()
        if r is None:
            return None
        return r[0], r[1], self._fc, self._qc

    def entries_at(self, times: np.ndarray) -> MatrixEntries:
        """The kept states' entries (:meth:`ReducedFilter.entries_at`) and the combination
        states' diagonal (the values of :meth:`matrices`, vectorised)."""
        e = self.base.entries_at(times)
        k = len(e.times)
        i = np.arange(self.nk, len(self.states))
        return MatrixEntries(e.times, np.concatenate([e.f_rows, i]), np.concatenate([e.f_cols, i]),
                             np.concatenate([e.f_values, np.broadcast_to(self._fc, (k, len(i)))], axis=1),
                             np.concatenate([e.q_rows, i]), np.concatenate([e.q_cols, i]),
                             np.concatenate([e.q_values, np.broadcast_to(self._qc, (k, len(i)))], axis=1))

    def initial_covariance(self) -> np.ndarray:
        n = len(self.states)
        P = np.zeros((n, n))
        P[: self.nk, : self.nk] = self.base.initial_covariance()
        if self._nc:
            t0 = self.t0
            P0t = self.parent.initial_covariance()
            rows = self.combination_rows(t0)
            Mk = np.zeros((self.nk, self.n_truth))
            Mk[np.arange(self.nk), self.keep] = 1.0
            cross = Mk @ P0t @ rows.T
            P[: self.nk, self.nk:] = cross
            P[self.nk:, : self.nk] = cross.T
            P[self.nk:, self.nk:] = rows @ P0t @ rows.T
            for j, c in enumerate(self.combos):
                if c.var0 is not None:
                    k = self.nk + j
                    P[k, :] = 0.0
                    P[:, k] = 0.0
                    P[k, k] = c.var0
            for i in self.base.p0_override:  # an overridden kept state is uncorrelated
                P[i, self.nk:] = 0.0
                P[self.nk:, i] = 0.0
        return P

    def initial_mean(self) -> np.ndarray:
        m = self.parent.initial_mean()
        return np.concatenate([m[self.keep], self.combination_rows(self.t0) @ m])

    def reset(self, t: float):
        out = list(self.base.reset(t))
        hit = {int(i) for idx, _cov in self.parent.reset(t) for i in idx}
        P0 = None
        for j, c in enumerate(self.combos):
            if hit.intersection(int(i) for i in c.support):
                if c.var0 is not None:
                    var = c.var0
                else:
                    if P0 is None:
                        P0 = self.parent.initial_covariance()
                    m = self.combination_rows(t)[j]
                    var = float(m @ P0 @ m)
                out.append(([self.nk + j], np.array([[var]])))
        return out

    def reset_times(self) -> list[float]:
        return self.parent.reset_times()

    def derived_outputs(self, t: float):
        out = self.parent.derived_outputs(t)
        if not out:
            return []
        rows = self.embed_rows(np.array([np.asarray(row, dtype=float) for _n, _u, row in out]), t)
        return [(name, unit, rows[j]) for j, (name, unit, _row) in enumerate(out)]

    def trajectory_sensitivity(self, t: float):
        """The kept states' sensitivities (:meth:`ReducedFilter.trajectory_sensitivity`), zero
        on the combination states (their errors do not move the trajectory)."""
        sens = self.base.trajectory_sensitivity(t)
        if sens is None or not self._nc:
            return sens
        idx, G = sens
        n = len(self.states)
        Gf = np.zeros((G.shape[0], n, n))
        Gf[:, : self.nk, : self.nk] = G
        return idx, Gf

    @property
    def unmasked_sensitivity(self) -> tuple[int, ...]:
        """The base's directions used whole by the EKF relinearisation (kept states come first)."""
        return tuple(getattr(self.base, "unmasked_sensitivity", ()))

    def coupled_states(self):
        return self.base.coupled_states()


class CombinationMap(StateMap):
    """M(t) of a :class:`CombinationFilter` (the engine's
    :class:`~navsofe.estimation.system.StateMap`).

    Parameters
    ----------
    dynamics : CombinationFilter
        The filter whose map it is.
    """

    def __init__(self, dynamics: CombinationFilter) -> None:
        self.dynamics = dynamics

    def matrix(self, t: float) -> np.ndarray:
        return self.dynamics.matrix(t)

    def matrix_before(self, t: float) -> np.ndarray:
        return self.dynamics.matrix(t, before=True)

    def sparse_pattern(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(I, J) of the entries M(t) may hold (:meth:`CombinationFilter.map_pattern`)."""
        return self.dynamics.map_pattern()

    def sparse_values(self, times: np.ndarray, before: np.ndarray) -> np.ndarray:
        """M at many times on :meth:`sparse_pattern` (:meth:`CombinationFilter.map_values`)."""
        return self.dynamics.map_values(times, before)

    def jump_times(self) -> list[float]:
        """Where M(t) may jump: the filter's reset times (a combination's row changes its
        truth states' meaning only where they are reset, e.g. a channel changing satellite)."""
        return list(self.dynamics.reset_times())


class CombinationMeasurement(Measurement):
    """A truth measurement seen by a :class:`CombinationFilter`: h_f(x_f, t) = h(E(t) x_f, t),
    H_f = H E(t), with an optional retuned R and residual threshold.

    Parameters
    ----------
    parent : Measurement
        The truth measurement.
    dynamics : CombinationFilter
        The filter (its :meth:`~CombinationFilter.embedding`).
    R : ndarray, optional
        The filter's noise variance (a 1x1 value applies to every component).
    threshold : float, optional
        Residual monitoring threshold [sigma] (default: the parent's).
    """

    def __init__(self, parent: Measurement, dynamics: CombinationFilter, R: np.ndarray | None = None,
                 threshold: float | None = None) -> None:
        self.parent = parent
        self.dyn = dynamics
        self.name = parent.name
        self.schedule = parent.schedule
        self.unit = parent.unit
        self._R = None if R is None else np.atleast_2d(np.asarray(R, float))
        self.threshold = parent.threshold if threshold is None else threshold

    @property
    def linear(self) -> bool:
        return self.parent.linear

    @property
    def constant(self) -> bool:
        """A constant parent whose H is zero on every truth state a combination involves: then
        H E(t) sees only the kept states' fixed columns of E and never changes."""
        if not self.parent.constant:
            return False
        hit = getattr(self, "_constant", None)
        if hit is None:
            H = np.atleast_2d(self.parent.jacobian(None, self.dyn.t0))
            support = [int(i) for c in self.dyn.combos for i in c.support]
            hit = self._constant = not np.any(H[..., support])
        return hit

    @property
    def quantized(self) -> bool:
        return self.parent.quantized

    def quantize(self, values, t: float, j: int):
        return self.parent.quantize(values, t, j)

    def components(self, t: float) -> list[str]:
        return self.parent.components(t)

    def h(self, x, t):
        return self.parent.h(np.asarray(x, dtype=float) @ self.dyn.embedding(t).T, t)

    def jacobian(self, x, t):
        xt = None if x is None else np.asarray(x, dtype=float) @ self.dyn.embedding(t).T
        return self.dyn.embed_rows(self.parent.jacobian(xt, t), t)

    def noise(self, t: float) -> np.ndarray:
        R = self.parent.noise(t)
        if self._R is None:
            return R
        if self._R.shape == (1, 1):
            return self._R[0, 0] * np.eye(np.atleast_2d(R).shape[0])
        return self._R


def identity_rows(n_truth: int, index: int) -> RowFunction:
    """A constant unit row e_index (n_truth,): a combination state equal to one truth state
    (the identity case of the tests).

    Parameters
    ----------
    n_truth : int
        Truth state count.
    index : int
        The truth state.

    Returns
    -------
    callable
        ``row(t, before)`` -> e_index.
    """
    e = np.zeros(n_truth)
    e[index] = 1.0

    def row(t: float, before: bool = False) -> np.ndarray:
        return e

    return row
