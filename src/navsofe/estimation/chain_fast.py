"""The fast covariance analysis of a filter chain (path ``"compiled"`` of
:func:`navsofe.estimation.chain.run_chain_covariance`; docs/architectures.md).

The same joint state [x; e1; e2] and the same equations as the reference
(:func:`navsofe.estimation.chain._covariance`), on compiled steps that use the transition's
structure (:mod:`navsofe.estimation._chain_kernels`): the truth's Phi in block form (coupled
rows, the diagonal of the Markov states, the few columns that drive the coupled ones), the
sparse maps W_x = [T1; Tx] and W_s = [T1; S] instead of the dense A_Ex the reference rebuilds
at every step, and scalar updates that touch only the errors' rows. The first filter's vector
measurements take the same vector update as in the reference (gain from the Cholesky factor
of H P1 H^T + R, Joseph form), the second filter's sequential scalar Joseph updates.
"""

from __future__ import annotations

import numpy as np

from navsofe.estimation import _chain_kernels as kernels
from navsofe.estimation.chain import _JointCovariance
from navsofe.estimation.problem import substeps

__all__ = ["run_fast"]

class _Tables:
    """Kernel arrays of each transition, kept while the same Transition object recurs."""

    def __init__(self) -> None:
        self._t: dict[int, tuple] = {}
        self._f: dict[int, tuple] = {}

    def truth(self, tr) -> tuple:
        """(phi_cc, phi_drv, drv, lam, qcc, qcd, qdd) of a truth transition."""
        hit = self._t.get(id(tr))
        if hit is not None and hit[0] is tr:
            return hit[1]
        drv = np.flatnonzero(np.any(tr.phi_cd != 0, axis=0)).astype(np.int64)
        arrays = (np.ascontiguousarray(tr.phi_cc, dtype=float), np.ascontiguousarray(tr.phi_cd[:, drv], dtype=float),
                  drv, np.ascontiguousarray(tr.lam, dtype=float), np.ascontiguousarray(tr.qd_cc, dtype=float),
                  np.ascontiguousarray(tr.qd_cd, dtype=float), np.ascontiguousarray(tr.qd_dd, dtype=float))
        if len(self._t) > 16:
            self._t.clear()
        self._t[id(tr)] = (tr, arrays)
        return arrays

    def dense(self, tr) -> tuple:
        """(Phi, Qd) dense (internal order) of a filter's transition."""
        hit = self._f.get(id(tr))
        if hit is not None and hit[0] is tr:
            return hit[1]
        arrays = (np.ascontiguousarray(tr.phi()), np.ascontiguousarray(tr.qd()))
        if len(self._f) > 16:
            self._f.clear()
        self._f[id(tr)] = (tr, arrays)
        return arrays


