"""Error budget: the true error covariance split exactly into the contributions of its sources.

With the filter's gain sequence held fixed, the estimation error is linear in the truth's
initial state x0, the process noise w and the measurement noise v (Maybeck 1979 §6.8;
MSOFE's and ODTBX's error budgets, PSINS ``kfstat``). For independent groups of these inputs
the true covariance is the sum of one covariance per group, each propagated through the same
transitions and the same gains with only its own input switched on:

* ``initial:G``: P_G(t0) = P0 restricted to the truth states of group G (rows and columns),
  no process or measurement noise; a reset of a state of G (a receiver channel changing
  satellite) re-initialises it with its fresh covariance in this contribution;
* ``process:G``: P_G(t0) = 0, Qd_G = the discretisation of Qc restricted to G (Qd is linear in
  Qc, so the Qd_G sum to Qd);
* ``measurement:M``: P_M(t0) = 0, the noise r of every scalar of measurement type M.

Between events every contribution propagates as P <- Phi P Phi^T (+ Qd_G); at an epoch of m
scalar updates with gains k_1..k_m (computed by the filter from its own covariance, exactly as
the nominal covariance run does) the map A = (I - k_m h_m)...(I - k_1 h_1) = I - W H is
applied at once, W's column j being A_m...A_{j+1} k_j:

    P <- (I - W H) P (I - W H)^T + sum_{j in M} r_j W_j W_j^T

(the last term only for the measurement type's own contribution). For a matched filter (the
filter is the truth model) the contributions are the error covariance's; for a mismatched one
each contribution is a joint [x; e] covariance propagated by the equations of
:mod:`navsofe.estimation.covariance`. The sum over the sources equals the total (tests check
1e-9 relative): the groups must not be correlated with each other in P0, Qc or a reset's
covariance (:func:`make_sources` merges the groups that are).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from navsofe.errors import UserError
from navsofe.estimation.discretize import Transition, _psd_sqrt, discretize
from navsofe.estimation.filter_covariance import (
    FilterCovariance,
    TransitionCast,
    reset_filter_covariance,
)
from navsofe.estimation.problem import Prepared, Problem, blas_single_thread, substeps
from navsofe.estimation.whitening import decorrelate_pair

#: The kinds of error source, in the order the budget lists them.
SOURCE_KINDS = ("initial", "process", "measurement")


@dataclass(frozen=True)
class Source:
    """One error source of a budget.

    Parameters
    ----------
    label : str
        ``"<kind>:<group>"``, e.g. ``"initial:ins.gyro_drift"``, ``"measurement:pseudorange"``.
    kind : {"initial", "process", "measurement"}
        Initial conditions (and re-initialisations at resets), process noise, measurement noise.
    states : tuple of int
        Truth states (model order) whose P0 / Qc the source carries (initial, process).
    measurement : str
        The measurement type whose noise it carries (measurement).
    """

    label: str
    kind: str
    states: tuple[int, ...] = ()
    measurement: str = ""

    @property
    def group(self) -> str:
        """The label without its kind."""
        return self.label.split(":", 1)[1]


@dataclass
class BudgetResult:
    """What :func:`run_budget` computed (filter states in model order).

    ``budget`` (time, n_f, source): each source's contribution to the true error variance of
    every filter state; ``derived``: name -> (unit, (time, source) contributions);
    ``sigma_true`` / ``sigma_filter`` (time, n_f) and ``derived_sigma``: name -> (unit,
    true sigma, filter sigma) of the nominal run computed in the same pass (the true
    covariance is propagated as one more member with every source on).
    """

    times: np.ndarray
    sources: list[Source]
    state_names: list[str]
    state_units: list[str]
    state_groups: list[str]
    budget: np.ndarray
    derived: dict[str, tuple[str, np.ndarray]]
    sigma_true: np.ndarray
    sigma_filter: np.ndarray
    derived_sigma: dict[str, tuple[str, np.ndarray, np.ndarray]]
    scalar_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    scalar_types: list[str] = field(default_factory=list)
    scalar_components: list[str] = field(default_factory=list)
    nonpositive_innovations: int = 0


# ----- sources ---------------------------------------------------------------------------

def _merge(labels: list[str], coupling: np.ndarray, active: np.ndarray) -> dict[str, list[int]]:
    """Groups of states by label, merging the labels that ``coupling`` (n, n bool) links."""
    parent = {lab: lab for lab in labels}

    def find(a: str) -> str:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, j in zip(*np.nonzero(coupling), strict=True):
        a, b = find(labels[i]), find(labels[j])
        if a != b:
            parent[max(a, b)] = min(a, b)
    members: dict[str, list[str]] = {}
    for lab in dict.fromkeys(labels):
        members.setdefault(find(lab), []).append(lab)
    out: dict[str, list[int]] = {}
    for root, labs in members.items():
        idx = [i for i, lab in enumerate(labels) if find(lab) == root and active[i]]
        if idx:
            out["+".join(labs)] = idx
    return out


def make_sources(problem: Problem, initial_labels: list[str], process_labels: list[str]) -> list[Source]:
    """The sources of a budget from per-truth-state group labels.

    Parameters
    ----------
    problem : Problem
        The problem (its truth P0, Qc along the run, resets and measurement names are read).
    initial_labels, process_labels : list of str
        For every truth state (model order): the group of its initial error and of its
        process noise.

    Returns
    -------
    list of Source
        ``initial:G`` for each group with a nonzero P0 or reset covariance, ``process:G`` for
        each group with nonzero Qc at one of 13 times spread over the run, ``measurement:M``
        for each processed measurement type. Groups correlated in P0, a reset covariance or
        Qc are merged into one source labelled ``a+b``.
    """
    dyn = problem.truth.dynamics
    n = len(dyn.states)
    if len(initial_labels) != n or len(process_labels) != n:
        raise ValueError(f"need one initial and one process group label per truth state ({n})")
    P0 = np.asarray(dyn.initial_covariance(), dtype=float)
    c0 = P0 != 0
    active0 = np.diagonal(c0).copy()
    for t in dyn.reset_times():
        if problem.t0 < t <= problem.t_end:
            for idx, cov in dyn.reset(t):
                idx = np.asarray(idx)
                c0[np.ix_(idx, idx)] |= np.asarray(cov) != 0
                active0[idx] |= np.diagonal(np.asarray(cov)) != 0
    cq = np.zeros((n, n), dtype=bool)
    for t in np.linspace(problem.t0, problem.t_end, 13):
        cq |= np.asarray(dyn.matrices(float(t))[1]) != 0
    sources = [Source(f"initial:{g}", "initial", tuple(idx)) for g, idx in _merge(initial_labels, c0, active0).items()]
    sources += [Source(f"process:{g}", "process", tuple(idx))
                for g, idx in _merge(process_labels, cq, np.diagonal(cq).copy()).items()]
    sources += [Source(f"measurement:{mt.name}", "measurement", measurement=mt.name)
                for mt, _mf in problem.active_measurements()]
    return sources


# ----- batched products on (members, n, k) stacks ----------------------------------------

def _left(tr: Transition, X: np.ndarray) -> np.ndarray:
    """Phi @ X for a stack X (B, n, k)."""
    c = tr.nc
    out = np.empty_like(X)
    out[:, :c] = np.matmul(tr.phi_cc, X[:, :c])
    if tr.has_cd:
        out[:, :c] += np.matmul(tr.phi_cd, X[:, c:])
    out[:, c:] = tr.lam[None, :, None] * X[:, c:]
    return out


def _right_t(tr: Transition, X: np.ndarray) -> np.ndarray:
    """X @ Phi^T for a stack X (B, k, n)."""
    return np.swapaxes(_left(tr, np.swapaxes(X, 1, 2)), 1, 2)


class _SourceNoise:
    """Qd of each process source for the current truth transition (internal order, dense),
    recomputed when the transition's Qd changes (the transition object keeps its Qd arrays
    when only noise-free drivers change, so their identity is the key)."""

    def __init__(self, prep: Prepared, sources: list[Source]) -> None:
        self.prep = prep
        n = prep.nt
        inv = prep.st.inverse
        self.masks = []
        for s in sources:
            m = np.zeros(n, dtype=bool)
            m[list(s.states)] = True  # model order
            self.masks.append(m)
        self._key = None
        self._keep = None
        self.qd: np.ndarray | None = None
        self._inv = inv

    def __call__(self, tr: Transition, ts: float, h: float) -> np.ndarray:
        key = (id(tr.qd_cc), id(tr.qd_cd), id(tr.qd_dd), round(h, 12))
        if key != self._key:
            dyn = self.prep.problem.truth.dynamics
            _F, Qc = dyn.matrices(ts + 0.5 * h)
            F = _F
            Qc = np.asarray(Qc)
            covered = np.zeros(Qc.shape, dtype=bool)
            out = np.empty((len(self.masks), *Qc.shape))
            for j, m in enumerate(self.masks):
                mm = np.outer(m, m)
                covered |= mm
                out[j] = discretize(F, np.where(mm, Qc, 0.0), h, self.prep.st).qd()
            if np.any(Qc[~covered] != 0):
                raise RuntimeError("process noise outside every process source (Qc couples groups or a "
                                   "group's noise appeared after the start): declare the groups together")
            self.qd = out
            self._key = key
            self._keep = (tr.qd_cc, tr.qd_cd, tr.qd_dd)
        return self.qd


# ----- the pass --------------------------------------------------------------------------

def run_budget(problem: Problem, sources: list[Source], progress=None) -> BudgetResult:
    """Split the true error covariance of ``problem`` into the contributions of ``sources``.

    Parameters
    ----------
    problem : Problem
        Truth, filter design and time line (as for
        :func:`~navsofe.estimation.covariance.run_covariance`).
    sources : list of Source
        Independent groups of initial conditions, process noise and measurement noise
        (:func:`make_sources`); together they must cover every input of the truth.
    progress : callable, optional
        Called with the current time [s].

    Returns
    -------
    BudgetResult
        Per source and output time, the contribution to the true variance of every filter
        state and derived output; the nominal true and filter sigmas of the same pass.

    Notes
    -----
    One pass: the contributions are a stack propagated together through the transitions
    and gains of the nominal run (the filter's covariance is propagated and updated exactly
    as on the event loop of :func:`~navsofe.estimation.covariance.run_covariance`, Bierman or
    Joseph per ``update``). Every scalar is taken as accepted, as in covariance analysis.

    References
    ----------
    Maybeck (1979) §6.8 (true error covariance of a fixed-gain filter); the "sandpile" error
    budgets of NASA ODTBX (``lincov_kf``); seed §2.6 (MSOFE).
    """
    labels = [s.label for s in sources]
    if len(set(labels)) != len(labels):
        raise ValueError(f"duplicate source labels: {sorted({x for x in labels if labels.count(x) > 1})}")
    with blas_single_thread():
        prep = Prepared(problem)
        if problem.initial is not None:
            raise ValueError("an error budget starts from the models' P0 (a restart has no split of its covariance)")
        if prep.matched:
            res = _fused(problem, prep, sources, progress)
            return res if res is not None else _matched(problem, prep, sources, progress)
        return _joint(problem, prep, sources, progress)


def _initial_stack(prep: Prepared, sources: list[Source]) -> np.ndarray:
    """P_s(t0) (S, n_t, n_t), internal truth order: P0 on each initial source's block."""
    _, P0 = prep.truth_initial()
    inv = prep.st.inverse
    out = np.zeros((len(sources), prep.nt, prep.nt))
    for j, s in enumerate(sources):
        if s.kind == "initial":
            idx = inv[list(s.states)]
            out[j][np.ix_(idx, idx)] = P0[np.ix_(idx, idx)]
    return out


