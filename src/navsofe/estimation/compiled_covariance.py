"""Matched covariance analysis on the compiled epoch loop (:mod:`._matched_kernels`).

The same equations as the event loop of :func:`navsofe.estimation.covariance.run_covariance`
(path ``"event-loop"``, the reference the tests compare with), with the Python work reduced to
building tables: the events are gathered in chunks (distinct transitions, their order, the
scalar measurement rows, the output records) and each chunk runs in one compiled call.

Two paths (``FilterDesign.path``):

* ``"ud-carried"`` (``update="ud"``, the seed's choice, §2.7.2): U-D factors carried through
  the whole run, block time update + Agee-Turner for Qd (see :mod:`._matched_kernels`),
  Bierman updates; P is never re-formed, so nothing is O(n^3) per epoch. If the factors leave
  the floating-point range the run hands over to the covariance form (recorded in the result);
* ``"covariance-form"`` (``update="joseph"``): P in block form, the conventional update
  P+ = P - u u^T / s (seed eq 2.33), what the Joseph form reduces to for the optimal gain.

The states are taken in a *kernel order*: the engine's internal order (coupled C first,
then the diagonal states D) with the noisy D states moved to the front of D, so that the
rank-one process-noise terms of the U-D time update end early (cost O(|S|^2) each).
"""

from __future__ import annotations

import numpy as np

from navsofe.estimation.batch_discretize import stack_transitions
from navsofe.estimation.covariance import CovarianceResult
from navsofe.estimation.filter_covariance import reset_filter_covariance
from navsofe.estimation.problem import Prepared, Problem, substeps
from navsofe.estimation.scaled_ud import EXP_LIMIT, power_of_two_scale, scale_ud_tables
from navsofe.estimation.ud import ud_factor
from navsofe.estimation.whitening import decorrelate_pair

#: events per compiled call (bounds the stacked transition and measurement tables)
CHUNK_EVENTS = 256
#: smallest diagonal-state transition exp(lambda dt) the U-D block update divides by
_MIN_LAM = 1e-150
#: events per compiled call for scaled (single-precision) U-D factors: the scale follows the
#: variances between calls, so a state decaying by orders of magnitude is re-scaled often
SCALED_CHUNK_EVENTS = 16
#: scaled U-D: a variance below the scale floor (2^-2 EXP_LIMIT, sigma < 8e-31 in SI units) is
#: set to zero with its correlations, before the factors of a decaying state underflow
NEGLIGIBLE_VARIANCE = 2.0 ** (-2 * EXP_LIMIT)


def kernel_order(prep: Prepared) -> np.ndarray:
    """The kernels' state order.

    Parameters
    ----------
    prep : Prepared
        The prepared problem.

    Returns
    -------
    ndarray of int, shape (n_f,)
        Internal indices in kernel order: C, then the noisy D states, then the quiet ones (so
        that the rank-one noise terms of the U-D time update end early).
    """
    c = prep.sf.nc
    fdyn = prep.problem.filter.system.dynamics
    _, Qf = fdyn.matrices(prep.problem.t0)
    qd = np.diagonal(prep.sf.permute(Qf))[c:]
    noisy = qd != 0
    return np.concatenate([np.arange(c), c + np.flatnonzero(noisy), c + np.flatnonzero(~noisy)]).astype(int)