class _Planned:
    """Kernel arrays of a time-varying model's steps along the chain's step plan, discretised a
    window at a time from its vectorised entries (:func:`~navsofe.estimation.batch_discretize.
    discretize_blocks`, the compiled series: the reference's planned discretiser computes the
    same steps one :class:`~navsofe.estimation.discretize.Transition` at a time, and the
    step-by-step Van Loan one where only the driver columns change: equal to round-off).

    For a model whose ``entries_at`` touches no state (``Dynamics.pure_entries``) the windows
    are computed ahead in the background (:func:`~navsofe.estimation.kernel_threads.
    prefetch_pool`): the first one from construction on (while the chain's rows are formed),
    the next one whenever a window is taken up, so that the discretisation overlaps the
    compiled steps on the second core (the same numbers: a window is a pure function of its
    steps)."""

    def __init__(self, dynamics, structure, plan, dense: bool, window: int = 256) -> None:
        from navsofe.estimation.kernel_threads import prefetch_pool

        self.dynamics, self.structure, self.dense, self.window = dynamics, structure, dense, window
        self.plan = np.asarray(plan, dtype=float).reshape(-1, 2)
        self.lo, self.items, self.index, self.cache = 0, None, np.zeros(0, dtype=np.int64), {}
        self._pool = prefetch_pool() if getattr(dynamics, "pure_entries", False) else None
        self._ahead: tuple | None = None  # (first step, future) of the window computed ahead
        self._start(0)

    def __call__(self, k: int) -> tuple:
        """The arrays of step k of the plan: truth (phi_cc, phi_drv, drv, lam, qcc, qcd, qdd), or
        a filter's dense (Phi, Qd) (internal order)."""
        if self.items is None or not (self.lo <= k < self.lo + len(self.index)):
            self._compute(k)
        j = int(self.index[k - self.lo])
        hit = self.cache.get(j)
        if hit is None:
            if self.dense:
                hit = (self.items[0][j], self.items[1][j])
            else:
                phi_cc, phi_drv, drv, lam, qcc, qcd, qdd = self.items
                hit = (phi_cc[j], phi_drv[j], drv, lam[j], qcc[j], qcd[j], qdd[j])
            self.cache[j] = hit
        return hit

    def _start(self, k: int) -> None:
        """Start the window from step k in the background (where there is one)."""
        if self._pool is not None and k < len(self.plan):
            self._ahead = (k, self._pool.submit(self._window, k))

    def _compute(self, k: int) -> None:
        ahead, self._ahead = self._ahead, None
        if ahead is not None and ahead[0] == k:
            index, items = ahead[1].result()
        else:
            if ahead is not None:  # a window not asked for (steps out of plan order): let it finish
                ahead[1].result()
            index, items = self._window(k)
        self.lo, self.index, self.items, self.cache = k, index, items, {}
        self._start(k + len(index))

    def _window(self, k: int) -> tuple:
        """(index, items) of the window from step k: the step -> item map and the kernel arrays
        (a pure function of the plan's steps: safe in a background thread)."""
        from navsofe.estimation.batch_discretize import blocks_from_entries, discretize_blocks

        steps = self.plan[k:k + self.window]
        h = np.ascontiguousarray(steps[:, 1])
        A, B, lam, Qcc, q = blocks_from_entries(self.dynamics.entries_at(steps[:, 0] + 0.5 * h), self.structure)
        index = np.zeros(len(h), dtype=np.int64)
        if _all_equal((A, B, lam, Qcc, q, h)):  # the same model and step throughout: one step
            b = discretize_blocks(*(x[:1] for x in (A, B, lam, Qcc, q, h)))
        else:
            index = np.arange(len(h))
            b = _affine_quiet(A, B, lam, Qcc, q, h)
            if b is None:
                b = discretize_blocks(A, B, lam, Qcc, q, h)
        c = self.structure.nc
        if self.dense:
            K, n = len(b.lam), self.structure.n
            Phi = np.zeros((K, n, n))
            Qd = np.zeros((K, n, n))
            Phi[:, :c, :c] = b.phi_cc
            Phi[:, :c, c:] = b.phi_cd
            d = np.arange(c, n)
            Phi[:, d, d] = b.lam
            Qd[:, :c, :c] = b.qd_cc
            Qd[:, :c, c:] = b.qd_cd
            Qd[:, c:, :c] = np.swapaxes(b.qd_cd, 1, 2)
            Qd[:, d, d] = b.qd_dd
            return index, (Phi, Qd)
        drv = np.flatnonzero(np.any(b.phi_cd != 0, axis=(0, 1))).astype(np.int64)
        return index, (np.ascontiguousarray(b.phi_cc), np.ascontiguousarray(b.phi_cd[:, :, drv]), drv,
                       np.ascontiguousarray(b.lam), np.ascontiguousarray(b.qd_cc), np.ascontiguousarray(b.qd_cd),
                       np.ascontiguousarray(b.qd_dd))