def _owners(prep: Prepared, sources: list[Source]) -> np.ndarray:
    """Internal truth index -> position of the initial source owning it (-1: none)."""
    own = np.full(prep.nt, -1)
    for j, s in enumerate(sources):
        if s.kind == "initial":
            own[prep.st.inverse[list(s.states)]] = j
    return own


def _outputs(prep, t, k, P_src, Pe_true, Pf, out):
    """Record output k: the contributions' diagonals and derived rows, the nominal sigmas."""
    budget, derived, sig_t, sig_f, dsig = out
    inv_f = prep.sf.inverse
    budget[k] = np.diagonal(P_src, axis1=1, axis2=2)[:, inv_f].T
    sig_t[k] = np.sqrt(np.clip(np.diagonal(Pe_true), 0.0, None))[inv_f]
    sig_f[k] = np.sqrt(np.clip(np.diagonal(Pf), 0.0, None))[inv_f]
    rows = prep.derived_rows(t)
    if rows:
        R = np.array([r for _n, _u, r in rows])  # (q, n)
        Y = np.matmul(P_src, R.T)  # (S, n, q)
        contrib = np.einsum("qi,siq->sq", R, Y)
        for q, (name, _unit, row) in enumerate(rows):
            derived[name][1][k] = contrib[:, q]
            dsig[name][1][k] = np.sqrt(max(float(row @ Pe_true @ row), 0.0))
            dsig[name][2][k] = np.sqrt(max(float(row @ Pf @ row), 0.0))


