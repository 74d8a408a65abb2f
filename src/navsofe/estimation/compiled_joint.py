"""Mismatched covariance analysis on the compiled event loop (:mod:`._joint_kernels`).

The equations of :func:`navsofe.estimation.covariance.run_covariance` for a filter that is not
the truth model (a reduced filter, a constant map T or a time-varying M(t) of combination
states; docs/engine.md): the truth covariance Ptt, the cross covariance Pte of the truth and
the estimation error, the error covariance Pee and the filter's own covariance, carried as
U-D factors (as on path ``"ud-carried"``), propagate in one compiled call per chunk of events.
Python builds the tables: the truth's and the filter's transitions (block form; the filter's
in the kernel order of :func:`~navsofe.estimation.compiled_covariance.kernel_order`, in which
Pte and Pee are kept too), the distinct maps M(t) as sparse rows, the scalar rows of truth and
filter. Resets and jumps of M(t) (rare) are applied between chunks by the dense transform of
the event loop (:func:`~navsofe.estimation.covariance._apply_resets`).

Runs a U-D (``update="ud"``), float64 filter. If the filter's U-D factors leave the
floating-point range, or a diagonal transition is too small to divide by, the whole analysis
is repeated on the NumPy event loop (:class:`JointFallbackError`).
"""

from __future__ import annotations

import numpy as np

from navsofe.estimation.compiled_covariance import DecorrelatedRows, _Chunk, _State, kernel_order
from navsofe.estimation.covariance import CovarianceResult, _apply_resets, initial_joint
from navsofe.estimation.discretize import _psd_sqrt
from navsofe.estimation.kernel_threads import pipeline_pool
from navsofe.estimation.problem import Prepared, Problem, substeps

__all__ = ["JointFallbackError", "initial_factor", "pattern_maps", "run_joint", "sparse_maps", "sparse_rows"]

#: events per compiled call
CHUNK_EVENTS = 256
#: the steps of one event (no update, output or jump between them) taken as one joint step of
#: their composed transitions (docs/engine.md, "The compiled joint loop"); False: step by step
COMPOSE_STEPS = True


class JointFallbackError(Exception):
    """The compiled joint path cannot go on (factors out of range): run the event loop."""


def sparse_maps(maps: list[np.ndarray]) -> tuple[np.ndarray, ...]:
    """Maps as padded sparse rows and columns: (ptr, col, val) of :func:`sparse_rows` for the
    maps and (cptr, crow, cval) for their transposes."""
    if not maps:
        z = np.zeros((1, 1), dtype=np.int64)
        return z, z, np.zeros((1, 1)), z, z, np.zeros((1, 1))
    first = maps[0]
    I, J = np.nonzero(first)
    if len(maps) > 1 and any(np.count_nonzero(M) != np.count_nonzero(M[I, J]) for M in maps[1:]):
        return sparse_rows(maps) + sparse_rows([M.T for M in maps])  # the patterns differ
    # one pattern (the maps of one model move their values, not their entries): each map's
    # values on it, explicit zeros kept (they add nothing)
    K = len(maps)
    vals = np.array([M[I, J] for M in maps]).reshape(K, len(I))
    nf, nt = first.shape
    return pattern_maps(I, J, vals, nf, nt)


def pattern_maps(I: np.ndarray, J: np.ndarray, vals: np.ndarray, nf: int, nt: int) -> tuple[np.ndarray, ...]:
    """K maps of one pattern as the arrays of :func:`sparse_maps`.

    Parameters
    ----------
    I, J : ndarray of int
        Row (filter state) and column (truth state) of each entry, sorted by row, then column.
    vals : ndarray, shape (K, len(I))
        Each map's values on the pattern (zeros kept).
    nf, nt : int
        Filter and truth dimensions.

    Returns
    -------
    tuple of ndarray
        (ptr, col, val) of the rows and (cptr, crow, cval) of the columns, as :func:`sparse_maps`.
    """
    K = len(vals)
    ptr = np.zeros(nf + 1, dtype=np.int64)
    np.cumsum(np.bincount(I, minlength=nf), out=ptr[1:])
    order = np.lexsort((I, J))
    cptr = np.zeros(nt + 1, dtype=np.int64)
    np.cumsum(np.bincount(J, minlength=nt), out=cptr[1:])
    width = max(len(I), 1)

    def padded(idx, v):
        c = np.zeros((K, width), dtype=np.int64)
        x = np.zeros((K, width))
        c[:, :len(idx)] = idx
        x[:, :len(idx)] = v
        return c, x

    col, val = padded(J, vals)
    crow, cval = padded(I[order], vals[:, order])
    return (np.broadcast_to(ptr, (K, nf + 1)).copy(), col, val, np.broadcast_to(cptr, (K, nt + 1)).copy(), crow,
            cval)