def _affine_quiet(A, B, lam, Qcc, q, h):
    """The window's transitions from two discretisations where only F_cd varies, affinely along
    the window, in the columns of noise-free drivers (a vehicle at rest with the LN-93 trend
    states, whose columns of F grow as t): there Phi_cd[:, j] = Psi(lambda_j) F_cd[:, j] with
    Psi fixed by F_cc and lambda_j, and Qd does not involve those drivers
    (:mod:`~navsofe.estimation.batch_discretize`, step 4), so every step's Phi_cd is the first
    step's plus c_k times the difference of the last step's (c_k: the step's place on the line;
    the same numbers to round-off). None where that does not hold."""
    from navsofe.estimation.batch_discretize import TransitionBatch, discretize_blocks

    K = len(h)
    if K < 3 or not _all_equal((A, lam, Qcc, q, h)):
        return None
    D = B - B[:1]
    moving = np.any(D != 0, axis=(0, 1))
    if np.any(q[0, moving] != 0):  # a noisy driver's column moves: Qd would too
        return None
    B1 = D[-1]
    nn = float(np.sum(B1 * B1))
    if not nn > 0:
        return None
    ck = np.einsum("kij,ij->k", D, B1) / nn
    if np.max(np.abs(D - ck[:, None, None] * B1)) > 1e-13 * np.max(np.abs(B)):
        return None
    two = discretize_blocks(A[:2], np.stack([B[0], B[-1]]), lam[:2], Qcc[:2], q[:2], h[:2])
    if not all(np.array_equal(x[0], x[1]) for x in (two.phi_cc, two.lam, two.qd_cc, two.qd_cd, two.qd_dd)):
        return None
    phi_cd = two.phi_cd[:1] + ck[:, None, None] * (two.phi_cd[1] - two.phi_cd[0])[None]
    same = [np.repeat(x[:1], K, axis=0) for x in (two.phi_cc, two.lam, two.qd_cc, two.qd_cd, two.qd_dd)]
    return TransitionBatch(two.nc, same[0], phi_cd, *same[1:])


def _all_equal(arrays) -> bool:
    """Whether every array (K, ...) holds the same values at every k."""
    return all(bool(np.all(x == x[:1])) for x in arrays)


def _step_plan(c) -> list[tuple[float, float]]:
    """(start, length) [s] of every propagation step of the chain's time line."""
    plan = []
    t = c.prep.problem.t0
    for tev, *_ in c.events:
        plan.extend(substeps(t, tev, c.step_limit))
        t = tev
    return plan


def _nominal_forcing(c, plan):
    """The first filter's nominal at the start and the end of every step ((K, n1) each,
    internal order) from its vectorised ``nominal_states``, or None (no nominal, or only the
    per-time ``nominal_state``: :meth:`~navsofe.estimation.chain._Chain.forcing` per step)."""
    many = getattr(c.prep.problem.filter.system.dynamics, "nominal_states", None)
    if c.nominal is None or many is None or not plan:
        return None
    steps = np.asarray(plan, dtype=float)
    s0 = np.asarray(many(steps[:, 0]), dtype=float)[:, c.o_1]
    s1 = np.asarray(many(steps[:, 0] + steps[:, 1]), dtype=float)[:, c.o_1]
    return s0, s1


def _plans(c, plan):
    """(truth, first, second) :class:`_Planned` tables along the step plan, None for a model
    that the step-by-step path serves (time-invariant: one cached transition; or a rule other
    than the midpoint series, or no numba)."""
    from navsofe._numba import HAVE_NUMBA

    p1 = c.prep.problem
    ok = HAVE_NUMBA and p1.discretization == "series" and p1.time_rule == "midpoint"
    out = []
    for dyn, st, dense in ((p1.truth.dynamics, c.prep.st, False), (p1.filter.system.dynamics, c.prep.sf, True),
                           (c.d2, c.s2, True)):
        out.append(_Planned(dyn, st, plan, dense) if ok and not dyn.time_invariant and st.nc > 0 else None)
    return out