def _alloc(prep: Prepared, S: int, problem: Problem):
    n_out = len(prep.output_times)
    nf = prep.nf
    rows = prep.derived_rows(problem.t0)
    budget = np.zeros((n_out, nf, S))
    derived = {name: (unit, np.zeros((n_out, S))) for name, unit, _ in rows}
    dsig = {name: (unit, np.zeros(n_out), np.zeros(n_out)) for name, unit, _ in rows}
    return budget, derived, np.zeros((n_out, nf)), np.zeros((n_out, nf)), dsig


def _result(prep, sources, out, nonpositive) -> BudgetResult:
    budget, derived, sig_t, sig_f, dsig = out
    lab = prep.result_labels()
    return BudgetResult(times=prep.output_times, sources=list(sources), budget=budget, derived=derived,
                        sigma_true=sig_t, sigma_filter=sig_f, derived_sigma=dsig,
                        nonpositive_innovations=nonpositive, **lab)


def _epoch_rows(prep: Prepared, ev, t: float, cache: dict | None = None):
    """The epoch's scalars: (truth row, truth r, filter row, filter r, measurement name) each
    (the whitened rows of a constant measurement are kept in ``cache``)."""
    rows = []
    for i, comps in ev.updates:
        out = prep.measurement_rows(i, t)
        hit = cache.get(i) if cache is not None else None
        if hit is not None and hit[0] is out:
            white = hit[1]
        else:
            name = prep.pairs[i][0].name
            Ht, rt_vec, Hf, rf_vec = decorrelate_pair(*out, name)
            white = [(Ht[j], float(rt_vec[j]), Hf[j], float(rf_vec[j]), name) for j in range(Ht.shape[0])]
            if cache is not None and prep._rows_cache.get(i) is out:
                cache[i] = (out, white)
        rows.extend(white[:len(comps)])
    return rows


def _initial_factor(prep: Prepared, sources: list[Source]) -> tuple[np.ndarray, np.ndarray]:
    """X (n_t, q) with X X^T = P0 and each column in one initial source (its position in
    ``col``): a square root of each source's P0 block, internal truth order."""
    _, P0 = prep.truth_initial()
    inv = prep.st.inverse
    cols, col = [], []
    for j, s in enumerate(sources):
        if s.kind != "initial":
            continue
        idx = inv[list(s.states)]
        L = _psd_sqrt(P0[np.ix_(idx, idx)])
        for c in range(L.shape[1]):
            if np.any(L[:, c] != 0):
                x = np.zeros(prep.nt)
                x[idx] = L[:, c]
                cols.append(x)
                col.append(j)
    X = np.array(cols).T if cols else np.zeros((prep.nt, 0))
    return X, np.array(col, dtype=int)


@dataclass
class _Gains:
    """The nominal run's gains (n_sc, n) in internal order, its sigmas at the outputs."""

    K: np.ndarray
    sig: np.ndarray  # (n_out, n) internal order
    dsig: np.ndarray  # (n_out, q)
    nonpositive: int
    steps: list  # per event: (start, length, transition) of its propagation steps


def _compiled_gains(problem: Problem, prep: Prepared) -> _Gains | None:
    """The gains of the nominal run on path "ud-carried" (:mod:`._budget_kernels`), the same
    arithmetic as ``navsofe run``; None when that path does not run this problem (no numba,
    ``update = "joseph"``, single precision, or U-D factors that leave the floating-point
    range): the pass then runs the filter on the event loop."""
    from navsofe.estimation import _kernels

    design = problem.filter
    if not (_kernels.HAVE_NUMBA and design.update == "ud" and design.dtype == np.float64 and prep.matched):
        return None
    from navsofe.estimation import _budget_kernels as kernels
    from navsofe.estimation.compiled_covariance import CHUNK_EVENTS, _Chunk, _State, kernel_order

    nf, c = prep.nf, prep.sf.nc
    q = kernel_order(prep)
    qinv = np.empty_like(q)
    qinv[q] = np.arange(len(q))
    state = _State(prep.filter_initial()[np.ix_(q, q)], c, True, np.float64)
    n_out = len(prep.output_times)
    sig = np.zeros((n_out, nf))
    nder = len(prep.derived_rows(problem.t0))
    dsig = np.zeros((n_out, nder))
    drows = np.zeros((n_out, nder, nf))
    K = np.zeros((len(prep.scalars), nf))
    chunk = _Chunk(np.float64, c, q[c:] - c)
    counter = {"isc": 0, "bad": 0}
    rows_cache: dict[int, tuple] = {}

    def flush() -> bool:
        if chunk.n_events:
            ev = chunk.event_arrays(nf)
            tables = chunk.tables_arrays(ud=True)
            if tables is None:
                return False
            counter["bad"] += kernels.ud_gains(state.L, state.d, c, ev[0], ev[1], *tables, *ev[2:], drows, sig, dsig,
                                               K, chunk.sc_offset)
            if not state.sound():
                return False
            chunk.reset()
        chunk.sc_offset = counter["isc"]
        return True

    t = problem.t0
    steps = []  # the truth transitions of every event, for the contributions' pass
    for ev in prep.events:
        ev_steps = []
        for ts, h in substeps(t, ev.time, prep.step_limit):
            tr = prep.transitions(ts, h)[1]
            chunk.add_transition(tr)
            ev_steps.append((ts, h, tr))
        steps.append(ev_steps)
        if ev.reset:
            chunk.end_event(-1)
            if not flush():
                return None
            rf = [(qinv[np.asarray(idx)], cov) for idx, cov in prep.resets(ev.time)[1]]
            state.set(reset_filter_covariance(state.covariance(), rf))
        t = ev.time
        for i, comps in ev.updates:
            if i not in rows_cache or prep._rows_cache.get(i) is not rows_cache[i][0]:
                out = prep.measurement_rows(i, t)
                _, _, Hs, rs = decorrelate_pair(*out, prep.pairs[i][0].name)
                rows_cache[i] = (out, np.asarray(Hs, dtype=float)[:, q], np.asarray(rs, dtype=float))
            _, Hs, rs = rows_cache[i]
            for j in range(len(comps)):
                chunk.add_scalar(Hs[j], rs[j])
                counter["isc"] += 1
        if ev.output is not None:
            for j, (_n, _u, row) in enumerate(prep.derived_rows(t)):
                drows[ev.output, j] = np.asarray(row)[q]
        chunk.end_event(-1 if ev.output is None else ev.output)
        if (chunk.n_events >= CHUNK_EVENTS or chunk.n_tables >= CHUNK_EVENTS) and not flush():
            return None
    if not flush():
        return None
    Ki = np.empty_like(K)
    Ki[:, q] = K
    si = np.empty_like(sig)
    si[:, q] = sig
    return _Gains(Ki, si, dsig, counter["bad"], steps)