def sparse_rows(maps: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maps (K of shape (n_f, n_t)) as padded sparse rows.

    Parameters
    ----------
    maps : list of ndarray
        Dense maps, rows in the order the kernel uses.

    Returns
    -------
    ptr : ndarray of int64, shape (K, n_f + 1)
        Row i of map k holds entries ``ptr[k, i]:ptr[k, i + 1]``.
    col, val : ndarray, shape (K, nnz_max)
        Column (truth state) and value of each entry, zero-padded.
    """
    K = len(maps)
    if K == 0:  # a chunk of output records only
        return np.zeros((1, 1), dtype=np.int64), np.zeros((1, 1), dtype=np.int64), np.zeros((1, 1))
    nf = maps[0].shape[0]
    mask = maps[0] != 0
    for M in maps[1:]:
        mask |= M != 0
    I, J = np.nonzero(mask)  # the union pattern, row by row
    vals = np.array([M[I, J] for M in maps]).reshape(K, len(I))
    keep = vals != 0  # each map's own entries (a zero of the union is left out)
    counts = np.zeros((K, nf), dtype=np.int64)
    for k in range(K):
        counts[k] = np.bincount(I[keep[k]], minlength=nf)
    ptr = np.zeros((K, nf + 1), dtype=np.int64)
    np.cumsum(counts, axis=1, out=ptr[:, 1:])
    width = max(int(ptr[:, -1].max()), 1)
    col = np.zeros((K, width), dtype=np.int64)
    val = np.zeros((K, width))
    kk, e = np.nonzero(keep)  # entry e of map kk, in row order within each map
    pos = np.arange(len(kk)) - np.concatenate([[0], np.cumsum(ptr[:, -1])[:-1]])[kk]
    col[kk, pos] = J[e]
    val[kk, pos] = vals[kk, e]
    return ptr, col, val


def initial_factor(problem: Problem, prep: Prepared) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The initial joint covariance as a factor: W_x (n_t, r), W_e (n_f, r) with
    [[Ptt, Pte], [Pte^T, Pee]] = [W_x; W_e] [W_x; W_e]^T, and the filter's P0 (internal orders).

    Parameters
    ----------
    problem : Problem
        Its ``initial`` (a restart: the joint matrix factored) or the models' P0 (W_x = S0,
        W_e = T S0 with P0 = S0 S0^T, a Cholesky factor on the states with variance).
    prep : Prepared
        ``Prepared(problem)``.

    Returns
    -------
    tuple of ndarray
        W_x, W_e, P_filter.
    """
    Ptt, Pte, Pee, Pf0 = initial_joint(problem, prep)
    nt = prep.nt
    if problem.initial is None:
        S = _psd_sqrt(Ptt)
        S = S[:, np.any(S != 0, axis=0)]
        return np.ascontiguousarray(S), prep.T @ S, Pf0
    J = _psd_sqrt(np.block([[Ptt, Pte], [Pte.T, Pee]]))
    J = J[:, np.any(J != 0, axis=0)]
    return np.ascontiguousarray(J[:nt]), J[nt:], Pf0


class _PatternMaps:
    """The maps M(t) of one chunk from a state map that gives its values on a fixed pattern at
    many times at once (``sparse_pattern()``, ``sparse_values(times, before)``): the times are
    collected step by step, the values computed in one call per chunk."""

    def __init__(self, state_map, pattern, sf_order: np.ndarray, st_order: np.ndarray) -> None:
        I, J = (np.asarray(a, dtype=np.int64) for a in pattern)
        inv_f = np.empty_like(sf_order)
        inv_f[sf_order] = np.arange(len(sf_order))
        inv_t = np.empty_like(st_order)
        inv_t[st_order] = np.arange(len(st_order))
        rk, ck = inv_f[I], inv_t[J]  # kernel rows and truth internal columns
        self.order = np.lexsort((ck, rk))
        self.I, self.J = rk[self.order], ck[self.order]
        self.nf, self.nt = len(sf_order), len(st_order)
        self.state_map = state_map
        self.reset()

    def reset(self) -> None:
        self.times: list[float] = []
        self.before: list[bool] = []
        self.index: dict[tuple[float, bool], int] = {}

    def add(self, t: float, before: bool, rounded: float | None = None) -> int:
        key = (round(float(t), 9) if rounded is None else rounded, before)
        k = self.index.get(key)
        if k is None:
            k = self.index[key] = len(self.times)
            self.times.append(float(t))
            self.before.append(before)
        return k

    def arrays(self) -> tuple[np.ndarray, ...]:
        if not self.times:
            return sparse_maps([])
        vals = np.asarray(self.state_map.sparse_values(np.array(self.times), np.array(self.before)), dtype=float)
        return pattern_maps(self.I, self.J, vals[:, self.order], self.nf, self.nt)


def _pattern_source(prep: Prepared, q: np.ndarray) -> _PatternMaps | None:
    """The chunked maps of :class:`_PatternMaps` where the state map offers them, else None."""
    m = prep.state_map
    declare = getattr(m, "sparse_pattern", None)
    pattern = declare() if callable(declare) and hasattr(m, "sparse_values") else None
    if pattern is None:
        return None
    return _PatternMaps(m, pattern, prep.sf.order[q], prep.st.order)


class _Maps:
    """The distinct maps of one chunk (kept alive, so their ids stay unique)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.arrays: list[np.ndarray] = []
        self.index: dict[int, int] = {}

    def add(self, M: np.ndarray) -> int:
        k = self.index.get(id(M))
        if k is None:
            k = self.index[id(M)] = len(self.arrays)
            self.arrays.append(M)
        return k


def run_joint(problem: Problem, prep: Prepared, progress) -> CovarianceResult:
    """Run a mismatched covariance analysis on the compiled joint path.

    Parameters
    ----------
    problem : Problem
        A filter design with ``update="ud"`` in float64, not matched.
    prep : Prepared
        ``Prepared(problem)``.
    progress : callable or None
        Called with the time [s] reached after each chunk of events.

    Returns
    -------
    CovarianceResult
        As the event loop's, with ``path="ud-carried"``.

    Raises
    ------
    JointFallbackError
        When the U-D factors leave the floating-point range (the caller runs the event loop).
    """
    from navsofe.estimation import _joint_kernels as kernels

    nf, nt, c = prep.nf, prep.nt, prep.sf.nc
    q = kernel_order(prep)
    qinv = np.empty_like(q)
    qinv[q] = np.arange(len(q))
    varying = prep.state_map is not None

    Wx, We, Pf0 = initial_factor(problem, prep)
    We = np.ascontiguousarray(We[q])
    # the noise part of the joint covariance starts from zero (the initial condition is in W)
    Ptt = np.zeros((nt, nt))
    Pte = np.zeros((nt, nf))
    Pee = np.zeros((nf, nf))
    state = _State(np.asarray(Pf0, dtype=float)[np.ix_(q, q)], c, True, np.float64)

    n_out = len(prep.output_times)
    sig_f = np.zeros((n_out, nf))
    sig_t = np.zeros((n_out, nf))
    names = [(name, unit) for name, unit, _ in prep.derived_rows(problem.t0)]
    dsig_f = np.zeros((n_out, len(names)))
    dsig_t = np.zeros((n_out, len(names)))
    drows = np.zeros((n_out, len(names), nf))
    n_sc = len(prep.scalars)
    res_sig = np.zeros(n_sc)
    res_true = np.zeros(n_sc)
    rows_of = DecorrelatedRows(prep, q, np.float64)  # truth rows (internal order), filter rows (kernel order)

    fchunk = _Chunk(np.float64, c, q[c:] - c)
    tchunk = _Chunk(np.float64, prep.st.nc, np.arange(nt - prep.st.nc))
    maps = _Maps()
    Tk = np.ascontiguousarray(prep.T[q])
    flat_k = (prep.sf.order[q][:, None] * nt + prep.st.order[None, :]).ravel()
    kcache: dict[tuple[float, bool], np.ndarray] = {}
    pmaps = _pattern_source(prep, q) if varying else None

    jumps = None  # the times M may jump at (None: anywhere), Prepared.map_may_jump's set
    if varying:
        prep.map_may_jump(problem.t0)
        jumps = prep.__dict__.get("_jumps")

    def kernel_map(t: float, before: bool = False) -> int:
        """The index in the chunk of M(t) (``before``: its left limit), filter rows in kernel order."""
        if not varying:
            return maps.add(Tk)
        r = round(float(t), 9)  # one rounding for the jump test and the chunk's key
        if before and jumps is not None and r not in jumps:
            before = False
        if pmaps is not None:
            return pmaps.add(t, before, r)
        key = (r, before)
        hit = kcache.get(key)
        if hit is None:
            m = prep.state_map.matrix_before(t) if before else prep.state_map.matrix(t)
            hit = np.asarray(m, dtype=float).reshape(-1).take(flat_k).reshape(nf, nt)
            if len(kcache) > 8:
                kcache.clear()
            kcache[key] = hit
        return maps.add(hit)

    # the compiled call of a chunk runs in the background while the next chunk is built (the
    # tables need no covariance; the covariance arrays are touched here only after join())
    pool = pipeline_pool()
    running: dict = {"job": None}
    steps: dict[str, list] = {"m0": [], "m1": []}
    sc: dict[str, list] = {"HT": [], "RT": [], "map": []}
    counter = {"isc": 0}
    bad = {"n": 0}

    def run_chunk() -> None:
        ev = fchunk.event_arrays(nf)
        ftab = fchunk.tables_arrays(ud=True)
        if ftab is None:
            raise JointFallbackError("a diagonal transition below 1e-150")
        ttab = tchunk.tables_arrays(ud=False)
        mp = sparse_maps(maps.arrays) if pmaps is None else pmaps.arrays()
        i64 = np.int64
        HT = np.array(sc["HT"], dtype=float).reshape(-1, nt)
        RT = np.array(sc["RT"], dtype=float)
        tr_ptr, f_ids, sc_ptr, H, R, out = ev
        t_ids = np.array(tchunk.tr_ids, dtype=i64)
        args = (Ptt, Pte, Pee, Wx, We, state.L, state.d, c, tr_ptr, t_ids, f_ids, np.array(steps["m0"], dtype=i64),
                np.array(steps["m1"], dtype=i64), *ttab, *ftab, *mp, sc_ptr, H, R, HT, RT,
                np.array(sc["map"], dtype=i64), out, drows, sig_f, sig_t, dsig_f, dsig_t, res_sig, res_true,
                fchunk.sc_offset, COMPOSE_STEPS)
        join()  # the previous chunk's covariance is this one's start
        if pool is None:
            bad["n"] += kernels.run_events_joint(*args)
            check()
        else:
            running["job"] = pool.submit(kernels.run_events_joint, *args)

    def check() -> None:
        if not state.sound():
            raise JointFallbackError("U-D factors out of range")

    def join() -> None:
        """Wait for the chunk in the background (if any): its count, its factors checked."""
        job, running["job"] = running["job"], None
        if job is not None:
            bad["n"] += job.result()
            check()

    def flush() -> None:
        if fchunk.n_events:
            run_chunk()
            fchunk.reset()
            tchunk.reset()
            maps.reset()
            if pmaps is not None:
                pmaps.reset()
            for v in (*steps.values(), *sc.values()):
                v.clear()
        fchunk.sc_offset = counter["isc"]

    def dense_transform(Ta, Tb, rt, rf) -> None:
        """A reset or a jump of the map at one time, by the event loop's dense transform (the
        fresh covariance of the reset states into the noise part; W by the same J)."""
        nonlocal Ptt, Pte, Pee, Wx, We
        A = np.ones(nt)
        for idx, _cov in rt:
            A[np.asarray(idx)] = 0.0
        Af = np.ones(nf)
        for idx, _cov in rf:
            Af[np.asarray(idx)] = 0.0
        Wx_new = A[:, None] * Wx
        We_i = We[qinv]
        We = np.ascontiguousarray((Ta @ Wx_new - Af[:, None] * (Tb @ Wx) + Af[:, None] * We_i)[q])
        Wx = np.ascontiguousarray(Wx_new)
        Pf = state.covariance()[np.ix_(qinv, qinv)]
        Ptt, Pte_i, Pee_i, Pf = _apply_resets(Ptt, Pte[:, qinv], Pee[np.ix_(qinv, qinv)], Pf, Ta, rt, rf, False,
                                              T_before=Tb)
        Ptt = np.ascontiguousarray(Ptt)
        Pte = np.ascontiguousarray(Pte_i[:, q])
        Pee = np.ascontiguousarray(Pee_i[np.ix_(q, q)])
        state.set(Pf[np.ix_(q, q)])

    t = problem.t0
    try:
        for ev in prep.events:
            sub = substeps(t, ev.time, prep.step_limit)
            last = len(sub) - 1
            for j, (ts, h) in enumerate(sub):
                tr_t, tr_f = prep.transitions(ts, h)
                fchunk.add_transition(tr_f)
                tchunk.add_transition(tr_t)
                if COMPOSE_STEPS and 0 < j:  # composed: only the first step's M0 and the last's M1 are read
                    steps["m0"].append(steps["m0"][-1])
                else:
                    steps["m0"].append(kernel_map(ts))
                if COMPOSE_STEPS and j < last:
                    steps["m1"].append(steps["m0"][-1])
                else:
                    steps["m1"].append(kernel_map(ts + h, before=True))
            t = ev.time
            jump = False
            if varying and not ev.reset and prep.map_may_jump(t):
                jump = not np.array_equal(prep.mapping_at(t, before=True), prep.mapping_at(t))
            if ev.reset or jump:
                fchunk.end_event(-1)
                flush()
                join()
                rt, rf = prep.resets(t) if ev.reset else ([], [])
                dense_transform(prep.mapping_at(t), prep.mapping_at(t, before=True), rt, rf)
            for i, comps in ev.updates:
                Ht, rt_vec, Hs, rs = rows_of(i, t)
                km = kernel_map(t)
                for j in range(len(comps)):
                    fchunk.add_scalar(Hs[j], rs[j])
                    sc["HT"].append(Ht[j])
                    sc["RT"].append(rt_vec[j])
                    sc["map"].append(km)
                    counter["isc"] += 1
            if ev.output is not None:
                for j, (_n, _u, row) in enumerate(prep.derived_rows(t)):
                    drows[ev.output, j] = np.asarray(row)[q]
            fchunk.end_event(-1 if ev.output is None else ev.output)
            if fchunk.n_events >= CHUNK_EVENTS or fchunk.n_tables >= CHUNK_EVENTS:
                flush()
                if progress is not None:
                    progress(t)
        flush()
        join()
    finally:  # an error on the way: the chunk in the background finishes before the caller goes on
        if running["job"] is not None:
            running["job"].exception()
    if progress is not None:
        progress(t)

    to_model = qinv[prep.sf.inverse]  # model index -> kernel index
    inv_t = prep.st.inverse
    Pk = state.covariance()
    Ptt, Pte, Pee = Ptt + Wx @ Wx.T, Pte + Wx @ We.T, Pee + We @ We.T  # the two parts together
    final = {"p_filter": Pk[np.ix_(to_model, to_model)], "p_ee": Pee[np.ix_(to_model, to_model)],
             "p_tt": Ptt[np.ix_(inv_t, inv_t)], "p_te": Pte[np.ix_(inv_t, to_model)]}
    derived = {name: (unit, dsig_t[:, j].copy(), dsig_f[:, j].copy()) for j, (name, unit) in enumerate(names)}
    return CovarianceResult(
        times=prep.output_times,
        **prep.result_labels(),
        sigma_filter=sig_f[:, to_model],
        sigma_true=sig_t[:, to_model],
        derived=derived,
        residual_sigma=res_sig,
        residual_sigma_true=res_true,
        final=final,
        form="U-D factors carried through the run, joint covariance compiled",
        path="ud-carried",
        nonpositive_innovations=int(bad["n"]),
    )