class _FirstRows:
    """The first filter's rows at every update of the time line, formed together: the truth part
    of a = [H_t - h1 T1, h1, 0] (``ax`` (R, n_t)), the filter's rows ``hf`` (R, n_1) and the
    true and filter noise variances (R,) of all scalars of all epochs, and ``span[i, t]`` the
    rows of pair i at t (as :meth:`~navsofe.estimation.chain._Chain.first_rows`). The rows of
    all epochs of a measurement come from one vectorised call where its truth and filter models
    have ``jacobians_at(times)`` (the receiver's rows: every channel at every epoch at once; the
    per-time ``jacobian`` otherwise)."""

    def __init__(self, c) -> None:
        from navsofe.estimation.problem import gc_paused

        with gc_paused():  # the span table: a key and a value per epoch
            self._build(c)

    def _build(self, c) -> None:
        from navsofe.estimation.problem import _constant

        self.c = c
        pr = c.prep
        times: dict[int, list[float]] = {}
        for tev, ev, _upd2 in c.events:
            for i, _comps in (ev.updates if ev is not None else ()):
                times.setdefault(i, []).append(tev)
        parts, self.span = [], {}
        lo = 0
        for i, ts in times.items():
            mt, mf = pr.pairs[i]
            if _constant(mt) and _constant(mf):  # one row set for every epoch
                a, hf, rt, rf = c.first_rows(i, ts[0])
                parts.append((None, a[:, :c.nt], hf, rt, rf))
                self.span.update({(i, t): (lo, lo + len(rt)) for t in ts})
                lo += len(rt)
                continue
            cols, ax, hf, rt, rf, counts = _pair_rows(c, mt, mf, ts)
            parts.append((cols, ax, hf, rt, rf))
            ends = (lo + np.cumsum(counts)).tolist()
            self.span.update({(i, t): (a, b) for t, a, b in zip(ts, [lo, *ends[:-1]], ends, strict=True)})
            lo += len(rt)
        self.ax = np.zeros((lo, c.nt))  # the truth part of every row, filled on the columns each pair touches
        lo = 0
        for cols, ax, *_rest in parts:
            if cols is None:
                self.ax[lo:lo + len(ax)] = ax
            else:
                self.ax[lo:lo + len(ax), cols] = ax
            lo += len(ax)
        if parts:
            self.hf, self.rt, self.rf = (np.ascontiguousarray(np.concatenate([p[k] for p in parts])) for k in (2, 3, 4))
        else:
            self.hf, self.rt, self.rf = np.zeros((0, c.n1)), np.zeros(0), np.zeros(0)

    def rows(self, i: int, t: float) -> tuple:
        """(a (m, n), h1, r_t, r_f) of pair i at t, as ``first_rows``."""
        r0, r1 = self.span[i, t]
        c = self.c
        a = np.zeros((r1 - r0, c.n))
        a[:, :c.nt] = self.ax[r0:r1]
        a[:, c.nt:c.nt + c.n1] = self.hf[r0:r1]
        return a, self.hf[r0:r1], self.rt[r0:r1], self.rf[r0:r1]