class _ChunkSources:
    """Per transition table of a compiled chunk: the Markov states (lam != 1, kernel order of
    the diagonal states) and each process member's Qd on its support (kernel order)."""

    def __init__(self, noise: _SourceNoise | None, q: np.ndarray, dperm: np.ndarray) -> None:
        self.noise, self.q, self.dperm = noise, q, dperm
        self._key = None
        self._val = None

    def _member_noise(self, tr: Transition, ts: float, h: float):
        """(supports, blocks) of every process member for this transition, computed once per
        distinct Qd (the transitions of a time-varying model share it between noise changes)."""
        qd = self.noise(tr, ts, h)
        if qd is not self._key:
            qk = qd[:, self.q][:, :, self.q]
            sup = [np.flatnonzero(np.any(x != 0, axis=1)) for x in qk]
            self._key, self._val = qd, (sup, [x[np.ix_(i, i)] for x, i in zip(qk, sup, strict=True)])
        return self._val

    def arrays(self, tables: list, first: list) -> tuple:
        K = max(len(tables), 1)
        if not tables:  # a chunk of updates only (after a reset): no transition to apply
            return (np.zeros((1, 1), dtype=np.int64), np.zeros(1, dtype=np.int64), np.zeros((1, 0, 1), dtype=np.int64),
                    np.zeros((1, 0), dtype=np.int64), np.zeros((1, 0, 1, 1)))
        lam = np.array([tr.lam for tr in tables], dtype=float).reshape(len(tables), -1)[:, self.dperm]
        marks = lam != 1.0
        nmk = marks.sum(axis=1).astype(np.int64)
        markov = np.zeros((K, max(int(nmk.max()) if len(nmk) else 0, 1)), dtype=np.int64)
        for k in range(len(tables)):
            markov[k, :nmk[k]] = np.flatnonzero(marks[k])
        if self.noise is None:
            return markov, nmk, np.zeros((K, 0, 1), dtype=np.int64), np.zeros((K, 0), dtype=np.int64), \
                np.zeros((K, 0, 1, 1))
        per = [self._member_noise(tr, ts, h) for tr, (ts, h) in zip(tables, first, strict=True)]
        distinct = {id(x): x for x in per}
        npr = len(per[0][0])
        ms = max([len(i) for sup, _b in distinct.values() for i in sup] + [1])
        packed = {}
        for key, (sup, blocks) in distinct.items():
            qsup = np.zeros((npr, ms), dtype=np.int64)
            qn = np.zeros(npr, dtype=np.int64)
            qblk = np.zeros((npr, ms, ms))
            for b, (idx, blk) in enumerate(zip(sup, blocks, strict=True)):
                qsup[b, :len(idx)] = idx
                qn[b] = len(idx)
                qblk[b, :len(idx), :len(idx)] = blk
            packed[key] = (qsup, qn, qblk)
        which = [id(x) for x in per]
        return (markov, nmk, np.ascontiguousarray([packed[w][0] for w in which]),
                np.ascontiguousarray([packed[w][1] for w in which]), np.ascontiguousarray([packed[w][2] for w in which]))