def run_matched(problem: Problem, prep: Prepared, progress) -> CovarianceResult:
    """Run a matched analysis on path "ud-carried" (``update="ud"``) or "covariance-form".

    Parameters
    ----------
    problem : Problem
        A matched filter design (the filter is the truth model).
    prep : Prepared
        ``Prepared(problem)``.
    progress : callable or None
        Called with the time [s] reached after each chunk of events.

    Returns
    -------
    CovarianceResult
        With ``path``, ``handover_time``, ``form`` and ``nonpositive_innovations`` set.

    Notes
    -----
    In U-D form the factors are carried as long as they stay representable; a model can make
    them grow without bound in exact arithmetic (a noise-free Markov state decaying to zero
    while correlated with the coupled states: its column of U grows as 1/exp(lambda t)) or
    need a division by a vanishing exp(lambda dt). Then the chunk is repeated and the run
    goes on in covariance form from the last sound factors (``result.form`` says when).
    """
    from navsofe.estimation import _matched_kernels as kernels

    dtype = problem.filter.dtype
    nf, c = prep.nf, prep.sf.nc
    q = kernel_order(prep)
    qinv = np.empty_like(q)
    qinv[q] = np.arange(len(q))
    Pf0 = prep.sf.permute(problem.initial.p_filter) if problem.initial is not None else prep.filter_initial()
    state = _State(np.asarray(Pf0, dtype=float)[np.ix_(q, q)], c, problem.filter.update == "ud", dtype)
    path = "ud-carried" if state.ud else "covariance-form"
    form = "U-D factors carried through the run" if state.ud else "covariance form"
    handover: list[float] = []  # the time from which a U-D run went on in covariance form
    bad = {"n": 0}  # non-positive innovation variances met by the kernels

    n_out = len(prep.output_times)
    sig = np.zeros((n_out, nf), dtype=dtype)
    names = [(name, unit) for name, unit, _ in prep.derived_rows(problem.t0)]
    dsig = np.zeros((n_out, len(names)), dtype=dtype)
    drows = np.zeros((n_out, len(names), nf), dtype=dtype)
    res_sig = np.zeros(len(prep.scalars), dtype=dtype)
    rows = DecorrelatedRows(prep, q, dtype)

    def rows_of(i, t):
        """Sequential-scalar filter rows (kernel order) and variances of measurement i at t."""
        _, _, Hs, rs = rows(i, t)
        return Hs, rs

    chunk = _Chunk(dtype, c, q[c:] - c)
    counter = {"isc": 0}

    def run_chunk() -> None:
        ev = chunk.event_arrays(nf)
        if state.ud:
            tables = chunk.tables_arrays(ud=True)
            if tables is not None:
                saved = state.snapshot()
                dr, outs = drows, ev[-1][ev[-1] >= 0]
                if state.scaled:  # single precision: the factors of S^-1 P S^-1 (scaled_ud)
                    state.rescale()
                    s_k = state.s.astype(dtype)
                    tables = scale_ud_tables(tables, state.s, c, dtype)
                    ev = (*ev[:3], (ev[3].astype(float) * state.s).astype(dtype), *ev[4:])
                    dr = drows.copy()
                    dr[outs] = (drows[outs].astype(float) * state.s).astype(dtype)
                n_bad = kernels.run_events_ud(state.L, state.d, c, ev[0], ev[1], *tables, *ev[2:], dr, sig,
                                              dsig, res_sig, chunk.sc_offset)
                if state.sound():
                    bad["n"] += n_bad
                    if state.scaled:
                        sig[outs] = sig[outs] * s_k
                    return
                state.restore(saved)
                ev = chunk.event_arrays(nf)
            state.to_covariance_form()  # and repeat this chunk in that form
            nonlocal form
            form = f"U-D factors until t = {chunk.t_start:.9g} s, covariance form after (factors out of range)"
            handover.append(float(chunk.t_start))
        tables = chunk.tables_arrays(ud=False)
        bad["n"] += kernels.run_events(*state.blocks, ev[0], ev[1], *tables, *ev[2:], drows, sig, dsig, res_sig,
                                       chunk.sc_offset)

    def flush() -> None:
        if chunk.n_events:
            run_chunk()
            chunk.reset()
        chunk.sc_offset = counter["isc"]

    t = problem.t0
    chunk.t_start = t
    for ev in prep.events:
        for ts, h in substeps(t, ev.time, prep.step_limit):
            chunk.add_transition(prep.transitions(ts, h)[1])
        if ev.reset:
            chunk.end_event(-1)
            flush()
            chunk.t_start = ev.time
            rf = [(qinv[np.asarray(idx)], cov) for idx, cov in prep.resets(ev.time)[1]]
            state.set(reset_filter_covariance(state.covariance(), rf))
        t = ev.time
        for i, comps in ev.updates:
            Hs, rs = rows_of(i, t)
            for j in range(len(comps)):
                chunk.add_scalar(Hs[j], rs[j])
                counter["isc"] += 1
        if ev.output is not None:
            for j, (_n, _u, row) in enumerate(prep.derived_rows(t)):
                drows[ev.output, j] = np.asarray(row)[q]
        chunk.end_event(-1 if ev.output is None else ev.output)
        limit = SCALED_CHUNK_EVENTS if state.scaled and state.ud else CHUNK_EVENTS
        if chunk.n_events >= limit or chunk.n_tables >= limit:
            flush()
            chunk.t_start = t
            if progress is not None:
                progress(t)
    flush()
    if progress is not None:
        progress(t)

    to_model = qinv[prep.sf.inverse]  # model index -> kernel index
    Pk = state.covariance().astype(float)
    final = {"p_filter": Pk[np.ix_(to_model, to_model)]}
    final["p_ee"] = final["p_filter"]
    sig64 = sig.astype(float)[:, to_model]
    derived = {name: (unit, dsig[:, j].astype(float), dsig[:, j].astype(float))
               for j, (name, unit) in enumerate(names)}
    rs64 = res_sig.astype(float)
    return CovarianceResult(
        times=prep.output_times,
        **prep.result_labels(),
        sigma_filter=sig64,
        sigma_true=sig64.copy(),
        derived=derived,
        residual_sigma=rs64,
        residual_sigma_true=rs64.copy(),
        final=final,
        form=form,
        path=path,
        handover_time=handover[0] if handover else None,
        nonpositive_innovations=int(bad["n"]),
    )