class _SecondRows:
    """The second filter's rows at its updates, in one table (``A2``, ``H2``, ``G2``, ``R02``,
    ``rt2``, ``rf2``: the kernel's, :mod:`navsofe.estimation._chain_driver`). For a measurement
    with ``rows_many`` and ``filter_noise`` (the INS filter's receiver-output rows) the rows of
    all its epochs formed together, unwhitened, a0 = [Cx + Cr T1 - h2 S, h2 Tr - Cr, h2]; at each
    epoch only its R (from the first filter's covariance then) and the whitening (as
    ``_whiten``; in the kernel where it declares ``noise_form`` and its true noise is zero:
    R = 0.5 (Q + Q^T) + R0, Q = s G P1 G^T, G and R0 per epoch). A constant measurement's rows,
    whitened once, lead the table; the others by :meth:`~navsofe.estimation.chain._Chain.second_rows`."""

    def __init__(self, c) -> None:
        self.c = c
        times: dict[int, list[float]] = {}
        for tev, _ev, upd2 in c.events:
            for j, _comps in upd2:
                times.setdefault(j, []).append(tev)
        heads, blocks = {}, []
        for j, ts in times.items():
            m = c.sec.measurements[j]
            if m.constant:  # rows and R never change: whitened once (at the first filter's prior)
                heads[j] = c.second_rows(j, ts[0], c.prep.filter_initial())[:4]
                continue
            if m.rows_many is None or m.filter_noise is None:
                continue
            Cx, Cr, Rt, h2 = (np.asarray(x, dtype=float) for x in m.rows_many(ts))
            blocks.append((j, ts, m, Cx, Cr[..., c.o_1], Rt, h2[..., c.o_2]))
        nh = sum(len(x[2]) for x in heads.values())
        total = nh + sum(b[6].shape[0] * b[6].shape[1] for b in blocks)
        mmax = max([b[6].shape[1] for b in blocks], default=1)
        self.A2, self.H2 = np.zeros((total, c.n)), np.zeros((total, c.n2))
        self.G2, self.R02 = np.zeros((total, c.n1)), np.zeros((total, mmax))
        self.rt2, self.rf2 = np.zeros(total), np.zeros(total)
        #: (j, t) -> (epoch k of j's block, its first row in the table)
        self.tab: dict = {}
        self._heads: dict = {}
        self._blocks: dict = {}
        lo = 0
        for j, (a, h2, rt, rf) in heads.items():
            sl = slice(lo, lo + len(rt))
            self.A2[sl], self.H2[sl], self.rt2[sl], self.rf2[sl] = a, h2, rt, rf
            self._heads[j] = (lo, lo + len(rt), 0, 0.0)
            lo += len(rt)
        for j, ts, m, Cx, Cr, Rt, h2 in blocks:
            K, q = h2.shape[:2]
            a0 = self.A2[lo:lo + K * q]
            Cr2, h22, Cx2 = Cr.reshape(K * q, c.n1), h2.reshape(K * q, c.n2), Cx.reshape(K * q, c.nt)
            # the truth part on the columns that Cx (model order), T1 or S touch (the rest zero)
            U = np.flatnonzero(np.any(c.T1 != 0, axis=0) | np.any(c.S != 0, axis=0)
                               | np.any(Cx2 != 0, axis=0)[c.o_t])
            a0[:, U] = Cx2[:, c.o_t[U]] + Cr2 @ c.T1[:, U] - h22 @ c.S[:, U]
            a0[:, c.nt:c.nt + c.n1] = h22 @ c.Tr - Cr2
            a0[:, c.nt + c.n1:] = h22
            self.H2[lo:lo + K * q] = h22
            form = getattr(m, "noise_form", None)
            form = form(ts) if form is not None and not np.any(Rt) else None
            self.tab.update(zip(((j, t) for t in ts), zip(range(K), range(lo, lo + K * q, q), strict=True), strict=True))
            self._blocks[j] = (a0.reshape(K, q, c.n), h2, Rt, m, None if form is None else float(form[0]))
            if form is not None:
                self.G2[lo:lo + K * q] = np.asarray(form[1], dtype=float)[..., c.o_1].reshape(K * q, c.n1)
                self.R02[lo:lo + K * q, :q] = np.asarray(form[2], dtype=float).reshape(K * q, q)
            lo += K * q

    def kernel_rows(self, j: int, t: float):
        """(q0, q1, mode, s) of measurement j's update at t in the table (mode 0: whitened rows,
        1: R formed in the kernel with factor s), or None (its R by the measurement's callback)."""
        hit = self._heads.get(j)
        if hit is not None:
            return hit
        hit = self.tab.get((j, t))
        if hit is None:
            return None
        b = self._blocks[j]
        return None if b[4] is None else (hit[1], hit[1] + b[1].shape[1], 1, b[4])

    def rows(self, j: int, t: float, P1: np.ndarray) -> tuple:
        """(a, h2, r_t, r_f) of measurement j at t given the first filter's covariance P1 (internal order)."""
        from navsofe.estimation.chain import _whiten

        hit = self.tab.get((j, t))
        if hit is None:
            return self.c.second_rows(j, t, P1)[:4]
        k = hit[0]
        a0, h2, Rt, m, _s = self._blocks[j]
        inv = self.c.inv_1
        return _whiten(a0[k], h2[k], Rt[k], m.filter_noise(t, P1[np.ix_(inv, inv)]))