def _fused(problem: Problem, prep: Prepared, sources: list[Source], progress) -> BudgetResult | None:
    """Matched filter on path "ud-carried": the whole pass compiled (:func:`._budget_kernels.budget_events`),
    chunk by chunk: the nominal U-D run computes each scalar's gain and, in the same call, the
    initial sources' factor X and the stack of the other contributions go through the same
    transition and the epoch's composite gain (the equations of :func:`_matched`, in the
    kernels' state order). None where that path does not run the problem (as
    :func:`_compiled_gains`): the caller then runs :func:`_matched`."""
    from navsofe.estimation import _kernels

    design = problem.filter
    if not (_kernels.HAVE_NUMBA and design.update == "ud" and design.dtype == np.float64 and prep.matched):
        return None
    from navsofe.estimation import _budget_kernels as kernels
    from navsofe.estimation.compiled_covariance import CHUNK_EVENTS, _Chunk, _State, kernel_order

    S = len(sources)
    n, nf, c = prep.nt, prep.nf, prep.sf.nc
    q = kernel_order(prep)
    qinv = np.empty_like(q)
    qinv[q] = np.arange(len(q))
    state = _State(prep.filter_initial()[np.ix_(q, q)], c, True, np.float64)
    X, col = _initial_factor(prep, sources)
    X = np.ascontiguousarray(X[q])
    col = col.astype(np.int64)
    order = [j for j, s in enumerate(sources) if s.kind == "process"]
    npr = len(order)
    order += [j for j, s in enumerate(sources) if s.kind == "measurement"]
    cov_src = np.array(order, dtype=np.int64)
    member = {int(j): i for i, j in enumerate(cov_src)}
    meas_member = {s.measurement: member[j] for j, s in enumerate(sources) if s.kind == "measurement"}
    C = np.zeros((len(cov_src), n, n))
    owner = _owners(prep, sources)
    n_out = len(prep.output_times)
    rows0 = prep.derived_rows(problem.t0)
    nder = len(rows0)
    sig = np.zeros((n_out, nf))
    dsig = np.zeros((n_out, nder))
    drows = np.zeros((n_out, nder, nf))
    budget = np.zeros((n_out, n, S))
    derived = np.zeros((n_out, nder, S))
    chunk = _Chunk(np.float64, c, q[c:] - c)
    extra = _ChunkSources(_SourceNoise(prep, [sources[j] for j in cov_src[:npr]]) if npr else None, q, q[c:] - c)
    first: dict[int, tuple[float, float]] = {}
    owners: list[int] = []
    counter = {"isc": 0, "bad": 0}
    rows_cache: dict[int, tuple] = {}
    X_box = [X]

    def flush(t_now: float) -> bool:
        if chunk.n_events:
            ev = chunk.event_arrays(nf)
            tables = chunk.tables_arrays(ud=True)
            if tables is None:
                return False
            more = extra.arrays(chunk.tables, [first[id(tr)] for tr in chunk.tables])
            counter["bad"] += kernels.budget_events(
                state.L, state.d, c, ev[0], ev[1], *tables, *ev[2:], drows, sig, dsig, *more,
                X_box[0], col_box[0], C, cov_src, npr, np.array(owners, dtype=np.int64), budget, derived)
            if not state.sound():
                return False
            chunk.reset()
            first.clear()
            owners.clear()
            if progress is not None:
                progress(t_now)
        chunk.sc_offset = counter["isc"]
        return True

    col_box = [col]
    t = problem.t0
    for ev in prep.events:
        for ts, h in substeps(t, ev.time, prep.step_limit):
            tr = prep.transitions(ts, h)[1]
            chunk.add_transition(tr)
            first.setdefault(id(tr), (ts, h))
        if ev.reset:
            chunk.end_event(-1)
            if not flush(ev.time):
                return None
            rt, rf = prep.resets(ev.time)
            state.set(reset_filter_covariance(state.covariance(), [(qinv[np.asarray(i)], cv) for i, cv in rf]))
            X = X_box[0]
            for idx, cov in rt:
                idx = np.asarray(idx)
                cov = np.asarray(cov)
                k = qinv[idx]
                C[:, k, :] = 0.0
                C[:, :, k] = 0.0
                X[k, :] = 0.0
                for j, sel in _owned_reset_blocks(owner[idx], cov):
                    X, col_box[0] = _extend_initial_factor(X, col_box[0], k[sel], j, cov[np.ix_(sel, sel)])
            X_box[0] = np.ascontiguousarray(X)
        t = ev.time
        for i, comps in ev.updates:
            if i not in rows_cache or prep._rows_cache.get(i) is not rows_cache[i][0]:
                out = prep.measurement_rows(i, t)
                _, _, Hs, rs = decorrelate_pair(*out, prep.pairs[i][0].name)
                rows_cache[i] = (out, np.asarray(Hs, dtype=float)[:, q], np.asarray(rs, dtype=float))
            _, Hs, rs = rows_cache[i]
            mb = meas_member[prep.pairs[i][0].name]
            for j in range(len(comps)):
                chunk.add_scalar(Hs[j], rs[j])
                owners.append(mb)
                counter["isc"] += 1
        if ev.output is not None:
            for j, (_n, _u, row) in enumerate(prep.derived_rows(t)):
                drows[ev.output, j] = np.asarray(row)[q]
        chunk.end_event(-1 if ev.output is None else ev.output)
        if (chunk.n_events >= CHUNK_EVENTS or chunk.n_tables >= CHUNK_EVENTS) and not flush(t):
            return None
    if not flush(t):
        return None
    inv = prep.sf.inverse
    to_model = qinv[inv]  # model index -> kernel position
    sig_m = sig[:, to_model]
    dsig_out = {name: (unit, dsig[:, k], dsig[:, k]) for k, (name, unit, _r) in enumerate(rows0)}
    der = {name: (unit, derived[:, k, :]) for k, (name, unit, _r) in enumerate(rows0)}
    out = (budget[:, to_model, :], der, sig_m, sig_m.copy(), dsig_out)
    return _result(prep, sources, out, counter["bad"])


