"""The time line of the fast filter-chain covariance run by few compiled calls
(:func:`navsofe.estimation.chain_fast.run_fast`; docs/architectures.md §3).

The chain's time line is written once as operations (:mod:`navsofe.estimation._chain_driver`:
propagate a step, the first filter's update, the second filter's update, record an output),
with every epoch's tables formed before the loop: the first filter's rows
(:class:`~navsofe.estimation.chain_fast._FirstRows`) and the second filter's
(:class:`~navsofe.estimation.chain_fast._SecondRows`: unwhitened, with their R as a linear map
of the first filter's covariance where the measurement declares one, ``noise_form``; whitened
once where the measurement is constant). The step tables are formed a segment at a time: a
discretisation window of :class:`~navsofe.estimation.chain_fast._Planned` as it is, the
transitions of a time-invariant model once per step length. One compiled call runs a segment:
the steps and updates between the points where Python must act (a window's end, a truth reset,
a second-filter measurement whose R is only a callback). The records (PEE, P1, P2, mean) go
into preallocated arrays; the derived outputs and residual sigmas are formed from them after
the loop. The same numbers as the step-by-step loop
(:func:`~navsofe.estimation.chain_fast.run_steps`) to round-off.
"""

from __future__ import annotations

import numpy as np

from navsofe.estimation import _chain_driver as driver
from navsofe.estimation import _chain_kernels as kernels

__all__ = ["run_driver", "step_plan"]

#: operations that Python runs between the compiled segments
_RESET, _PY_SECOND = 4, 5

#: steps whose tables are formed at a time where no discretisation window bounds a segment
_SEGMENT = 512


def step_plan(c) -> tuple[list, np.ndarray]:
    """The chain's propagation steps [(start, length)] [s] (as
    :func:`~navsofe.estimation.problem.substeps` between its events, the same numbers, formed
    together) and the number of steps before each event (E,)."""
    t_ev = np.array([0.0] + [tev for tev, *_ in c.events], dtype=float)
    t_ev[0] = c.prep.problem.t0
    t_prev, span = t_ev[:-1], t_ev[1:] - t_ev[:-1]
    dt = c.step_limit
    if np.isfinite(dt):
        n = np.maximum(1, np.ceil(span / dt - 1e-9)).astype(np.int64)
    else:
        n = np.ones(len(span), dtype=np.int64)
    n[span <= 1e-12] = 0
    h = span / np.maximum(n, 1)
    e = np.repeat(np.arange(len(n)), n)
    k = np.arange(len(e)) - np.repeat(np.cumsum(n) - n, n)
    plan = np.stack([t_prev[e] + k * h[e], h[e]], axis=1)
    return plan.tolist(), n


class _Ops:
    """The chain's time line as operations (``ops`` (N, 3): code, a, b), the time of each, the
    step plan, and the second filter's updates (``items`` (U, 4): rows q0, q1 of the second
    filter's tables, mode (0: rows as they are, 1: R formed in the kernel), first residual)."""

    def __init__(self, c, rows1, rows2, counts: np.ndarray) -> None:
        ops: list[tuple[int, int, int]] = []
        times: list[float] = []
        items: list[tuple[int, int, int, int]] = []
        scale: list[float] = []
        #: per second-filter update in time-line order: (t, name, comps, item or -1, python key)
        self.scal: list[tuple] = []
        w = 0
        k = 0
        span2 = rows2.kernel_rows
        for e, ((tev, ev, upd2), n) in enumerate(zip(c.events, counts.tolist(), strict=True)):
            if n:
                ops.extend([(driver.PROPAGATE, q, 0) for q in range(k, k + n)])
                k += n
            if ev is not None and ev.reset:
                ops.append((_RESET, e, 0))
            for i, _comps in (ev.updates if ev is not None else ()):
                ops.append((driver.FIRST, *rows1.span[i, tev]))
            for p, (j, comps) in enumerate(upd2):
                name = c.sec.measurements[j].name
                span = span2(j, tev)
                if span is None:  # its R only by the measurement's callback: Python
                    ops.append((_PY_SECOND, e, p))
                    self.scal.append((tev, name, comps, -1, (e, p)))
                    continue
                q0, q1, mode, s = span
                ops.append((driver.SECOND, len(items), 0))
                self.scal.append((tev, name, comps, len(items), None))
                items.append((q0, q1, mode, w))
                scale.append(s)
                w += q1 - q0
            if ev is not None and ev.output is not None:
                ops.append((driver.RECORD, ev.output, 0))
            times.extend([tev] * (len(ops) - len(times)))
        self.ops = np.array(ops, dtype=np.int64).reshape(-1, 3)
        self.times = times
        self.items = np.array(items, dtype=np.int64).reshape(-1, 4)
        self.scale = np.array(scale, dtype=float)
        self.n_res = w
        self.python = np.flatnonzero(self.ops[:, 0] >= _RESET)
        self.props = np.flatnonzero(self.ops[:, 0] == driver.PROPAGATE)