def _pair_rows(c, mt, mf, ts: list) -> tuple:
    """(cols, H_t - h1 T1, h1, r_t, r_f, rows per epoch) of a measurement pair at the epochs ts
    (internal orders, whitened): the truth part on its internal columns ``cols`` only where the
    measurements give their rows on the columns they touch (``stacked_columns``: the receiver's
    few per channel), else on every column (cols None)."""
    from navsofe.estimation.chain import _whiten

    pr = c.prep
    ct, cf = _stacked_columns(mt, ts), _stacked_columns(mf, ts)
    if ct is not None and cf is not None and np.array_equal(ct[2], cf[2]):
        dt, df = _stacked_noise(mt, ts), _stacked_noise(mf, ts)
        if dt is not None and df is not None:  # diagonal R: no whitening
            return (*_columns_minus_filter(c, ct, cf), dt.astype(float), df.astype(float), ct[2].tolist())
    st, sf = _stacked(mt, ts), _stacked(mf, ts)
    if st is not None and sf is not None and np.array_equal(st[1], sf[1]):  # all epochs' rows in one array
        Ht, Hf, counts = st[0][:, pr.st.order], sf[0][:, pr.sf.order], st[1].tolist()
        dt, df = _stacked_noise(mt, ts), _stacked_noise(mf, ts)
    else:
        Ht = _rows_at(mt, ts)
        Hf = _rows_at(mf, ts)
        counts = [len(np.atleast_2d(h)) for h in Ht]
        Ht = np.concatenate([np.atleast_2d(h) for h in Ht])[:, pr.st.order]
        Hf = np.concatenate([np.atleast_2d(h) for h in Hf])[:, pr.sf.order]
        dt, df = _diagonal_noise(mt, ts), _diagonal_noise(mf, ts)
        dt, df = (None if d is None else np.concatenate(d) for d in (dt, df))
    if dt is not None and df is not None:  # diagonal R (the receiver's channels): no whitening
        rt, rf = dt.astype(float), df.astype(float)
    else:
        rt, rf = np.empty(len(Ht)), np.empty(len(Ht))
        lo = 0
        for t, m in zip(ts, counts, strict=True):
            Rt, Rf = np.atleast_2d(mt.noise(t)), np.atleast_2d(mf.noise(t))
            sl = slice(lo, lo + m)
            Ht[sl], Hf[sl], rt[sl], rf[sl] = _whiten(Ht[sl], Hf[sl], Rt, Rf)
            lo += m
    Ht -= Hf @ c.T1
    return None, Ht, Hf, rt, rf, counts


def _columns_minus_filter(c, ct, cf) -> tuple:
    """(cols, H_t - h1 T1 on cols, h1) in internal orders from the truth's and the filter's rows
    on the columns they touch (``stacked_columns``): cols are the truth's and those of T1's
    nonzero columns, every other column of H_t - h1 T1 zero."""
    pr = c.prep
    Hf = np.zeros((len(cf[1]), c.n1))
    Hf[:, pr.sf.inverse[cf[0]]] = cf[1]
    tcols = pr.st.inverse[ct[0]]
    mcols = np.flatnonzero(np.any(c.T1 != 0, axis=0))
    cols = np.union1d(tcols, mcols)
    V = np.zeros((len(Hf), len(cols)))
    V[:, np.searchsorted(cols, tcols)] = ct[1]
    if len(mcols):
        V[:, np.searchsorted(cols, mcols)] -= Hf @ c.T1[:, mcols]
    return cols, V, Hf


def _stacked_columns(m, times):
    """``stacked_columns(times)`` (cols (q,), rows (R, q), rows per time) of a measurement, or None."""
    f = getattr(m, "stacked_columns", None)
    return None if f is None else f(times)


def _rows_at(m, times) -> list:
    """A measurement's nominal rows at many times (model order): ``jacobians_at`` where it has it."""
    many = getattr(m, "jacobians_at", None)
    return many(times) if many is not None else [m.jacobian(None, t) for t in times]