def _matched(problem: Problem, prep: Prepared, sources: list[Source], progress) -> BudgetResult:
    """Matched filter: e = x - x_hat. The initial sources travel as one square-root factor X
    (e = X xi, xi ~ N(0, I): X <- Phi X, X <- A X), which keeps the digits that a 1e14
    initial variance would cost a covariance; the process and measurement sources as a stack
    of covariances C[i, member, j] (one matrix product per operation over the whole stack).
    The gains are the nominal run's (:func:`_compiled_gains`, or the event loop's filter)."""
    design = problem.filter
    S = len(sources)
    n = prep.nt
    X, col = _initial_factor(prep, sources)
    order = [j for j, s in enumerate(sources) if s.kind == "process"]
    order += [j for j, s in enumerate(sources) if s.kind == "measurement"]
    cov_src = np.array(order, dtype=int)  # member -> source
    member = {int(j): i for i, j in enumerate(cov_src)}
    nb = len(cov_src)
    npr = sum(1 for s in sources if s.kind == "process")  # the process members come first
    C = np.zeros((n, nb, n))
    gains = _compiled_gains(problem, prep)
    filt = None
    if gains is None:
        filt = FilterCovariance(prep.filter_initial(), design.update, design.dtype)
    ftrans = TransitionCast(design.dtype)
    noise = _SourceNoise(prep, [sources[j] for j in cov_src[:npr]])
    meas_member = {s.measurement: member[j] for j, s in enumerate(sources) if s.kind == "measurement"}
    owner = _owners(prep, sources)
    out = _alloc(prep, S, problem)
    onehot = np.zeros((0, S))
    isc = 0
    t = problem.t0
    rows_cache: dict = {}
    for e, ev in enumerate(prep.events):
        if gains is not None:
            steps = [(ts, h, tr, tr) for ts, h, tr in gains.steps[e]]
        else:
            steps = [(ts, h, *prep.transitions(ts, h)) for ts, h in substeps(t, ev.time, prep.step_limit)]
        for ts, h, tr_t, tr_f in steps:
            if filt is not None:
                filt.P = ftrans(tr_f).propagate_cov(filt.P)
            X = tr_t.left(X)
            _propagate_stack(tr_t, C, noise(tr_t, ts, h) if npr else None, npr)
        t = ev.time
        if progress is not None:
            progress(t)
        if ev.reset:
            rt, rf = prep.resets(t)
            if filt is not None:
                filt.P = reset_filter_covariance(filt.P, rf)
            for idx, cov in rt:
                idx = np.asarray(idx)
                cov = np.asarray(cov)
                C[idx, :, :] = 0.0
                C[:, :, idx] = 0.0
                X[idx, :] = 0.0
                for j, sel in _owned_reset_blocks(owner[idx], cov):
                    X, col = _extend_initial_factor(X, col, idx[sel], j, cov[np.ix_(sel, sel)])
        if ev.updates:
            rows = _epoch_rows(prep, ev, t, rows_cache)
            m = len(rows)
            if filt is None:
                ks = list(gains.K[isc:isc + m])
            else:
                ks = []
                filt.begin_epoch()
                for _ht, _rt, hf, rf, _name in rows:
                    k, _s = filt.update(hf, rf)
                    ks.append(np.asarray(k, dtype=float))
                filt.end_epoch()
            isc += m
            H = np.array([r[2] for r in rows], dtype=float)
            W = _composite_gain(ks, H)
            X = X - W @ (H @ X)
            _update_stack(C, W, H, [r[1] for r in rows], [meas_member[r[4]] for r in rows])
        if ev.output is not None:
            if onehot.shape[0] != len(col):
                onehot = np.zeros((len(col), S))
                onehot[np.arange(len(col)), col] = 1.0
            if filt is not None:
                Pf = np.asarray(filt.P, dtype=float)
                sig = np.sqrt(np.clip(np.diagonal(Pf), 0.0, None))
                dsig = [np.sqrt(max(float(r @ Pf @ r), 0.0)) for _n, _u, r in prep.derived_rows(t)]
            else:
                sig, dsig = gains.sig[ev.output], gains.dsig[ev.output]
            _outputs_matched(prep, t, ev.output, X, onehot, C, cov_src, sig, dsig, out)
    return _result(prep, sources, out, filt.nonpositive if filt is not None else gains.nonpositive)


def _propagate_stack(tr: Transition, C: np.ndarray, qd: np.ndarray | None, npr: int) -> None:
    """C[:, b, :] <- Phi C[:, b, :] Phi^T, plus qd[b] for the first ``npr`` members (compiled
    kernel :func:`._budget_kernels.propagate_stack`, or the NumPy form)."""
    from navsofe.estimation import _kernels

    if _kernels.HAVE_NUMBA and C.shape[1]:
        from navsofe.estimation import _budget_kernels as kernels

        tab = getattr(tr, "_budget_tables", None)
        if tab is None:
            drv = np.flatnonzero(np.any(tr.phi_cd != 0, axis=0)).astype(np.int64)
            markov = np.flatnonzero(tr.lam != 1.0).astype(np.int64)
            tab = tr._budget_tables = (np.ascontiguousarray(tr.phi_cc), np.ascontiguousarray(tr.phi_cd[:, drv]),
                                       drv, np.ascontiguousarray(tr.lam), markov)
        if qd is None:
            qd, qsup, qn = np.zeros((0, 0, 0)), np.zeros((0, 0), dtype=np.int64), np.zeros(0, dtype=np.int64)
        else:
            qsup, qn = _support(qd)
        kernels.propagate_stack(C, tr.nc, *tab, qd, qsup, qn, npr)
        return
    _propagate_stack_numpy(tr, C)
    if npr:
        C[:, :npr, :] += np.transpose(qd, (1, 0, 2))


_SUPPORT: dict[int, tuple] = {}