def _view(plan, k: int):
    """(items, index, lo) of the discretisation window of a :class:`_Planned` that holds step
    k, or None (its tables then step by step)."""
    plan(k)
    items, index, lo = (getattr(plan, a, None) for a in ("items", "index", "lo"))
    if items is None or index is None or lo is None or not lo <= k < lo + len(index):
        return None
    return items, index, lo


def _unique(tables: list) -> tuple[list, np.ndarray]:
    """The distinct tables (by identity) of a list and each one's place among them."""
    seen: dict[int, int] = {}
    out: list = []
    idx = np.empty(len(tables), dtype=np.int64)
    for i, x in enumerate(tables):
        j = seen.get(id(x))
        if j is None:
            j = seen[id(x)] = len(out)
            out.append(x)
        idx[i] = j
    return out, idx


def _stack_truth(tables: list) -> tuple:
    """Truth tables (phi_cc, phi_drv, drv, lam, qcc, qcd, qdd) stacked, on the union of their
    driver columns (a table's other columns zero)."""
    drv = tables[0][2]
    if all(np.array_equal(t[2], drv) for t in tables):
        phi_drv = np.stack([t[1] for t in tables])
    else:
        drv = np.unique(np.concatenate([t[2] for t in tables])).astype(np.int64)
        phi_drv = np.zeros((len(tables), tables[0][0].shape[0], len(drv)))
        for i, t in enumerate(tables):
            phi_drv[i][:, np.searchsorted(drv, t[2])] = t[1]
    st = [np.ascontiguousarray(np.stack([t[q] for t in tables]), dtype=float) for q in (0, 3, 4, 5, 6)]
    return st[0], np.ascontiguousarray(phi_drv, dtype=float), np.ascontiguousarray(drv, dtype=np.int64), *st[1:]