def _stacked(m, times):
    """``stacked_jacobians(times)`` (rows (R, n), rows per time) of a measurement, or None."""
    f = getattr(m, "stacked_jacobians", None)
    return None if f is None else f(times)


def _stacked_noise(m, times):
    """``stacked_noise(times)`` (R,) of a measurement with diagonal R, or None."""
    f = getattr(m, "stacked_noise", None)
    return None if f is None else f(times)


def _diagonal_noise(m, times) -> list | None:
    """``diagonal_noise_at(times)`` of a measurement whose R is diagonal, else None."""
    f = getattr(m, "diagonal_noise_at", None)
    return None if f is None else f(times)


def _sparse_rows(W: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """W in sparse rows: (ptr, col, val), row i holding col/val[ptr[i]:ptr[i + 1]]."""
    r, c = np.nonzero(W)
    ptr = np.searchsorted(r, np.arange(W.shape[0] + 1)).astype(np.int64)
    return ptr, c.astype(np.int64), np.ascontiguousarray(W[r, c], dtype=float)


class _Joint:
    """The joint covariance of [x; e1; e2] (truth internal order) in blocks Pxx, PEx, PEE, and its mean."""

    def __init__(self, c) -> None:
        from navsofe.estimation.chain import _initial

        P, m, P1, P2, _G = _initial(c)
        nt = c.nt
        self.nt = nt
        self.Pxx = np.ascontiguousarray(P[:nt, :nt])
        self.PEx = np.ascontiguousarray(P[nt:, :nt])
        self.PEE = np.ascontiguousarray(P[nt:, nt:])
        self.m = np.ascontiguousarray(m, dtype=float)
        self.P1 = np.ascontiguousarray(P1, dtype=float)
        self.P2 = np.ascontiguousarray(P2, dtype=float)
        self.Tr = np.ascontiguousarray(c.Tr, dtype=float)
        self.maps = (*_sparse_rows(np.vstack([c.T1, c.Tx])), *_sparse_rows(np.vstack([c.T1, c.S])))

    def blocks(self) -> tuple:
        return self.Pxx, self.PEx, self.PEE, self.m

    #: truth states drawn anew (a satellite change): the reference's, in place on the same blocks
    reset = _JointCovariance.reset


def _step_tables(c, plans, tab, nominal, k: int, ts: float, h: float) -> tuple:
    """The kernel arrays of step k over [ts, ts + h]: truth tables, (Phi_1, Qd_1), (Phi_2, Qd_2)
    and the first filter's nominal forcing d1 = s(t + h) - Phi_1 s(t) (None: zero)."""
    plan_t, plan_1, plan_2 = plans
    if plan_t is None:
        tr_t, tr_1 = c.prep.transitions(ts, h)
    elif plan_1 is None:
        fdyn = c.prep.problem.filter.system.dynamics
        tr_1 = c.prep.disc_f(*fdyn.matrices(ts + 0.5 * h), h)
    tt = plan_t(k) if plan_t is not None else tab.truth(tr_t)
    phi1, q1 = plan_1(k) if plan_1 is not None else tab.dense(tr_1)
    phi2, q2 = plan_2(k) if plan_2 is not None else tab.dense(c.second_transition(ts, h))
    if nominal is not None:  # as _Chain.forcing
        d1 = nominal[1][k] - phi1 @ nominal[0][k]
        d1 = d1 if np.any(d1) else None
    else:
        d1 = c.forcing(ts, h, phi1) if c.nominal is not None else None
    return tt, phi1, q1, phi2, q2, None if d1 is None else np.ascontiguousarray(d1, dtype=float)


def run_fast(c, progress, split: bool = False, steps: bool = False):
    """Covariance analysis of a prepared chain (:class:`navsofe.estimation.chain._Chain`) on
    compiled steps (module docstring), with the rows of both filters formed for the whole time
    line first (:class:`_FirstRows`, :class:`_SecondRows`), the time line run by few compiled
    calls (:func:`navsofe.estimation.chain_driver.run_driver`).

    Parameters
    ----------
    c : _Chain
        The chain's internal orders, maps and time line.
    progress : callable or None
        Called with the current time [s].
    split : bool
        Run the split covariance (:mod:`navsofe.estimation.chain_split`) where the chain has
        one (the first filter's group apart from the rest: a cascade); else the joint one below.
    steps : bool
        Run the joint one step by step from Python (:func:`run_steps`, the same numbers to
        round-off) instead of by compiled segments.

    Returns
    -------
    ChainResult
        The same outputs as the reference path (to round-off).
    """
    from navsofe.estimation.chain import _Outputs
    from navsofe.estimation.chain_driver import run_driver, step_plan
    from navsofe.estimation.problem import gc_paused

    plan, counts = step_plan(c)
    plans = _plans(c, plan)
    nominal = _nominal_forcing(c, plan)
    rows1 = _FirstRows(c)
    with gc_paused():  # a key and a value per epoch
        rows2 = _SecondRows(c)
    if split:
        from navsofe.estimation.chain_split import run_split, split_layout

        lay = split_layout(c, rows1)
        if lay is not None:
            return run_split(c, lay, plans, nominal, rows1, rows2, progress)
    if steps:
        return run_steps(c, progress, plans, nominal, rows1, rows2)
    J = _Joint(c)
    out = _Outputs(c)
    nonpos = run_driver(c, J, out, plan, counts, plans, nominal, rows1, rows2, _Tables(), progress)
    return out.result(nonpos, form=_FORM)


#: how the compiled chain computes (the result's ``form``)
_FORM = "filter chain: joint [x; e1; e2] covariance on compiled structured steps, Joseph-form scalar filter updates"


def run_steps(c, progress, plans, nominal, rows1, rows2):
    """The joint covariance of :func:`run_fast` step by step: Python calls the compiled step,
    update and record at every step and epoch (the driver's reference; the same numbers to
    round-off).

    Parameters
    ----------
    c : _Chain
        The chain.
    progress : callable or None
        Called with the current time [s].
    plans, nominal, rows1, rows2
        As :func:`run_fast` forms them.

    Returns
    -------
    ChainResult
        The outputs.
    """
    from navsofe.estimation.chain import _Outputs

    pr = c.prep
    J = _Joint(c)
    out = _Outputs(c)
    tab = _Tables()
    nonpos = 0
    t = pr.problem.t0
    blocks = J.blocks()
    zero_d1 = np.zeros(c.n1)
    k = 0
    for tev, ev, upd2 in c.events:
        for ts, h in substeps(t, tev, c.step_limit):
            tt, phi1, q1, phi2, q2, d1 = _step_tables(c, plans, tab, nominal, k, ts, h)
            k += 1
            kernels.propagate_chain(*blocks, *tt, phi1, phi2, J.Tr, *J.maps, zero_d1 if d1 is None else d1)
            kernels.propagate_filter(J.P1, phi1, q1)
            kernels.propagate_filter(J.P2, phi2, q2)
        t = tev
        if ev is not None and ev.reset:
            for idx, cov in pr.resets(tev)[0]:
                J.reset(idx, cov)
        for i, _comps in (ev.updates if ev is not None else ()):
            a, hf, rt, rf = rows1.rows(i, tev)
            nonpos += kernels.update_first(*blocks, J.P1, J.Tr, a, _c(hf), _c(rf), _c(rt))
        for j, comps in upd2:
            a, hf, rt, rf = rows2.rows(j, tev, J.P1)
            res, res_t = np.empty(len(rf)), np.empty(len(rf))
            nonpos += kernels.update_chain(*blocks, J.P2, c.n1, a, _c(hf), _c(rf), _c(rt), res, res_t)
            name = c.sec.measurements[j].name
            for q in range(len(rf)):
                out.scalar(tev, name, comps[q] if q < len(comps) else str(q), res[q], res_t[q])
        if ev is not None and ev.output is not None:
            out.record(ev.output, tev, J.PEE, J.P1, J.P2, J.m[c.nt:])
        if progress is not None:
            progress(tev)
    return out.result(nonpos, form=_FORM)


def _c(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)