def _support(qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a stack of Qd (P, n, n): the states where each is nonzero, padded (P, n), and counts."""
    hit = _SUPPORT.get(id(qd))
    if hit is not None and hit[0] is qd:
        return hit[1], hit[2]
    nz = np.any(qd != 0, axis=2)
    qn = nz.sum(axis=1).astype(np.int64)
    qsup = np.zeros(nz.shape, dtype=np.int64)
    for b in range(nz.shape[0]):
        idx = np.flatnonzero(nz[b])
        qsup[b, :len(idx)] = idx
    _SUPPORT.clear()
    _SUPPORT[id(qd)] = (qd, qsup, qn)
    return qsup, qn


def _update_stack(C: np.ndarray, W: np.ndarray, H: np.ndarray, rs, owners) -> None:
    """One epoch of fixed-gain updates on the stack (compiled :func:`._budget_kernels.update_stack`
    or :func:`_update_stack_numpy`); ``owners[j]``: the member that scalar j's noise goes to."""
    from navsofe.estimation import _kernels

    if _kernels.HAVE_NUMBA and C.shape[1]:
        from navsofe.estimation import _budget_kernels as kernels

        kernels.update_stack(C, np.ascontiguousarray(W), np.ascontiguousarray(H), np.asarray(rs, dtype=float),
                             np.asarray(owners, dtype=np.int64))
        return
    _update_stack_numpy(C, W, H, rs, owners)


def _propagate_stack_numpy(tr: Transition, C: np.ndarray) -> None:
    """C[:, b, :] <- Phi C[:, b, :] Phi^T for every member b, block by block, in place.

    With Phi_c = [Phi_cc, Phi_cd] (the coupled rows), R = Phi_c P is one matrix product over
    the stack laid out as (n, B n); P'_cc = R Phi_c^T, P'_cd = R_d diag(lam),
    P'_dd = P_dd * (lam lam^T).
    """
    tr._prepare()
    n, B, _ = C.shape
    c = tr.nc
    if c:
        R = (tr._phi_c @ C.reshape(n, B * n)).reshape(c, B, n)
        pcc = (R.reshape(c * B, n) @ tr._phi_c.T).reshape(c, B, c)
        pcd = R[:, :, c:] * tr.lam
    C[c:, :, c:] *= tr._lamlam[:, None, :]
    if c:
        C[:c, :, :c] = 0.5 * (pcc + np.transpose(pcc, (2, 1, 0)))
        C[:c, :, c:] = pcd
        C[c:, :, :c] = np.transpose(pcd, (2, 1, 0))


def _update_stack_numpy(C: np.ndarray, W: np.ndarray, H: np.ndarray, rs, owners) -> None:
    """One epoch of fixed-gain scalar updates on every member of C (n, B, n), in place.

    With A = I - W H (:func:`_composite_gain`), A P A^T = P - W Z^T - Z W^T where
    Z = P H^T - W (H P H^T) / 2; the noise of scalar j, r_j W_j W_j^T, goes to the member
    ``owners[j]``. Each product is one matrix product over the stack.
    """
    n, B, _ = C.shape
    m = H.shape[0]
    Y = (C.reshape(n * B, n) @ H.T).reshape(n, B, m)  # P H^T
    M = H @ Y.reshape(n, B * m)  # (m, B m): H P H^T
    Z = Y - 0.5 * (W @ M).reshape(n, B, m)
    G1 = Z.reshape(n * B, m) @ W.T  # Z W^T, (n B, n)
    Zt = np.ascontiguousarray(np.transpose(Z, (2, 1, 0))).reshape(m, B * n)
    G2 = W @ Zt  # W Z^T, (n, B n)
    Cf = C.reshape(n, B * n)
    Cf -= G1.reshape(n, B * n)
    Cf -= G2
    for j in range(m):
        if owners[j] >= 0:
            C[:, owners[j], :] += rs[j] * np.outer(W[:, j], W[:, j])


def _outputs_matched(prep, t, k, X, onehot, C, cov_src, sig, dsig, out):
    """Record output k of the matched pass; ``sig`` (internal order) and ``dsig`` are the
    nominal filter's sigmas (the true ones, the filter being matched)."""
    budget, derived, sig_t, sig_f, dsig_out = out
    inv = prep.sf.inverse
    n = C.shape[0]
    b = (X * X) @ onehot  # (n, S)
    diag = np.arange(n)
    b[:, cov_src] = C[diag, :, diag]
    budget[k] = b[inv]
    sig_t[k] = sig[inv]
    sig_f[k] = sig[inv]
    rows = prep.derived_rows(t)
    if rows:
        R = np.array([r for _n, _u, r in rows])  # (q, n)
        RX = R @ X
        contrib = ((RX * RX) @ onehot).T  # (S, q)
        T1 = (R @ C.reshape(n, -1)).reshape(len(rows), C.shape[1], n)  # (q, B, n)
        contrib[cov_src] = np.einsum("qbj,qj->bq", T1, R)
        for q, (name, _unit, _row) in enumerate(rows):
            derived[name][1][k] = contrib[:, q]
            dsig_out[name][1][k] = dsig[q]
            dsig_out[name][2][k] = dsig[q]


def _composite_gain(ks: list[np.ndarray], H: np.ndarray) -> np.ndarray:
    """W (n, m) with (I - k_m h_m) ... (I - k_1 h_1) = I - W H: W_j = A_m ... A_{j+1} k_j."""
    m = len(ks)
    K = np.array(ks, dtype=float).T
    W = K.copy()
    for j in range(m - 1):
        w = W[:, j]
        for i in range(j + 1, m):
            w = w - K[:, i] * float(H[i] @ w)
        W[:, j] = w
    return W


def _joint(problem: Problem, prep: Prepared, sources: list[Source], progress) -> BudgetResult:
    """Mismatched filter: per source the joint covariance (Ptt, Pte, Pee) of [x; e], the
    equations of :mod:`navsofe.estimation.covariance`; one more member carries the total."""
    design = problem.filter
    S = len(sources)
    B = S + 1
    if prep.state_map is not None:
        raise UserError(f"{problem.name}: the error budget takes a constant filter-to-truth map; this filter's "
                        "states are time-varying combinations of truth states (run the covariance analysis)")
    T = prep.T
    nt = prep.nt
    Ptt = np.zeros((B, nt, nt))
    Ptt[:S] = _initial_stack(prep, sources)
    _, Ptt[S] = prep.truth_initial()
    Pte = np.matmul(Ptt, T.T)
    Pee = np.matmul(np.matmul(T, Ptt), T.T)
    filt = FilterCovariance(prep.filter_initial(), design.update, design.dtype)
    ftrans = TransitionCast(design.dtype)
    proc = np.array([j for j, s in enumerate(sources) if s.kind == "process"], dtype=int)
    noise = _SourceNoise(prep, [sources[j] for j in proc])
    meas_pos = {s.measurement: j for j, s in enumerate(sources) if s.kind == "measurement"}
    owner = _owners(prep, sources)
    out = _alloc(prep, S, problem)
    t = problem.t0
    cache: dict = {}
    tmp_te = tmp_ee = None
    for ev in prep.events:
        for ts, h in substeps(t, ev.time, prep.step_limit):
            tr_t, tr_f = prep.transitions(ts, h)
            filt.P = ftrans(tr_f).propagate_cov(filt.P)
            key = id(tr_t), id(tr_f)
            if key not in cache:
                cache.clear()
                Qt = np.zeros((B, nt, nt))
                if len(proc):
                    Qt[proc] = noise(tr_t, ts, h)
                Qt[S] = tr_t.qd()
                M = T @ tr_t.phi() - tr_f.phi() @ T
                # M = T Phi_t - Phi_f T is zero outside the filter states whose model differs
                # from the truth's: its products are taken on its nonzero rows and columns
                mr = np.flatnonzero(np.any(M != 0, axis=1))
                mc = np.flatnonzero(np.any(M != 0, axis=0))
                cache[key] = (Qt, np.matmul(Qt, T.T), np.matmul(np.matmul(T, Qt), T.T),
                              (mr, mc, np.ascontiguousarray(M[np.ix_(mr, mc)])), len(mr) > 0, (tr_t, tr_f))
            Qt, QtT, TQtT, (mr, mc, Mrc), has_m, _keep = cache[key]
            Z = _right_t(tr_f, Pte)
            Pee_new = tr_f.sandwich(Pee) + TQtT
            if has_m:
                Yr = np.matmul(Ptt[:, :, mc], Mrc.T)  # the nonzero columns of Ptt M^T
                MZr = np.matmul(Mrc, Z[:, mc, :])  # the nonzero rows of M Z
                Pee_new[:, mr, :] += MZr
                Pee_new[:, :, mr] += np.swapaxes(MZr, 1, 2)
                Pee_new[:, mr[:, None], mr[None, :]] += np.matmul(Mrc, Yr[:, mc, :])  # M Ptt M^T
                Z[:, :, mr] += Yr
            Pte = _left(tr_t, Z) + QtT
            Pee = 0.5 * (Pee_new + np.swapaxes(Pee_new, 1, 2))
            Ptt = tr_t.sandwich(Ptt) + Qt
        t = ev.time
        if progress is not None:
            progress(t)
        if ev.reset:
            rt, rf = prep.resets(t)
            Ptt, Pte, Pee = _joint_resets(Ptt, Pte, Pee, T, rt, rf, owner, S)
            filt.P = reset_filter_covariance(filt.P, rf)
        if ev.updates:
            filt.begin_epoch()
            for ht, rt_j, hf, rf, name in _epoch_rows(prep, ev, t):
                k, _s = filt.update(hf, rf)
                k = np.asarray(k, dtype=float)
                g = ht - hf @ T
                u = Pee @ hf
                w = np.einsum("bij,i->bj", Pte, g)
                Ptg = Ptt @ g
                alpha = u @ hf + Ptg @ g + 2.0 * (w @ hf)
                alpha[meas_pos[name]] += rt_j
                alpha[S] += rt_j
                c = u + w
                if tmp_te is None or tmp_te.shape != Pte.shape:
                    tmp_te, tmp_ee = np.empty_like(Pte), np.empty_like(Pee)
                Pte -= np.multiply((Pte @ hf + Ptg)[:, :, None], k[None, None, :], out=tmp_te)
                # Pee - k c^T - c k^T + alpha k k^T = Pee - k d^T - d k^T, d = c - alpha k / 2:
                # two outer products written row-wise (no transposed pass)
                dv = c - 0.5 * alpha[:, None] * k[None, :]
                Pee -= np.multiply(k[None, :, None], dv[:, None, :], out=tmp_ee)
                Pee -= np.multiply(dv[:, :, None], k[None, None, :], out=tmp_ee)
            filt.end_epoch()
        if ev.output is not None:
            _outputs(prep, t, ev.output, Pee[:S], Pee[S], np.asarray(filt.P, dtype=float), out)
    return _result(prep, sources, out, filt.nonpositive)


def _owned_reset_blocks(owners: np.ndarray, cov: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """Split a truth reset's fresh covariance by the initial source that owns each state.

    Returns ``(source, mask)`` pairs over the reset's states; a fresh covariance on states that
    belong to no initial source is refused (it would fall outside every contribution).
    """
    out = []
    for j in np.unique(owners):
        sel = owners == j
        if j < 0:
            if np.any(cov[np.ix_(sel, sel)] != 0):
                raise RuntimeError("a reset re-initialises states of no initial source")
            continue
        out.append((int(j), sel))
    return out


def _extend_initial_factor(X: np.ndarray, col: np.ndarray, rows: np.ndarray, source: int,
                           block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Append the square root of a reset's fresh covariance ``block`` (on ``rows``) to the
    initial-condition factor ``X``, its columns owned by ``source`` (``col``)."""
    L = _psd_sqrt(block)
    new = np.zeros((X.shape[0], L.shape[1]))
    new[rows] = L
    return np.hstack([X, new]), np.concatenate([col, np.full(L.shape[1], source, dtype=np.int64)])


def _joint_resets(Ptt, Pte, Pee, T, rt, rf, owner, S):
    """The reset transform of :func:`navsofe.estimation.covariance._apply_resets` on every
    member; the fresh covariance goes to the owning initial source and to the total."""
    B, nt, _ = Ptt.shape
    nf = Pee.shape[1]
    A = np.eye(nt)
    Qn = np.zeros((B, nt, nt))
    for idx, cov in rt:
        idx = np.asarray(idx)
        cov = np.asarray(cov)
        A[idx, idx] = 0.0
        Qn[S][np.ix_(idx, idx)] = cov
        for j, sel in _owned_reset_blocks(owner[idx], cov):
            Qn[j][np.ix_(idx[sel], idx[sel])] = cov[np.ix_(sel, sel)]
    Af = np.eye(nf)
    for idx, _cov in rf:
        Af[idx, idx] = 0.0
    J = np.zeros((nt + nf, nt + nf))
    J[:nt, :nt] = A
    J[nt:, :nt] = T @ A - Af @ T
    J[nt:, nt:] = Af
    Bn = np.vstack([np.eye(nt), T])
    P = np.concatenate([np.concatenate([Ptt, Pte], axis=2),
                        np.concatenate([np.swapaxes(Pte, 1, 2), Pee], axis=2)], axis=1)
    P = np.matmul(np.matmul(J, P), J.T) + np.matmul(np.matmul(Bn, Qn), Bn.T)
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    return P[:, :nt, :nt], P[:, :nt, nt:], P[:, nt:, nt:]