class _Steps:
    """The step tables of a segment (:meth:`tables`) and the first filter's nominal forcing."""

    def __init__(self, c, plans, tab, plan, nominal) -> None:
        self.c, self.plans, self.tab = c, plans, tab
        self.plan = plan
        self.K = len(plan)
        p1 = c.prep.problem
        dyns = (p1.truth.dynamics, p1.filter.system.dynamics, c.d2)
        #: the step-by-step tables depend on the step length alone (one per length, kept)
        self.by_length = all(d.time_invariant for d, p in zip(dyns, plans, strict=True) if p is None)
        self.kept: dict[float, tuple] = {}
        n1 = c.n1
        if nominal is not None:
            self.d1_mode, self.s0, self.s1 = 1, _c(nominal[0]), _c(nominal[1])
        elif c.nominal is not None:  # d1 per step (Python), as _Chain.forcing
            self.d1_mode, self.s0, self.s1 = 2, np.zeros((1, n1)), np.zeros((self.K, n1))
        else:
            self.d1_mode, self.s0, self.s1 = 0, np.zeros((1, n1)), np.zeros((1, n1))

    def _step(self, k: int, ts: float, h: float, need) -> tuple:
        """(truth, first, second) tables of step k where ``need`` (the others None), as
        :func:`~navsofe.estimation.chain_fast._step_tables`."""
        if self.by_length:
            hit = self.kept.get(h)
            if hit is not None:
                return hit
        c, tab = self.c, self.tab
        plan_t, plan_1, plan_2 = self.plans
        tt = f1 = f2 = None
        if plan_t is None:
            tr_t, tr_1 = c.prep.transitions(ts, h)
        elif plan_1 is None and need[1]:
            fdyn = c.prep.problem.filter.system.dynamics
            tr_1 = c.prep.disc_f(*fdyn.matrices(ts + 0.5 * h), h)
        if need[0]:
            tt = plan_t(k) if plan_t is not None else tab.truth(tr_t)
        if need[1]:
            f1 = plan_1(k) if plan_1 is not None else tab.dense(tr_1)
        if need[2]:
            f2 = plan_2(k) if plan_2 is not None else tab.dense(c.second_transition(ts, h))
        out = (tt, f1, f2)
        if self.by_length and len(self.kept) < 64:
            self.kept[h] = out
        return out

    def tables(self, k0: int) -> tuple:
        """(k1, truth tables, (Phi_1, Qd_1), (Phi_2, Qd_2), tab (k1 - k0, 3)) of steps k0:k1."""
        k1 = min(self.K, k0 + _SEGMENT)
        views = []
        for p in self.plans:
            v = _view(p, k0) if p is not None else None
            views.append(v)
            if v is not None:
                k1 = min(k1, v[2] + len(v[1]))
        need = tuple(v is None for v in views)
        per = [self._step(k, *self.plan[k], need) for k in range(k0, k1)] if any(need) else None
        out, idx = [], []
        for q, v in enumerate(views):
            if v is not None:
                items, index, lo = v
                out.append(items if q == 0 else tuple(items))
                idx.append(np.asarray(index[k0 - lo:k1 - lo], dtype=np.int64))
                continue
            uniq, i = _unique([s[q] for s in per])
            out.append(_stack_truth(uniq) if q == 0 else tuple(_c(np.stack([u[r] for u in uniq])) for r in (0, 1)))
            idx.append(i)
        tab = np.ascontiguousarray(np.stack(idx, axis=1), dtype=np.int64)
        if self.d1_mode == 2:
            phi1 = out[1][0]
            for k in range(k0, k1):
                d = self.c.forcing(*self.plan[k], phi1[tab[k - k0, 1]])
                self.s1[k] = 0.0 if d is None else d
        return k1, out[0], out[1], out[2], tab

    def empty(self) -> tuple:
        """Tables of no step (a segment of updates only)."""
        c = self.c
        nc, nd = c.prep.st.nc, c.nt - c.prep.st.nc
        z = np.zeros
        truth = (z((0, nc, nc)), z((0, nc, 0)), z(0, dtype=np.int64), z((0, nd)), z((0, nc, nc)), z((0, nc, nd)),
                 z((0, nd)))
        return truth, (z((0, c.n1, c.n1)), z((0, c.n1, c.n1))), (z((0, c.n2, c.n2)), z((0, c.n2, c.n2))), \
            z((0, 3), dtype=np.int64)


def run_driver(c, J, out, plan, counts, plans, nominal, rows1, rows2, tab, progress) -> int:
    """Run the chain's time line on the joint covariance ``J`` (:class:`~navsofe.estimation.
    chain_fast._Joint`, in place) by compiled segments (module docstring), recording into
    ``out`` (:class:`~navsofe.estimation.chain._Outputs`).

    Parameters
    ----------
    c : _Chain
        The chain.
    J : _Joint
        Its joint covariance, mean and the filters' own covariances at the start.
    out : _Outputs
        Takes the records and the residual sigmas.
    plan, counts : list, ndarray
        The steps and the number before each event (:func:`step_plan`).
    plans : tuple
        The :class:`_Planned` tables (or None) of truth, first and second filter.
    nominal : tuple or None
        The first filter's nominal at the steps' starts and ends.
    rows1, rows2 : _FirstRows, _SecondRows
        The filters' rows.
    tab : _Tables
        Transition tables kept by identity.
    progress : callable or None
        Called with the time reached [s] after each segment.

    Returns
    -------
    int
        The number of updates met with h P h^T + r <= 0.
    """
    from navsofe.estimation.problem import gc_paused

    with gc_paused():  # the time line's many small lasting objects (operations, records)
        return _run(c, J, out, plan, counts, plans, nominal, rows1, rows2, tab, progress)


