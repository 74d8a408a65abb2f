"""A chain of two filters: the second filter's measurements are linear in the truth and in the
first filter's estimate (a cascade, seed §1.2-1.3, Figs 1.1-1.3; docs/architectures.md).

Truth x (n_t). The first filter estimates T1 x (its error e1 = T1 x - x1_hat) from the truth's
measurements, exactly as a :class:`~navsofe.estimation.problem.Problem`. The second filter
estimates y = Tx x + Tr x1_hat (a state may be a truth state, a combination of truth states or
the first filter's output error) from measurements

    z = Cx x + Cr x1_hat + v,      modelled by the second filter as  z = h x2_hat + v_f,

with its own R (which may depend on the first filter's covariance). With S = Tx + Tr T1,
y = S x - Tr e1 and the second filter's error e2 = y - x2_hat. The joint state
zeta = [x; e1; e2] is linear with deterministic gains; between updates

    x+  = Phi_t x + w
    e1+ = M1 x + Phi_1 e1 + T1 w + d1,                    M1 = T1 Phi_t - Phi_1 T1
    e2+ = (S Phi_t - Tr M1 - Phi_2 S) x + (Phi_2 Tr - Tr Phi_1) e1 + Phi_2 e2 + Tx w - Tr d1,

d1 = s(t+h) - Phi_1 s(t) where the first filter's states are deviations from a nominal s(t)
that its own model does not follow (a receiver's constant-velocity model against the
vehicle's true motion: :meth:`nominal_state` of its dynamics; zero when absent). At a scalar
update with residual r = a zeta + v (true noise variance r_t) and gain column K of zeta,
zeta+ = zeta - K r:

    first filter,  a = [H_t - h1 T1, h1, 0],                    K = [0; k1; -Tr k1]
    second filter, a = [Cx + Cr T1 - h2 S, h2 Tr - Cr, h2],      K = [0; 0; k2]

    P+ = P - K u^T - u K^T + alpha K K^T,   u = P a^T,  alpha = a u + r_t,
    m+ = m - K a m   (the mean; between updates m+ = A m + [0; d1; -Tr d1]).

k1 and k2 come from each filter's own covariance (Joseph form). The covariance of zeta is the
true error covariance of both filters (the second filter's includes the time correlation of
the first filter's output errors); m is the deterministic (mean) error the unmodelled nominal
motion leaves. :func:`run_chain_montecarlo` runs both filters in every run of a batch.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from navsofe.estimation.discretize import Discretizer, Structure
from navsofe.estimation.problem import Prepared, Problem, blas_single_thread, gc_paused, substeps
from navsofe.estimation.system import Dynamics, Schedule

__all__ = [
    "ChainBlockResult",
    "combine_chain_blocks",
    "prepare_chain",
    "run_chain_block",
    "ChainResult",
    "ChainMonteCarloResult",
    "FilterChain",
    "LinkedMeasurement",
    "SecondFilter",
    "run_chain_covariance",
    "run_chain_montecarlo",
]


@dataclass
class LinkedMeasurement:
    """A measurement of the second filter: z = Cx x + Cr x1_hat + v, modelled as h x2_hat + v_f.

    Parameters
    ----------
    name : str
        Label.
    schedule : Schedule
        When it occurs.
    components : callable
        ``components(t) -> list[str]``: the scalar components at t.
    truth_rows : callable
        ``truth_rows(t) -> (Cx (m, n_t), Cr (m, n_1), R_t (m, m))`` in model order (the true
        noise; a diagonal R_t after whitening by the filter's R).
    filter_rows : callable
        ``filter_rows(t, p_first) -> (h (m, n_2), R (m, m))``: the second filter's rows and its
        R, given the first filter's own covariance ``p_first`` (n_1, n_1) at t (model order).
    unit : str
        The measurement's unit.
    constant : bool
        Its rows and R never change (they are computed once).
    rows_many : callable, optional
        ``rows_many(times) -> (Cx (K, m, n_t), Cr (K, m, n_1), R_t (K, m, m), h (K, m, n_2))``:
        the rows of :attr:`truth_rows` and :attr:`filter_rows` at many times at once (model order).
    filter_noise : callable, optional
        ``filter_noise(t, p_first) -> R (m, m)``: the R of :attr:`filter_rows` alone. With
        ``rows_many`` the compiled chain forms the rows of all epochs together and only R per epoch.
    noise_form : callable, optional
        ``noise_form(times) -> (s, G (K, m, n_1), R0 (K, m, m))``: :attr:`filter_noise` as a
        linear map of the first filter's covariance, R = 0.5 (Q + Q^T) + R0 with Q = s G p_first
        G^T (model order), at many times; with it (and a zero true noise) the compiled chain
        forms and whitens R in its kernel.
    """

    name: str
    schedule: Schedule
    components: Callable[[float], list[str]]
    truth_rows: Callable
    filter_rows: Callable
    unit: str = ""
    constant: bool = False
    rows_many: Callable | None = None
    filter_noise: Callable | None = None
    noise_form: Callable | None = None


@dataclass
class SecondFilter:
    """The second filter of a chain.

    Parameters
    ----------
    dynamics : Dynamics
        Its model (F, Qc, P0, derived outputs); no resets.
    truth_map : ndarray, shape (n_2, n_t)
        Tx.
    first_map : ndarray, shape (n_2, n_1)
        Tr: it estimates Tx x + Tr x1_hat.
    measurements : list of LinkedMeasurement
        Its measurements, processed in this order at a common time.
    """

    dynamics: Dynamics
    truth_map: np.ndarray
    first_map: np.ndarray
    measurements: list[LinkedMeasurement] = field(default_factory=list)


@dataclass
class FilterChain:
    """Truth, first filter (a :class:`Problem`: its measurements, outputs and time line) and
    the second filter fed by the first.

    Parameters
    ----------
    first : Problem
        Truth and first filter; its ``filter.mapping`` is T1.
    second : SecondFilter
        The second filter.
    """

    first: Problem
    second: SecondFilter


@dataclass
class ChainResult:
    """Covariance analysis of a chain (model order; see :func:`run_chain_covariance`).

    ``sigma_true`` / ``sigma_filter`` / ``mean`` (time, n_2): the second filter's true error
    sigma (about the mean), its own sigma and the deterministic mean error; ``derived``: name ->
    (unit, true sigma, filter sigma) of its derived outputs, ``derived_mean`` name -> mean;
    ``first_derived``: the same for the first filter (name -> (unit, true, filter, mean));
    residual sigmas of the second filter's scalar updates.
    """

    times: np.ndarray
    state_names: list[str]
    state_units: list[str]
    state_groups: list[str]
    sigma_filter: np.ndarray
    sigma_true: np.ndarray
    mean: np.ndarray
    derived: dict
    derived_mean: dict
    first_derived: dict
    scalar_times: np.ndarray
    scalar_types: list[str]
    scalar_components: list[str]
    residual_sigma: np.ndarray
    residual_sigma_true: np.ndarray
    final: dict = field(default_factory=dict)
    form: str = "filter chain: joint [x; e1; e2] covariance, Joseph-form filter updates"
    path: str = "filter-chain"
    handover_time: float | None = None
    nonpositive_innovations: int = 0


@dataclass
class ChainMonteCarloResult:
    """Monte Carlo of a chain: ensemble mean and std (time, n) of the second filter's error,
    its mean own sigma, and the derived outputs of both filters: name -> (unit, mean, std,
    filter sigma); ``first_derived`` likewise."""

    times: np.ndarray
    state_names: list[str]
    state_units: list[str]
    state_groups: list[str]
    n_runs: int
    error_mean: np.ndarray
    error_std: np.ndarray
    sigma_filter: np.ndarray
    derived: dict
    first_derived: dict


class _Chain:
    """Internal orders, maps, the joint time line and the transitions of a chain."""

    def __init__(self, chain: FilterChain) -> None:
        p1 = chain.first
        sec = chain.second
        for which, dyn in (("first", p1.filter.system.dynamics), ("second", sec.dynamics)):
            if any(dyn.reset(t) for t in dyn.reset_times() if p1.t0 < t <= p1.t_end):
                raise ValueError(f"filter chain: the {which} filter may not reset states (the truth may)")
        self.prep = Prepared(p1)
        pr = self.prep
        self.nt, self.n1 = pr.nt, pr.nf
        d2 = sec.dynamics
        self.n2 = len(d2.states)
        Tx = np.asarray(sec.truth_map, float)
        Tr = np.asarray(sec.first_map, float)
        if Tx.shape != (self.n2, self.nt) or Tr.shape != (self.n2, self.n1):
            raise ValueError(f"second filter maps must be {self.n2}x{self.nt} and {self.n2}x{self.n1}, "
                             f"got {Tx.shape} and {Tr.shape}")
        F2, Q2 = d2.matrices(p1.t0)
        force = None
        f = getattr(d2, "coupled_states", None)
        if f is not None:
            force = np.zeros(self.n2, dtype=bool)
            force[list(f() if callable(f) else f)] = True
        self.s2 = Structure.detect(F2, Q2, force)
        self.disc2 = Discretizer(self.s2, d2.time_invariant)
        o_t, o_1, o_2 = pr.st.order, pr.sf.order, self.s2.order
        self.o_t, self.o_1, self.o_2 = o_t, o_1, o_2
        self.inv_1 = pr.sf.inverse
        self.T1 = pr.T
        self.Tx = Tx[np.ix_(o_2, o_t)]
        self.Tr = Tr[np.ix_(o_2, o_1)]
        self.S = self.Tx + self.Tr @ self.T1
        self.sec = sec
        self.d2 = d2
        self.nominal = getattr(p1.filter.system.dynamics, "nominal_state", None)
        self.n = self.nt + self.n1 + self.n2
        with gc_paused():  # the joint time line's many small lasting objects
            self.events = self._timeline()
        tdyn = p1.truth.dynamics
        self.step_limit = p1.dt
        if p1.merge_steps and tdyn.time_invariant and p1.filter.system.dynamics.time_invariant and d2.time_invariant:
            self.step_limit = float("inf")
        #: the second filter's planned discretiser, made at the first :meth:`second_transition`
        #: (the compiled path discretises along its own plan and never asks)
        self._planned2_pending = p1.discretization == "series" and not d2.time_invariant
        self._planned2 = None
        self.derived2 = None

    @property
    def planned2(self):
        """The second filter's :class:`~navsofe.estimation.batch_discretize.PlannedDiscretizer`
        along the chain's steps (a time-varying model, numba), else None; made on first use."""
        if self._planned2_pending:
            self._planned2_pending = False
            from navsofe._numba import HAVE_NUMBA
            from navsofe.estimation.batch_discretize import PlannedDiscretizer

            if HAVE_NUMBA:
                plan = []
                t = self.prep.problem.t0
                for tev, *_ in self.events:
                    plan.extend(substeps(t, tev, self.step_limit))
                    t = tev
                self._planned2 = PlannedDiscretizer(self.d2, self.s2, self.disc2, plan)
        return self._planned2

    def _timeline(self):
        """[(time, Event of the first problem or None, [(j, comps)] of the second filter)]."""
        p1 = self.prep.problem
        table: dict[float, list] = {}
        for ev in self.prep.events:
            table[ev.time] = [ev, []]
        for j, m in enumerate(self.sec.measurements):
            for t in m.schedule.times_in(p1.t0, p1.t_end).tolist():
                if t <= p1.t0 + 1e-9 and t < p1.t_end:
                    continue
                comps = m.components(t)
                if comps:
                    table.setdefault(round(t, 9), [None, []])[1].append((j, comps))
        return [(t, *table[t]) for t in sorted(table)]

    def transitions(self, t: float, h: float):
        """(Transition truth, first, second) over [t, t + h], internal orders."""
        tr_t, tr_1 = self.prep.transitions(t, h)
        return tr_t, tr_1, self.second_transition(t, h)

    def second_transition(self, t: float, h: float):
        """The second filter's transition over [t, t + h] (internal order)."""
        if self.planned2 is not None:
            return self.planned2(t, h)
        F2, Q2 = self.d2.matrices(t + 0.5 * h)
        return self.disc2(F2, Q2, h)

    def forcing(self, t: float, h: float, phi1: np.ndarray) -> np.ndarray | None:
        """d1 = s(t+h) - Phi_1 s(t) (internal order), or None."""
        if self.nominal is None:
            return None
        s0 = np.asarray(self.nominal(t), float)[self.o_1]
        s1 = np.asarray(self.nominal(t + h), float)[self.o_1]
        d = s1 - phi1 @ s0
        return d if np.any(d) else None

    def joint_matrices(self, tr_t, tr_1, tr_2):
        """The rows of A for E = [e1; e2] (zeta+ = A zeta + G w): (AEx (n_E, n_t), AEE (n_E, n_E))."""
        n1 = self.n1
        sp = self._sparse()
        P1, P2 = tr_1.phi(), tr_2.phi()
        T1Pt = _left_sparse(sp["T1"], tr_t)
        M1 = T1Pt - sp["T1"].T.dot(P1.T).T
        AEx = np.empty((n1 + self.n2, self.nt))
        AEx[:n1] = M1
        AEx[n1:] = _left_sparse(sp["S"], tr_t) - sp["Tr"].dot(M1) - sp["S"].T.dot(P2.T).T
        AEE = np.zeros((n1 + self.n2, n1 + self.n2))
        AEE[:n1, :n1] = P1
        AEE[n1:, :n1] = P2 @ self.Tr - sp["Tr"].dot(P1)
        AEE[n1:, n1:] = P2
        return AEx, AEE

    def _sparse(self):
        sp = self.__dict__.get("_sp")
        if sp is None:
            from scipy import sparse

            sp = self._sp = {k: sparse.csr_matrix(v) for k, v in (("T1", self.T1), ("S", self.S), ("Tr", self.Tr))}
        return sp

    def noise_map(self) -> np.ndarray:
        """G = [I; T1; Tx] (n, n_t)."""
        return np.vstack([np.eye(self.nt), self.T1, self.Tx])

    def first_rows(self, i: int, t: float):
        """Whitened rows of the first filter's measurement pair i at t: (a rows (m, n) without
        the K part, h1 rows (m, n1), true noise variances (m,), filter noise variances (m,))."""
        Ht, Rt, Hf, Rf = self.prep.measurement_rows(i, t)
        Ht = np.atleast_2d(Ht)
        Hf = np.atleast_2d(Hf)
        Ht, Hf, rt, rf = _whiten(Ht, Hf, Rt, Rf)
        m = Ht.shape[0]
        a = np.zeros((m, self.n))
        a[:, :self.nt] = Ht - Hf @ self.T1
        a[:, self.nt:self.nt + self.n1] = Hf
        return a, Hf, rt, rf

    def second_rows(self, j: int, t: float, p1_internal: np.ndarray):
        """As :meth:`first_rows` for the second filter's measurement j; also (Cx, Cr) whitened."""
        m = self.sec.measurements[j]
        if m.constant:
            cache = self.__dict__.setdefault("_rows2", {})
            hit = cache.get(j)
            if hit is None:
                hit = cache[j] = self._second_rows(m, t, p1_internal)
            return hit
        return self._second_rows(m, t, p1_internal)

    def _second_rows(self, m: LinkedMeasurement, t: float, p1_internal: np.ndarray):
        Cx, Cr, Rt = m.truth_rows(t)
        inv = self.inv_1
        h2, R2 = m.filter_rows(t, p1_internal[np.ix_(inv, inv)])
        Cx = np.atleast_2d(np.asarray(Cx, float))[:, self.o_t]
        Cr = np.atleast_2d(np.asarray(Cr, float))[:, self.o_1]
        h2 = np.atleast_2d(np.asarray(h2, float))[:, self.o_2]
        C = np.hstack([Cx, Cr])
        C, h2, rt, rf = _whiten(C, h2, np.atleast_2d(Rt), np.atleast_2d(R2))
        Cx, Cr = C[:, :self.nt], C[:, self.nt:]
        a = np.zeros((h2.shape[0], self.n))
        a[:, :self.nt] = Cx + Cr @ self.T1 - h2 @ self.S
        a[:, self.nt:self.nt + self.n1] = h2 @ self.Tr - Cr
        a[:, self.nt + self.n1:] = h2
        return a, h2, rt, rf, Cx, Cr

    def derived(self, t: float):
        """(name, unit, row over e2 internal) of the second filter and (name, unit, row over
        e1 internal) of the first."""
        d2 = [(n, u, np.asarray(r)[self.o_2]) for n, u, r in self.d2.derived_outputs(t)]
        d1 = self.prep.derived_rows(t, "filter")
        return d2, d1


def _left_sparse(T, tr) -> np.ndarray:
    """T Phi for a sparse T (k, n) and a transition's Phi (internal order), from Phi's rows."""
    coo = T.__dict__.get("_coo_parts")
    if coo is None:
        c = T.tocoo()
        coo = T._coo_parts = (c.row, c.col, c.data, c.shape[0])
    rows, cols, vals, k = coo
    out = np.zeros((k, tr.n))
    if len(rows) == 0:
        return out
    tr._prepare()
    nc = tr.nc
    coupled = cols < nc
    if np.any(coupled):
        np.add.at(out, rows[coupled], tr._phi_c[cols[coupled]] * vals[coupled, None])
    d = ~coupled
    if np.any(d):
        np.add.at(out, (rows[d], cols[d]), tr.lam[cols[d] - nc] * vals[d])
    return out


def _whiten(Ht, Hf, Rt, Rf):
    """Decorrelate a vector measurement by the filter's R = L L^T (truth and filter together);
    returns the rows and the true and filter noise variances of the scalars."""
    Rf = np.atleast_2d(np.asarray(Rf, float))
    Rt = np.atleast_2d(np.asarray(Rt, float))
    m = Ht.shape[0]
    if Rf.shape == Rt.shape == (m, m):  # both diagonal (the common case): nothing to do
        df, dt = np.diagonal(Rf), np.diagonal(Rt)
        if np.count_nonzero(Rf) == np.count_nonzero(df) and np.count_nonzero(Rt) == np.count_nonzero(dt):
            return Ht, Hf, dt.copy(), df.copy()
    if Rt.shape == (1, 1) and Ht.shape[0] > 1:
        Rt = Rt[0, 0] * np.eye(Ht.shape[0])
    if Rf.shape == (1, 1) and Hf.shape[0] > 1:
        Rf = Rf[0, 0] * np.eye(Hf.shape[0])
    if np.count_nonzero(Rf - np.diag(np.diagonal(Rf))) == 0:
        rf = np.diagonal(Rf).copy()
        if np.count_nonzero(Rt - np.diag(np.diagonal(Rt))):
            raise ValueError("filter chain: a correlated true measurement noise needs the filter's R to whiten it")
        return Ht, Hf, np.diagonal(Rt).copy(), rf
    L = np.linalg.cholesky(Rf)
    Li = np.linalg.inv(L)
    if not np.any(Rt):  # no true noise (a receiver output): Li Rt Li^T = 0
        return Li @ Ht, Li @ Hf, np.zeros(Hf.shape[0]), np.ones(Hf.shape[0])
    Rt_w = Li @ Rt @ Li.T
    off = Rt_w - np.diag(np.diagonal(Rt_w))
    if np.max(np.abs(off), initial=0.0) > 1e-9 * max(np.max(np.abs(np.diagonal(Rt_w))), 1e-300):
        raise ValueError("filter chain: the true measurement noise is not white after the filter's whitening")
    return Li @ Ht, Li @ Hf, np.diagonal(Rt_w).copy(), np.ones(Hf.shape[0])


def _joseph(P: np.ndarray, h: np.ndarray, r: float):
    """Scalar Joseph update of a filter's own covariance; returns (P+, k, h P h^T + r)."""
    u = P @ h
    s = float(h @ u) + r
    if not s > 0:
        return P, None, s
    k = u / s
    P = P - np.outer(k, u) - np.outer(u, k) + s * np.outer(k, k)
    return 0.5 * (P + P.T), k, s


def _sig(x):
    return np.sqrt(np.clip(x, 0.0, None))


def _sig1(x: float) -> float:
    """:func:`_sig` of one number (the same value, without an array's overhead)."""
    return math.sqrt(x) if x > 0.0 else (0.0 if x <= 0.0 else float("nan"))


def run_chain_covariance(chain: FilterChain, progress=None, path: str = "auto") -> ChainResult:
    """Covariance analysis of a filter chain: the joint [x; e1; e2] covariance and mean.

    Parameters
    ----------
    chain : FilterChain
        Truth, first filter (its problem) and second filter.
    progress : callable, optional
        Called with the current time [s].
    path : {"auto", "compiled", "split", "reference"}
        ``"reference"``: the covariance of [x; e1; e2] in NumPy (module docstring);
        ``"compiled"``: the same on compiled steps (:mod:`navsofe.estimation.chain_fast`, the
        same outputs to round-off); ``"split"``: the first filter's group apart from the rest
        where the chain has one (:mod:`navsofe.estimation.chain_split`; docs/architectures.md
        §3: the same outputs, 4-15 % faster on the cascades, its kernels compiled at first
        use), else ``"compiled"``; ``"auto"``: compiled when numba is there, else the reference.

    Returns
    -------
    ChainResult
        True and claimed sigmas and mean errors of the second filter (states and derived
        outputs) and of the first filter's derived outputs, the second filter's residual sigmas.

    References
    ----------
    Maybeck (1979) §6.8 (true error covariance of a mismatched filter), applied to the
    augmented state of both filters' errors (module docstring); seed §1.2-1.3.
    """
    if path not in ("auto", "compiled", "split", "reference"):
        raise ValueError(f"path must be 'auto', 'compiled', 'split' or 'reference', got {path!r}")
    if path == "auto":
        from navsofe._numba import HAVE_NUMBA

        path = "compiled" if HAVE_NUMBA else "reference"
    with blas_single_thread():
        c = _Chain(chain)
        if path in ("compiled", "split"):
            from navsofe.estimation.chain_fast import run_fast

            return run_fast(c, progress, split=path == "split")
        return _covariance(c, progress)


def _initial(c: _Chain):
    mt, Pt0 = c.prep.truth_initial()
    G = c.noise_map()
    P = G @ Pt0 @ G.T
    m = G @ mt
    P1 = c.prep.filter_initial()
    P2 = c.s2.permute(c.d2.initial_covariance())
    return P, m, P1, P2, G


class _JointCovariance:
    """The joint covariance of zeta = [x; E], E = [e1; e2], kept as the blocks Pxx, PEx, PEE
    (an update changes only E), and the mean."""

    def __init__(self, c: _Chain) -> None:
        P, m, self.P1, self.P2, G = _initial(c)
        nt = c.nt
        self.c = c
        self.Pxx = P[:nt, :nt].copy()
        self.PEx = P[nt:, :nt].copy()
        self.PEE = P[nt:, nt:].copy()
        self.m = m
        self.GE = G[nt:]
        from scipy import sparse

        self.GE_sp = sparse.csr_matrix(self.GE)
        self._cache: dict = {}

    def _step_matrices(self, tr_t, tr_1, tr_2):
        key = (id(tr_t), id(tr_1), id(tr_2))
        hit = self._cache.get(key)
        if hit is not None and hit[0] is tr_t and hit[1] is tr_1 and hit[2] is tr_2:
            return hit[3:]
        c = self.c
        AEx, AEE = c.joint_matrices(tr_t, tr_1, tr_2)
        GQ = self.GE_sp.dot(tr_t.qd())
        GQG = self.GE_sp.dot(GQ.T).T
        if len(self._cache) > 8:
            self._cache.clear()
        self._cache[key] = (tr_t, tr_1, tr_2, AEx, AEE, GQ, GQG)
        return AEx, AEE, GQ, GQG

    def propagate(self, tr_t, tr_1, tr_2, d1) -> None:
        """zeta+ = A zeta + G w (+ the deterministic d1), by blocks:
        Pxx+ = Phi Pxx Phi^T + Q, PEx+ = X Phi^T + GE Q, PEE+ = X AEx^T + Y AEE^T + GE Q GE^T with
        X = AEx Pxx + AEE PEx, Y = AEx PEx^T + AEE PEE."""
        AEx, AEE, GQ, GQG = self._step_matrices(tr_t, tr_1, tr_2)
        X = AEx @ self.Pxx + AEE @ self.PEx
        Y = AEx @ self.PEx.T + AEE @ self.PEE
        self.Pxx = tr_t.propagate_cov(self.Pxx)
        self.PEx = tr_t.right_t(X) + GQ
        PEE = X @ AEx.T + Y @ AEE.T + GQG
        self.PEE = 0.5 * (PEE + PEE.T)
        c = self.c
        mx = self.m[:c.nt]
        mE = AEx @ mx + AEE @ self.m[c.nt:]
        self.m[:c.nt] = tr_t.left(mx[:, None])[:, 0] if np.any(mx) else mx
        self.m[c.nt:] = mE
        if d1 is not None:
            self.m[c.nt:c.nt + c.n1] += d1
            self.m[c.nt + c.n1:] -= c.Tr @ d1
        self.P1 = tr_1.propagate_cov(self.P1)
        self.P2 = tr_2.propagate_cov(self.P2)

    def update(self, a: np.ndarray, KE: np.ndarray, Rt: np.ndarray) -> np.ndarray:
        """zeta+ = zeta - K (a zeta + v), K = [0; KE] (KE (n_E, m)), E[v v^T] = Rt (m, m); returns
        the true residual covariance a P a^T + Rt."""
        nt = self.c.nt
        ax, aE = a[:, :nt], a[:, nt:]
        Ux = self.Pxx @ ax.T + self.PEx.T @ aE.T
        UE = self.PEx @ ax.T + self.PEE @ aE.T
        S = ax @ Ux + aE @ UE + Rt
        self.PEx = self.PEx - KE @ Ux.T
        KU = KE @ UE.T
        PEE = self.PEE - KU - KU.T + KE @ S @ KE.T
        self.PEE = 0.5 * (PEE + PEE.T)
        self.m[nt:] -= KE @ (a @ self.m)
        return S

    def reset(self, idx, cov) -> None:
        """Truth states idx drawn anew: their rows and columns zero, their covariance ``cov``."""
        idx = np.asarray(idx)
        self.Pxx[idx, :] = 0.0
        self.Pxx[:, idx] = 0.0
        self.Pxx[np.ix_(idx, idx)] = cov
        self.PEx[:, idx] = 0.0
        self.m[idx] = 0.0


def _batch_gain(P: np.ndarray, H: np.ndarray, r: np.ndarray):
    """Gain of a vector update with diagonal R = diag(r) (equal to sequential scalar updates)
    and the Joseph-form P+; None when H P H^T + R is not positive definite."""
    S = H @ P @ H.T + np.diag(r)
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        return P, None
    K = np.linalg.solve(L.T, np.linalg.solve(L, H @ P)).T
    IKH = np.eye(len(P)) - K @ H
    Pn = IKH @ P @ IKH.T + (K * r) @ K.T
    return 0.5 * (Pn + Pn.T), K


class _Outputs:
    """The records of a chain covariance analysis at its output times, and its result."""

    def __init__(self, c: _Chain) -> None:
        self.c = c
        K = len(c.prep.output_times)
        self.K = K
        self.st_true = np.zeros((K, c.n2))
        self.st_filt = np.zeros((K, c.n2))
        self.st_mean = np.zeros((K, c.n2))
        self.der: dict = {}
        self.der1: dict = {}
        self.scal_t: list = []
        self.scal_ty: list = []
        self.scal_c: list = []
        self.rs: list = []
        self.rs_t: list = []

    def scalar(self, t: float, name: str, comp: str, s: float, alpha: float) -> None:
        """A scalar update of the second filter: its own and the true residual variance (NaN: none)."""
        self.scal_t.append(t)
        self.scal_ty.append(name)
        self.scal_c.append(comp)
        self.rs.append(np.sqrt(s) if np.isfinite(s) else np.nan)
        self.rs_t.append(np.sqrt(max(alpha, 0.0)) if np.isfinite(alpha) else np.nan)

    def scalars_many(self, times, names: list, comps: list, s: np.ndarray, alpha: np.ndarray) -> None:
        """All scalar updates of the second filter at once, as :meth:`scalar` one by one."""
        ok_s, ok_a = np.isfinite(s), np.isfinite(alpha)
        self.scal_t, self.scal_ty, self.scal_c = list(times), list(names), list(comps)
        self.rs = np.where(ok_s, np.sqrt(np.where(ok_s, np.abs(s), 0.0)), np.nan)
        self.rs_t = np.where(ok_a, np.sqrt(np.maximum(np.where(ok_a, alpha, 0.0), 0.0)), np.nan)

    def record_many(self, ks, times, PEE: np.ndarray, P1: np.ndarray, P2: np.ndarray, mE: np.ndarray) -> None:
        """Outputs ks at ``times`` at once (stacked PEE (k, n_E, n_E), P1, P2, mE (k, n_E)), as
        :meth:`record` one by one (the derived outputs' quadratic forms batched)."""
        c = self.c
        n1 = c.n1
        sl2 = slice(n1, n1 + c.n2)
        Pe2, Pe1, m2 = PEE[:, sl2, sl2], PEE[:, :n1, :n1], mE[:, sl2]
        inv = c.s2.inverse
        self.st_true[ks] = _sig(np.diagonal(Pe2, axis1=1, axis2=2))[:, inv]
        self.st_filt[ks] = _sig(np.diagonal(P2, axis1=1, axis2=2))[:, inv]
        self.st_mean[ks] = m2[:, inv]
        rows2: dict = {}
        rows1: dict = {}
        for q, t in enumerate(times):
            d2, d1 = c.derived(float(t))
            for table, rows in ((rows2, d2), (rows1, d1)):
                for name, unit, row in rows:
                    table.setdefault(name, (unit, []))[1].append((q, row))
        for table, der, P, Pe, mm in ((rows2, self.der, P2, Pe2, m2), (rows1, self.der1, P1, Pe1, mE[:, :n1])):
            for name, (unit, qr) in table.items():
                q = np.array([a for a, _r in qr], dtype=np.int64)
                R = np.array([r for _a, r in qr], dtype=float)
                e = der.setdefault(name, (unit, np.zeros(self.K), np.zeros(self.K), np.zeros(self.K)))
                k = np.asarray(ks)[q]
                e[1][k] = _sig(np.einsum("ki,kij,kj->k", R, Pe[q], R))
                e[2][k] = _sig(np.einsum("ki,kij,kj->k", R, P[q], R))
                e[3][k] = np.einsum("ki,ki->k", R, mm[q])

    def record(self, k: int, t: float, PEE: np.ndarray, P1: np.ndarray, P2: np.ndarray, mE: np.ndarray) -> None:
        """Output k at t from the errors' covariance PEE and mean mE ([e1; e2], internal orders)
        and the filters' own covariances P1, P2."""
        c = self.c
        n1, K = c.n1, self.K
        sl2 = slice(n1, n1 + c.n2)
        Pe2 = PEE[sl2, sl2]
        Pe1 = PEE[:n1, :n1]
        self.st_true[k] = _sig(np.diagonal(Pe2))[c.s2.inverse]
        self.st_filt[k] = _sig(np.diagonal(P2))[c.s2.inverse]
        self.st_mean[k] = mE[sl2][c.s2.inverse]
        d2, d1 = c.derived(t)
        for name, unit, row in d2:
            e = self.der.setdefault(name, (unit, np.zeros(K), np.zeros(K), np.zeros(K)))
            e[1][k] = _sig1(row @ Pe2 @ row)
            e[2][k] = _sig1(row @ P2 @ row)
            e[3][k] = row @ mE[sl2]
        for name, unit, row in d1:
            e = self.der1.setdefault(name, (unit, np.zeros(K), np.zeros(K), np.zeros(K)))
            e[1][k] = _sig1(row @ Pe1 @ row)
            e[2][k] = _sig1(row @ P1 @ row)
            e[3][k] = row @ mE[:n1]

    def result(self, nonpos: int, **kw) -> ChainResult:
        """The :class:`ChainResult` (a warning when some updates met h P h^T + r <= 0)."""
        c = self.c
        names = c.d2.states
        if nonpos:
            import warnings

            from navsofe.estimation.covariance import NonPositiveInnovationWarning

            warnings.warn(f"filter chain: {nonpos} updates with h P h^T + r <= 0", NonPositiveInnovationWarning,
                          stacklevel=4)
        return ChainResult(
            times=c.prep.output_times, state_names=list(names.names), state_units=list(names.units),
            state_groups=list(names.groups), sigma_filter=self.st_filt, sigma_true=self.st_true, mean=self.st_mean,
            derived={n: (u, s, f) for n, (u, s, f, _m) in self.der.items()},
            derived_mean={n: mm for n, (_u, _s, _f, mm) in self.der.items()},
            first_derived=self.der1,
            scalar_times=np.asarray(self.scal_t, float), scalar_types=self.scal_ty, scalar_components=self.scal_c,
            residual_sigma=np.asarray(self.rs, float), residual_sigma_true=np.asarray(self.rs_t, float),
            nonpositive_innovations=nonpos, **kw,
        )


def _covariance(c: _Chain, progress) -> ChainResult:
    pr = c.prep
    p1 = pr.problem
    nt, n1 = c.nt, c.n1
    J = _JointCovariance(c)
    out = _Outputs(c)
    nonpos = 0
    t = p1.t0
    for tev, ev, upd2 in c.events:
        for ts, h in substeps(t, tev, c.step_limit):
            tr_t, tr_1, tr_2 = c.transitions(ts, h)
            J.propagate(tr_t, tr_1, tr_2, c.forcing(ts, h, tr_1.phi()) if c.nominal is not None else None)
        t = tev
        if ev is not None and ev.reset:
            rt, _rf = pr.resets(tev)
            for idx, cov in rt:
                J.reset(idx, cov)
        if ev is not None:
            for i, _comps in ev.updates:
                a_rows, h1_rows, rt, rf = c.first_rows(i, tev)
                J.P1, k1 = _batch_gain(J.P1, h1_rows, rf)
                if k1 is None:
                    nonpos += 1
                    continue
                KE = np.vstack([k1, -c.Tr @ k1])
                J.update(a_rows, KE, np.diag(rt))
        for j, comps in upd2:
            a_rows, h2_rows, rt, rf, _cx, _cr = c.second_rows(j, tev, J.P1)
            meas = c.sec.measurements[j]
            for q in range(a_rows.shape[0]):
                J.P2, k2, s = _joseph(J.P2, h2_rows[q], rf[q])
                comp = comps[q] if q < len(comps) else str(q)
                if k2 is None:
                    nonpos += 1
                    out.scalar(tev, meas.name, comp, np.nan, np.nan)
                    continue
                KE = np.zeros((c.n1 + c.n2, 1))
                KE[n1:, 0] = k2
                S = J.update(a_rows[q:q + 1], KE, np.array([[rt[q]]]))
                out.scalar(tev, meas.name, comp, s, float(S[0, 0]))
        if ev is not None and ev.output is not None:
            out.record(ev.output, tev, J.PEE, J.P1, J.P2, J.m[nt:])
        if progress is not None:
            progress(tev)
    return out.result(nonpos)


@dataclass
class ChainBlockResult:
    """Moments over one block of chain Monte Carlo runs, per aligned dyadic piece of its runs
    (``pieces`` (k, 2): first run, number of runs; :mod:`navsofe.estimation.reduction`).

    ``e_mean`` / ``e_m2`` (k, n_out, n_2): mean and centred second moment of the second
    filter's error (internal order); ``d_*`` (k, n_out, n_d2) and ``d1_*`` (k, n_out, n_d1)
    the same for the derived outputs of the second and first filter. The filters' own sigmas
    (``sigf``, ``d_sigf``, ``d1_sigf``, (n_out, ...)) are the same in every run (nominal gains).
    """

    block: int
    n_runs: int
    e_mean: np.ndarray
    e_m2: np.ndarray
    d_mean: np.ndarray
    d_m2: np.ndarray
    d1_mean: np.ndarray
    d1_m2: np.ndarray
    sigf: np.ndarray
    d_sigf: np.ndarray
    d1_sigf: np.ndarray
    pieces: np.ndarray


def run_chain_montecarlo(chain: FilterChain, runs: int, seed: int = 0, batch: int = 50) -> ChainMonteCarloResult:
    """Monte Carlo of a filter chain: both filters run in every run, ``batch`` runs at a time,
    in this process (``navsofe.run`` farms the same blocks to workers and checkpoints them).

    Parameters
    ----------
    chain : FilterChain
        Truth, first and second filter.
    runs : int
        Number of runs.
    seed : int
        Seed; run r draws from :func:`navsofe.estimation.montecarlo.run_streams` (seed, r) only.
    batch : int
        Runs propagated together (one block); it changes no number of the result.

    Returns
    -------
    ChainMonteCarloResult
        Ensemble mean and std of the second filter's error (states and derived outputs) and of
        the first filter's derived outputs.

    References
    ----------
    Seed §2.6 (Monte Carlo mode of MSOFE) applied to the cascade of §1.2-1.3. Both filters use
    the nominal gains (one gain sequence, as the covariance analysis).
    """
    if runs < 1 or batch < 1:
        raise ValueError("runs and batch must be positive")
    c = _Chain(chain)
    blocks = [run_chain_block(chain, seed, range(a, min(a + batch, runs)), b, c)
              for b, a in enumerate(range(0, runs, batch))]
    return combine_chain_blocks(c, blocks)


def run_chain_block(chain: FilterChain, seed: int, runs: range, block: int = 0,
                    prepared: _Chain | None = None) -> ChainBlockResult:
    """Simulate one block of chain Monte Carlo runs (the executors' block kernel).

    Parameters
    ----------
    chain : FilterChain
        Truth, first and second filter.
    seed : int
        The study's seed.
    runs : range
        The block's runs (their numbers in the study); run r draws from ``run_streams(seed, r)``
        (initial state, process noise, measurement noise, resets).
    block : int
        The block's number.
    prepared : _Chain, optional
        ``prepare_chain(chain)``, to share between blocks.

    Returns
    -------
    ChainBlockResult
        Moments of the block's dyadic pieces of runs.
    """
    from navsofe.estimation.montecarlo import run_streams

    c = prepared or _Chain(chain)
    # a block of one run is simulated twice over (one-row products take other BLAS paths)
    streams = [run_streams(seed, r) for r in (runs if len(runs) > 1 else [runs[0], runs[0]])]
    with blas_single_thread():
        return _mc_block(c, streams, runs, block)


def prepare_chain(chain: FilterChain) -> _Chain:
    """The chain's internal orders, maps, time line and transitions (shared by blocks).

    Parameters
    ----------
    chain : FilterChain
        Truth, first and second filter.

    Returns
    -------
    _Chain
        What :func:`run_chain_block` and :func:`combine_chain_blocks` take.
    """
    return _Chain(chain)


def _normals(streams, i: int, n: int) -> np.ndarray:
    """Standard normals (runs, n) from stream i of every run."""
    return np.stack([s[i].standard_normal(n) for s in streams])


def _rows(X: np.ndarray, M: np.ndarray) -> np.ndarray:
    """X M^T, row by row in one fixed order: a run's numbers must not depend on how many runs
    share its block (BLAS takes other kernels, and other summation orders, for other shapes)."""
    return (X[:, None, :] * M[None, :, :]).sum(axis=-1)


def _draw_noise(tr, xi: np.ndarray) -> np.ndarray:
    """Process noise (runs, n) from standard normals xi, as ``tr.draw_noise`` but row by row
    (:func:`_rows`)."""
    L, S, rest, sd = tr.noise_sqrt()
    w = np.zeros_like(xi)
    w[:, S] = _rows(xi[:, S], L)
    w[:, rest] = xi[:, rest] * sd
    return w


def _propagate_rows(tr, X: np.ndarray) -> np.ndarray:
    """X Phi^T as ``tr.propagate_states`` (coupled block Phi_cc, Phi_cd, diagonal lam), row by
    row (:func:`_rows`)."""
    if not all(hasattr(tr, a) for a in ("nc", "phi_cc", "phi_cd", "lam", "has_cd")):
        return tr.propagate_states(X)
    c = tr.nc
    out = np.empty_like(X)
    out[:, :c] = _rows(X[:, :c], tr.phi_cc)
    if tr.has_cd:
        out[:, :c] += _rows(X[:, c:], tr.phi_cd)
    out[:, c:] = X[:, c:] * tr.lam[None, :]
    return out


def _mc_block(c: _Chain, streams, runs: range, block: int) -> ChainBlockResult:
    from navsofe.estimation.montecarlo import _NoisePlan
    from navsofe.estimation.reduction import dyadic_pieces, piece_moments

    pr = c.prep
    p1 = pr.problem
    B = len(streams)
    nt, n1, n2 = c.nt, c.n1, c.n2
    pieces = dyadic_pieces(runs.start, runs.stop)
    lay = [(s - runs.start, n) for s, n in pieces]
    kp = len(pieces)
    mt, Pt0 = pr.truth_initial()
    L0 = np.linalg.cholesky(Pt0 + 0.0 * np.eye(nt)) if _is_pd(Pt0) else _psd_root(Pt0)
    x = mt + _rows(_normals(streams, 0, nt), L0)
    noise = _NoisePlan(streams, 0, nt)
    x1 = np.zeros((B, n1))
    x2 = np.zeros((B, n2))
    P1f = pr.filter_initial()
    P2f = c.s2.permute(c.d2.initial_covariance())
    K = len(pr.output_times)
    d2_rows, d1_rows = c.derived(p1.t0)
    nd2, nd1 = len(d2_rows), len(d1_rows)
    e_mean, e_m2 = np.zeros((kp, K, n2)), np.zeros((kp, K, n2))
    d_mean, d_m2 = np.zeros((kp, K, nd2)), np.zeros((kp, K, nd2))
    d1_mean, d1_m2 = np.zeros((kp, K, nd1)), np.zeros((kp, K, nd1))
    sigf, d_sigf, d1_sigf = np.zeros((K, n2)), np.zeros((K, nd2)), np.zeros((K, nd1))
    t = p1.t0
    for tev, ev, upd2 in c.events:
        for ts, h in substeps(t, tev, c.step_limit):
            tr_t, tr_1, tr_2 = c.transitions(ts, h)
            w = _draw_noise(tr_t, noise.next_xi())
            x = _propagate_rows(tr_t, x) + w
            x1 = _propagate_rows(tr_1, x1)
            d1 = c.forcing(ts, h, tr_1.phi())
            if d1 is not None:
                x1 -= d1
            x2 = _propagate_rows(tr_2, x2)
            P1f = tr_1.propagate_cov(P1f)
            P2f = tr_2.propagate_cov(P2f)
        t = tev
        if ev is not None and ev.reset:
            rt, _rf = pr.resets(tev)
            for idx, cov in rt:
                idx = np.asarray(idx)
                x[:, idx] = _rows(_normals(streams, 3, len(idx)), _psd_root(np.atleast_2d(cov)))
        if ev is not None:
            for i, _comps in ev.updates:
                Ht, Rt, Hf, Rf = pr.measurement_rows(i, tev)
                Ht, Hf, rt, rf = _whiten(np.atleast_2d(Ht), np.atleast_2d(Hf), Rt, Rf)
                z = _rows(x, Ht) + _normals(streams, 2, Ht.shape[0]) * np.sqrt(rt)
                P1f, k1 = _batch_gain(P1f, Hf, rf)
                if k1 is not None:
                    x1 += _rows(z - _rows(x1, Hf), k1)
        for j, _comps in upd2:
            _a, h2, rt, rf, Cx, Cr = c.second_rows(j, tev, P1f)
            z = _rows(x, Cx) + _rows(x1, Cr) + _normals(streams, 2, h2.shape[0]) * np.sqrt(rt)
            for q in range(h2.shape[0]):
                P2f, k2, _s = _joseph(P2f, h2[q], rf[q])
                if k2 is None:
                    continue
                x2 += np.outer(z[:, q] - _rows(x2, h2[q:q + 1])[:, 0], k2)
        if ev is not None and ev.output is not None:
            k = ev.output
            e1 = _rows(x, c.T1) - x1
            e2 = _rows(x, c.Tx) + _rows(x1, c.Tr) - x2
            e_mean[:, k], e_m2[:, k] = piece_moments(e2, lay)
            sigf[k] = _sig(np.diagonal(P2f))
            d2_rows, d1_rows = c.derived(tev)
            if nd2:
                R2 = np.array([r for _n, _u, r in d2_rows])
                d_mean[:, k], d_m2[:, k] = piece_moments(_rows(e2, R2), lay)
                d_sigf[k] = _sig(np.einsum("ij,jk,ik->i", R2, P2f, R2))
            if nd1:
                R1 = np.array([r for _n, _u, r in d1_rows])
                d1_mean[:, k], d1_m2[:, k] = piece_moments(_rows(e1, R1), lay)
                d1_sigf[k] = _sig(np.einsum("ij,jk,ik->i", R1, P1f, R1))
    return ChainBlockResult(block, len(runs), e_mean, e_m2, d_mean, d_m2, d1_mean, d1_m2, sigf, d_sigf, d1_sigf,
                            np.array(pieces, dtype=np.int64).reshape(-1, 2))


def _is_pd(P) -> bool:
    try:
        np.linalg.cholesky(P)
        return True
    except np.linalg.LinAlgError:
        return False


def _psd_root(P: np.ndarray) -> np.ndarray:
    """L with L L^T = P for symmetric positive semi-definite P."""
    P = np.atleast_2d(P)
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def combine_chain_blocks(c: _Chain, blocks: list[ChainBlockResult]) -> ChainMonteCarloResult:
    """The study's statistics from all its blocks (any order), reduced along the fixed tree over
    the run numbers (:func:`navsofe.estimation.reduction.combine_pieces`): the same bit for bit
    whatever the block size, the workers or where the study resumed.

    Parameters
    ----------
    c : _Chain
        ``prepare_chain(chain)`` (labels, units, derived rows).
    blocks : list of ChainBlockResult
        Every block of the study.

    Returns
    -------
    ChainMonteCarloResult
        Means, standard deviations (ddof = 1) and the filters' own sigmas.
    """
    from navsofe.estimation.reduction import combine_pieces

    blocks = sorted(blocks, key=lambda b: b.block)
    N, q = combine_pieces([(int(s0), int(size), [(b.e_mean[i], b.e_m2[i]), (b.d_mean[i], b.d_m2[i]),
                                                 (b.d1_mean[i], b.d1_m2[i])])
                           for b in blocks for i, (s0, size) in enumerate(b.pieces)])
    den = max(N - 1, 1)
    (em, e2), (dm, d2), (d1m, d12) = q
    b0 = blocks[0]
    inv = c.s2.inverse
    d2_rows, d1_rows = c.derived(c.prep.problem.t0)
    der = {n: (u, dm[:, i], np.sqrt(d2[:, i] / den), b0.d_sigf[:, i]) for i, (n, u, _r) in enumerate(d2_rows)}
    der1 = {n: (u, d1m[:, i], np.sqrt(d12[:, i] / den), b0.d1_sigf[:, i]) for i, (n, u, _r) in enumerate(d1_rows)}
    names = c.d2.states
    return ChainMonteCarloResult(
        times=c.prep.output_times, state_names=list(names.names), state_units=list(names.units),
        state_groups=list(names.groups), n_runs=N, error_mean=em[:, inv], error_std=np.sqrt(e2 / den)[:, inv],
        sigma_filter=b0.sigf[:, inv], derived=der, first_derived=der1,
    )