class DecorrelatedRows:
    """The decorrelated measurement rows of a prepared problem, cached for constant measurements.

    ``rows(i, t)`` gives (Ht, rt, Hs, rs): the truth rows (internal order) and variances and the
    filter's sequential-scalar rows (in the kernel's state order ``q``) and variances of
    measurement i at t, after :func:`~navsofe.estimation.whitening.decorrelate_pair`.
    """

    def __init__(self, prep: Prepared, q: np.ndarray, dtype) -> None:
        self.prep, self.q, self.dtype = prep, q, dtype
        self.cache: dict[int, tuple] = {}

    def __call__(self, i: int, t: float) -> tuple:
        if i in self.cache:
            return self.cache[i]
        prep = self.prep
        out = prep.measurement_rows(i, t)
        Ht, Rt, Hf, Rf = out
        Ht, rt, Hs, rs = decorrelate_pair(Ht, Rt, Hf, Rf, prep.pairs[i][0].name)
        res = (np.asarray(Ht, dtype=float), np.asarray(rt, dtype=float),
               np.asarray(Hs, dtype=self.dtype)[:, self.q], np.asarray(rs, dtype=self.dtype))
        if prep._rows_cache.get(i) is out:  # a constant measurement
            self.cache[i] = res
        return res

class _State:
    """The filter covariance in kernel order: U-D factors (L = U^T, d) or blocks (P_cc, P_cd, P_dd).

    Single-precision U-D factors are those of the scaled P' = S^-1 P S^-1 (``s``, powers of two
    near the sigmas, renewed before every chunk: :mod:`navsofe.estimation.scaled_ud`); in double
    precision ``s`` stays 1 (the factors of P itself)."""

    def __init__(self, P: np.ndarray, c: int, ud: bool, dtype) -> None:
        self.c, self.ud, self.dtype = c, ud, dtype
        self.scaled = ud and np.dtype(dtype) != np.float64
        self.s = np.ones(P.shape[0])
        if self.scaled:
            self.s = power_of_two_scale(np.diagonal(P))
        self.set(P)

    def rescale(self) -> None:
        """New scale factors from the current variances (exact: powers of two)."""
        if not (self.scaled and self.ud):
            return
        W = self.L.astype(float) * np.sqrt(np.clip(self.d.astype(float), 0.0, None))[:, None]
        var = (W * W).sum(axis=0) * self.s**2
        gone = (var > 0) & (var < NEGLIGIBLE_VARIANCE)
        if gone.any():  # a decaying state whose variance reached the scale floor: exactly zero
            P = (W.T @ W) * np.outer(self.s, self.s)
            P[gone, :] = 0.0
            P[:, gone] = 0.0
            self.s = power_of_two_scale(np.diagonal(P))
            self.set(P)
            return
        s_new = power_of_two_scale(var)
        r = s_new / self.s
        self.L[...] = (self.L.astype(float) * (r[:, None] / r[None, :])).astype(self.dtype)
        self.d[...] = (self.d.astype(float) / r**2).astype(self.dtype)
        self.s = s_new

    def set(self, P: np.ndarray) -> None:
        c, dt = self.c, self.dtype
        if self.ud:
            P = np.asarray(P, dtype=float) / np.outer(self.s, self.s)
            U, d = ud_factor(P)
            self.L = np.ascontiguousarray(U.T, dtype=dt)  # the kernels keep L = U^T
            self.d = np.ascontiguousarray(d, dtype=dt)
        else:
            P = np.asarray(P, dtype=dt)
            self.blocks = [np.ascontiguousarray(P[:c, :c]), np.ascontiguousarray(P[:c, c:]),
                           np.ascontiguousarray(P[c:, c:])]

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.L.copy(), self.d.copy(), self.s.copy()

    def restore(self, saved: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        self.L[...], self.d[...] = saved[:2]
        self.s = saved[2].copy()

    def to_covariance_form(self) -> None:
        P = self.covariance()
        self.ud = False
        self.s = np.ones_like(self.s)
        self.set(P)

    def sound(self) -> bool:
        """U-D factors still well scaled: finite, no regression coefficient beyond
        max_float^0.3 (1e92 in double), so that U^2 d stays far from overflow."""
        limit = float(np.finfo(self.dtype).max) ** 0.3
        return bool(np.isfinite(self.d).all() and float(np.abs(self.L).max()) < limit)

    def covariance(self) -> np.ndarray:
        if self.ud:
            # P = L^T D L formed from sqrt(d)-scaled rows: no U^2 overflow
            W = self.L.astype(float) * np.sqrt(np.clip(self.d.astype(float), 0.0, None))[:, None]
            return (W.T @ W) * np.outer(self.s, self.s)
        Pcc, Pcd, Pdd = self.blocks
        return np.block([[Pcc, Pcd], [Pcd.T, Pdd]])


class _Chunk:
    """Events gathered for one compiled call."""

    def __init__(self, dtype, nc: int, dperm: np.ndarray) -> None:
        self.dtype, self.nc, self.dperm = dtype, nc, dperm
        #: the diagonal states already in kernel order (the joint path's truth chunk): no gather
        self._in_order = bool(np.array_equal(dperm, np.arange(len(dperm))))
        self.sc_offset = 0
        self.t_start = 0.0
        self._noise_cache: dict[tuple, tuple] = {}
        self.reset()

    def reset(self) -> None:
        self.tables: list = []
        self.index: dict[int, int] = {}
        self.tr_ids: list[int] = []
        self.tr_ptr = [0]
        self.H: list[np.ndarray] = []
        self.R: list[float] = []
        self.sc_ptr = [0]
        self.out: list[int] = []

    @property
    def n_events(self) -> int:
        return len(self.out)

    @property
    def n_tables(self) -> int:
        return len(self.tables)

    def add_transition(self, tr) -> None:
        k = self.index.get(id(tr))
        if k is None:
            k = self.index[id(tr)] = len(self.tables)
            self.tables.append(tr)
        self.tr_ids.append(k)

    def add_scalar(self, h, r) -> None:
        self.H.append(h)
        self.R.append(r)

    def end_event(self, out: int) -> None:
        self.tr_ptr.append(len(self.tr_ids))
        self.sc_ptr.append(len(self.H))
        self.out.append(out)

    def event_arrays(self, n: int):
        dt = self.dtype
        H = np.array(self.H, dtype=dt).reshape(-1, n) if self.H else np.zeros((0, n), dtype=dt)
        i64 = np.int64
        return (np.array(self.tr_ptr, dtype=i64), np.array(self.tr_ids, dtype=i64),
                np.array(self.sc_ptr, dtype=i64), H, np.array(self.R, dtype=dt), np.array(self.out, dtype=i64))

    def tables_arrays(self, ud: bool):
        """Stacked transition tables in kernel order; None if the U-D kernel cannot take one
        (a diagonal-state transition below 1e-150 to divide by)."""
        dt, nc, p = self.dtype, self.nc, self.dperm
        nd = len(p)
        K = max(len(self.tables), 1)
        phi_cc, phi_drv, drv, lam = self._phi_tables(K)
        if not ud:
            if not self.tables:
                return (phi_cc, phi_drv, drv, lam, np.zeros((K, nc, nc), dtype=dt), np.zeros((K, nc, nd), dtype=dt),
                        np.zeros((K, nd), dtype=dt))
            qcc = np.ascontiguousarray(stack_transitions(self.tables, "qd_cc").reshape(K, nc, nc), dtype=dt)
            qcd = np.ascontiguousarray(self._d_order(stack_transitions(self.tables, "qd_cd").reshape(K, nc, nd)),
                                       dtype=dt)
            qdd = np.ascontiguousarray(self._d_order(stack_transitions(self.tables, "qd_dd").reshape(K, nd)), dtype=dt)
            return phi_cc, phi_drv, drv, lam, qcc, qcd, qdd
        if nd and np.any(lam < _MIN_LAM):
            return None
        ilam = (1.0 / lam).astype(dt)
        factors = self._noise_factors(self.tables)
        ns = max([len(f[0]) for f in factors] + [1])
        S = np.zeros((K, ns), dtype=np.int64)
        G = np.zeros((K, ns, ns), dtype=dt)
        g = np.zeros((K, ns), dtype=dt)
        nS = np.zeros(K, dtype=np.int64)
        for k, (Sk, Gk, gk) in enumerate(factors):
            L = len(Sk)
            S[k, :L], G[k, :L, :L], g[k, :L], nS[k] = Sk, Gk, gk, L
        return phi_cc, phi_drv, drv, lam, ilam, S, G, g, nS

    def _d_order(self, a: np.ndarray) -> np.ndarray:
        """The diagonal-state axis (last) of stacked tables in kernel order."""
        return a if self._in_order else a[..., self.dperm]

    def _phi_tables(self, K: int):
        """(phi_cc (K, nc, nc), phi_drv (K, nc, m), drv (K, m), lam (K, nd)) of the tables:
        drv[k] the kernel-order diagonal states that drive C in table k (increasing, padded
        with 0), phi_drv[k] their columns of Phi_cd (padded with zeros), stacked at once."""
        dt, nc, p = self.dtype, self.nc, self.dperm
        nd = len(p)
        if not self.tables:
            return (np.zeros((K, nc, nc), dtype=dt), np.zeros((K, nc, 0), dtype=dt), np.zeros((K, 0), dtype=np.int64),
                    np.ones((K, nd), dtype=dt))
        phi_cd = self._d_order(stack_transitions(self.tables, "phi_cd").reshape(K, nc, nd))
        nz = np.any(phi_cd != 0, axis=1)  # (K, nd)
        if K and np.array_equal(nz.all(axis=0), nz.any(axis=0)):  # one driving set for every table
            cols = np.flatnonzero(nz[0])
            drv = np.tile(cols.astype(np.int64), (K, 1))  # writable, C order (the kernel types the warm-up makes)
            phi_drv = np.ascontiguousarray(phi_cd[:, :, cols], dtype=dt)
        else:
            counts = nz.sum(axis=1)
            m = int(counts.max()) if K else 0
            drv = np.argsort(~nz, axis=1, kind="stable")[:, :m].astype(np.int64)
            valid = np.arange(m)[None, :] < counts[:, None]
            drv[~valid] = 0
            phi_drv = np.where(valid[:, None, :], np.take_along_axis(phi_cd, drv[:, None, :], axis=2),
                               0.0).astype(dt)
        phi_cc = stack_transitions(self.tables, "phi_cc").reshape(K, nc, nc).astype(dt)
        # C order: a fancy index on the last axis gives an F-ordered array, a kernel type the
        # warm-up (navsofe compile) does not make
        lam = np.ascontiguousarray(self._d_order(stack_transitions(self.tables, "lam").reshape(K, nd)), dtype=dt)
        return phi_cc, phi_drv, drv, lam

    def _noise_factors(self, tables) -> list:
        """:meth:`_noise_factor` of each table; the uncached ones are built stacked and those
        with one support S factored together (one stacked ``ud_factor``: a time-varying model
        has a new Qd at every step).

        The support is C and the noisy diagonal states less every state whose Qd variance is
        zero: a state with no noise of its own has no noise correlations either
        (|Q_ij| <= sqrt(Q_ii Q_jj)); dropping it keeps round-off in Van Loan's cross terms
        from feeding a zero-variance state a 1e-36 share of another state's noise (which the
        U-D factors would carry as a 1e36 regression coefficient).
        """
        out: list = [None] * len(tables)
        pending = []
        for k, tr in enumerate(tables):
            key = (id(tr.qd_cc), id(tr.qd_cd), id(tr.qd_dd))
            hit = self._noise_cache.get(key)
            if hit is not None and hit[0] is tr.qd_cc:
                out[k] = hit[1]
            else:
                pending.append((k, key, tr))
        if not pending:
            return out
        nc, p = self.nc, self.dperm
        trs = [tr for _k, _key, tr in pending]
        qcc = stack_transitions(trs, "qd_cc").reshape(len(pending), nc, nc)
        qcd = stack_transitions(trs, "qd_cd").reshape(len(pending), nc, len(p))[:, :, p]
        qdd = stack_transitions(trs, "qd_dd").reshape(len(pending), len(p))[:, p]
        support = np.concatenate([np.diagonal(qcc, axis1=1, axis2=2) > 0, qdd > 0], axis=1)
        groups: dict[bytes, list[int]] = {}
        for j, row in enumerate(support):
            groups.setdefault(row.tobytes(), []).append(j)
        for members in groups.values():
            idx = np.array(members)
            S = np.flatnonzero(support[members[0]]).astype(np.int64)
            sc, sd = S[S < nc], S[S >= nc] - nc
            m = len(S)
            Q = np.zeros((len(idx), m, m))
            a = len(sc)
            Q[:, :a, :a] = qcc[idx[:, None, None], sc[None, :, None], sc[None, None, :]]
            x = qcd[idx[:, None, None], sc[None, :, None], sd[None, None, :]]
            Q[:, :a, a:] = x
            Q[:, a:, :a] = np.swapaxes(x, 1, 2)
            Q[:, np.arange(a, m), np.arange(a, m)] = qdd[idx[:, None], sd[None, :]]
            if m:
                Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
                G, g = ud_factor(Q) if len(idx) > 1 else (x[None] for x in ud_factor(Q[0]))
            else:
                G, g = np.zeros((len(idx), 0, 0)), np.zeros((len(idx), 0))
            g = np.clip(g, 0.0, None)
            for j, jj in enumerate(members):
                k, key, tr = pending[jj]
                out[k] = (S, G[j], g[j])
                if len(self._noise_cache) > 64:
                    self._noise_cache.clear()
                self._noise_cache[key] = (tr.qd_cc, out[k])  # keep qd_cc alive so its id stays unique
        return out

    def _noise_factor(self, tr):
        """U-D factors (G, g) of Qd on its support S (kernel order): Qd_SS = G diag(g) G^T."""
        return self._noise_factors([tr])[0]