def _run(c, J, out, plan, counts, plans, nominal, rows1, rows2, tab, progress) -> int:
    ops = _Ops(c, rows1, rows2, counts)
    steps = _Steps(c, plans, tab, plan, nominal)
    K, N = steps.K, len(ops.ops)
    nE = c.n1 + c.n2
    ko = len(c.prep.output_times)
    rec = (np.zeros((ko, nE, nE)), np.zeros((ko, c.n1, c.n1)), np.zeros((ko, c.n2, c.n2)), np.zeros((ko, nE)))
    res, res_t = np.full(ops.n_res, np.nan), np.full(ops.n_res, np.nan)
    second = (ops.items, ops.scale, rows2.A2, rows2.H2, rows2.G2, rows2.R02, rows2.rt2, rows2.rf2, res, res_t)
    first = (rows1.ax, rows1.hf, _c(rows1.rt), _c(rows1.rf))
    blocks = J.blocks()
    py_res: dict = {}
    nonpos = 0
    o = 0
    while o < N:
        code = int(ops.ops[o, 0])
        if code == _RESET:
            for idx, cov in c.prep.resets(ops.times[o])[0]:
                J.reset(idx, cov)
            o += 1
            continue
        if code == _PY_SECOND:
            tev, _ev, upd2 = c.events[int(ops.ops[o, 1])]
            j = upd2[int(ops.ops[o, 2])][0]
            a, hf, rt, rf = rows2.rows(j, tev, J.P1)
            r, r_t = np.empty(len(rf)), np.empty(len(rf))
            nonpos += kernels.update_chain(*blocks, J.P2, c.n1, a, _c(hf), _c(rf), _c(rt), r, r_t)
            py_res[int(ops.ops[o, 1]), int(ops.ops[o, 2])] = (r, r_t)
            o += 1
            continue
        i = int(np.searchsorted(ops.python, o))
        end = int(ops.python[i]) if i < len(ops.python) else N
        k0 = int(np.searchsorted(ops.props, o))
        if k0 < K and ops.props[k0] < end:
            k1, tt, f1, f2, idx = steps.tables(k0)
            if k1 < K:
                end = min(end, int(ops.props[k1]))
        else:
            tt, f1, f2, idx = steps.empty()
        bad, where = driver.run_ops(ops.ops, o, end, *blocks, J.P1, J.P2, J.Tr, *J.maps, *tt, *f1, *f2, idx, k0,
                                    steps.d1_mode, steps.s0, steps.s1, *first, *second, *rec)
        if where >= 0:
            raise np.linalg.LinAlgError(f"filter chain: the second filter's R is not positive definite at "
                                        f"t = {ops.times[where]} s")
        nonpos += bad
        o = end
        if progress is not None:
            progress(ops.times[o - 1])
    _record(c, out, ops, rec, res, res_t, py_res)
    return nonpos


def _record(c, out, ops, rec, res, res_t, py_res) -> None:
    """The outputs and the second filter's residual sigmas into ``out``."""
    sel = ops.ops[:, 0] == driver.RECORD
    ks = ops.ops[sel, 1]
    times = np.asarray(ops.times, dtype=float)[sel]
    out.record_many(ks, times, rec[0][ks], rec[1][ks], rec[2][ks], rec[3][ks])
    t_, ty, co, s, st = [], [], [], [], []
    for tev, name, comps, u, key in ops.scal:
        if u >= 0:
            q0, q1, _mode, w = ops.items[u]
            m = int(q1 - q0)
            s.append(res[w:w + m])
            st.append(res_t[w:w + m])
        else:
            r, r_t = py_res[key]
            m = len(r)
            s.append(r)
            st.append(r_t)
        t_.extend([tev] * m)
        ty.extend([name] * m)
        co.extend(comps[q] if q < len(comps) else str(q) for q in range(m))
    s = np.concatenate(s) if s else np.zeros(0)
    st = np.concatenate(st) if st else np.zeros(0)
    out.scalars_many(t_, ty, co, s, st)


def _c(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)
