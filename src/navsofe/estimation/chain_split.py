"""The split covariance analysis of a filter chain: the first filter's group and the rest apart
(docs/architectures.md §3, "The split chain"; ``run_chain_covariance(..., path="split")``, opt-in:
the same outputs as the joint compiled chain, 4-15 % faster on the cascades, its kernels compiled
at first use).

The joint state zeta = [x; e1; e2] of :mod:`navsofe.estimation.chain` falls apart into

    F = [x_F; e1; e2_F]     the truth states the first filter sees, its error, and the second
                            filter's states that estimate the first filter's outputs (Tr != 0),
    L = [x_L; e2_L]         the rest (a cascade: the 93 LN-93 truth states, the INS filter's
                            LN-93 states),

F the connected closure of those seeds in the pattern of the joint transition and noise (the
truth's F and Qc patterns, the filters', T1, Tx, Tr). Between the second filter's updates the
joint transition is block-diagonal in (F, L) with independent noise, and the first filter's
updates (a = [H_t - h1 T1, h1, 0] and K = [0; k1; -Tr k1]) touch F only, so that

    P_FF+ = A_F P_FF A_F^T + Qd_F,      P_LL+ = A_L P_LL A_L^T + Qd_L,     P_FL+ = A_F P_FL A_L^T
    (first-filter update)  P_FF, P_FL <- (I - K_F a_F) [P_FF, P_FL], P_FF's Joseph terms

with A_F = [[Phi_t,FF, 0, 0], [M1, Phi_1, 0], [S Phi_t - Tr M1 - Phi_2 S, Phi_2 Tr - Tr Phi_1,
Phi_2]] on F's rows (the chain's equations restricted) and A_L the chain's [[Phi_t, 0],
[Tx Phi_t - Phi_2 S, Phi_2]] on L. F's operations act on P_FL from the left, L's from the
right, and they commute: the receiver's 1 s steps and updates of a window between the second
filter's events run in one compiled call on the ~30-state F (:func:`~navsofe.estimation.
_split_kernels.receiver_window`), L's steps between its events are multiplied together
(:func:`~navsofe.estimation._split_kernels.compose_step`) and applied once (the chain kernel on
[x_L; e2_L] alone plus a right product of the cross block), and a second-filter update (whose rows and gain may span
both) updates every block (:func:`~navsofe.estimation._split_kernels.update_split`). No block
is assumed zero: P_FL is carried whole (for a cascade Cov(x_L, x_F) and Cov(x_L, e1) stay zero,
docs/architectures.md §3; the Markov design's e2_F correlates with x_L after its updates).
"""

from __future__ import annotations

import numpy as np

from navsofe.estimation import _chain_kernels as kernels
from navsofe.estimation import _split_kernels as split_kernels

__all__ = ["SplitLayout", "run_split", "split_layout"]


def _pattern(dyn, structure, t0: float) -> np.ndarray:
    """Boolean (n, n) pattern of F and Qc of a model, internal order, with the diagonal: the
    fixed entry pattern of a time-varying model (``entries_at``), the nonzeros at t0 otherwise."""
    n = structure.n
    P = np.eye(n, dtype=bool)
    many = getattr(dyn, "entries_at", None)
    if not dyn.time_invariant and many is not None:
        e = many(np.array([float(t0)]))
        P[e.f_rows, e.f_cols] = True
        P[e.q_rows, e.q_cols] = True
    else:
        F, Q = dyn.matrices(t0)
        P |= (np.asarray(F) != 0) | (np.asarray(Q) != 0)
    inv = structure.inverse
    out = np.zeros((n, n), dtype=bool)
    out[np.ix_(inv, inv)] = P
    return out


def _bool_dot(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    return (A.astype(np.int64) @ B.astype(np.int64)) > 0


class SplitLayout:
    """Index sets of the split (internal orders): ``xF``, ``xL`` (truth), ``e2F``, ``e2L``
    (second filter), F's order [x_F; e1; e2_F] and L's [x_L; e2_L], and the maps restricted to
    them."""

    def __init__(self, c, xF: np.ndarray, xL: np.ndarray, e2F: np.ndarray, e2L: np.ndarray) -> None:
        from navsofe.estimation.chain_fast import _sparse_rows

        self.xF, self.xL, self.e2F, self.e2L = xF, xL, e2F, e2L
        nt, n1, nc = c.nt, c.n1, c.prep.st.nc
        self.nxF, self.nxL, self.n2F, self.n2L = len(xF), len(xL), len(e2F), len(e2L)
        self.nF = self.nxF + n1 + self.n2F
        self.o1, self.o2 = self.nxF, self.nxF + n1
        z2 = nt + n1
        self.zF = np.concatenate([xF, nt + np.arange(n1), z2 + e2F]).astype(np.int64)
        self.zL = np.concatenate([xL, z2 + e2L]).astype(np.int64)
        nd = c.prep.st.n - nc
        self.cL, self.cF = xL[xL < nc], xF[xF < nc]
        self.dL, self.dF = xL[xL >= nc] - nc, xF[xF >= nc] - nc
        self.dpos_L = np.full(nd, -1, dtype=np.int64)
        self.dpos_L[self.dL] = np.arange(len(self.dL))
        self.dpos_F = np.full(nd, -1, dtype=np.int64)
        self.dpos_F[self.dF] = np.arange(len(self.dF))
        self.T1F = c.T1[:, xF]
        self.SF, self.TxF, self.TrF = c.S[np.ix_(e2F, xF)], c.Tx[np.ix_(e2F, xF)], c.Tr[e2F]
        self.maps_L = (*_sparse_rows(c.Tx[np.ix_(e2L, xL)]), *_sparse_rows(c.S[np.ix_(e2L, xL)]))
        self.GK = np.zeros((self.nF, n1))
        self.GK[self.o1:self.o2] = np.eye(n1)
        self.GK[self.o2:] = -self.TrF
        self.gain_rows = np.flatnonzero(np.any(self.GK != 0, axis=1)).astype(np.int64)
        # E = [e1; e2] (the records) in the combined order [F; e2_L]
        pos2 = np.empty(c.n2, dtype=np.int64)
        pos2[e2F] = self.o2 + np.arange(self.n2F)
        pos2[e2L] = self.nF + np.arange(self.n2L)
        self.idxE = np.concatenate([self.o1 + np.arange(n1), pos2])
        self.fpos = (self.o2 + np.arange(self.n2F)).astype(np.int64)
        self.posF = np.full(nt, -1, dtype=np.int64)
        self.posF[xF] = np.arange(self.nxF)
        self.posL = np.full(nt, -1, dtype=np.int64)
        self.posL[xL] = np.arange(self.nxL)

    def truth_L(self, tt) -> tuple:
        """L's truth tables (phi_cc, phi_drv, drv, lam, qcc, qcd, qdd), each (K, ...) but drv,
        from the truth's tables of K steps."""
        phi_cc, phi_drv, drv, lam, qcc, qcd, qdd = tt
        cL, dL = self.cL, self.dL
        keep = np.flatnonzero(self.dpos_L[drv] >= 0)
        c = np.ascontiguousarray
        return (c(phi_cc[:, cL][:, :, cL]), c(phi_drv[:, cL][:, :, keep]), c(self.dpos_L[drv[keep]]), c(lam[:, dL]),
                c(qcc[:, cL][:, :, cL]), c(qcd[:, cL][:, :, dL]), c(qdd[:, dL]))

    def truth_F(self, tt) -> tuple[np.ndarray, np.ndarray]:
        """F's truth Phi and Qd, dense (K, n_xF, n_xF), from the truth's tables of K steps."""
        phi_cc, phi_drv, drv, lam, qcc, qcd, qdd = tt
        cF, dF = self.cF, self.dF
        k, n, K = len(cF), self.nxF, len(lam)
        Phi = np.zeros((K, n, n))
        Q = np.zeros((K, n, n))
        Phi[:, :k, :k] = phi_cc[:, cF][:, :, cF]
        keep = np.flatnonzero(self.dpos_F[drv] >= 0)
        Phi[:, :k, k + self.dpos_F[drv[keep]]] = phi_drv[:, cF][:, :, keep]
        d = np.arange(k, n)
        Phi[:, d, d] = lam[:, dF]
        Q[:, :k, :k] = qcc[:, cF][:, :, cF]
        Q[:, :k, k:] = qcd[:, cF][:, :, dF]
        Q[:, k:, :k] = np.swapaxes(Q[:, :k, k:], 1, 2)
        Q[:, d, d] = qdd[:, dF]
        return Phi, Q

    def step_F(self, Phi: np.ndarray, Qt: np.ndarray, phi1: np.ndarray, phi2: np.ndarray) -> tuple:
        """(A_F, Qd_F) of one step (module docstring) from F's truth Phi, Qd, the first filter's
        Phi and the second filter's on e2_F."""
        n, o1, o2 = self.nF, self.o1, self.o2
        A = np.zeros((n, n))
        A[:o1, :o1] = Phi
        M1 = self.T1F @ Phi - phi1 @ self.T1F
        A[o1:o2, :o1] = M1
        A[o1:o2, o1:o2] = phi1
        if self.n2F:
            p2 = phi2
            A[o2:, :o1] = self.SF @ Phi - self.TrF @ M1 - p2 @ self.SF
            A[o2:, o1:o2] = p2 @ self.TrF - self.TrF @ phi1
            A[o2:, o2:] = p2
        G = np.vstack([np.eye(o1), self.T1F, self.TxF])
        return A, G @ Qt @ G.T


def split_layout(c, rows1) -> SplitLayout | None:
    """The split of a prepared chain (module docstring), or None where L would hold no second
    filter state (nothing to gain) or the first filter's rows reach L.

    Parameters
    ----------
    c : _Chain
        The prepared chain.
    rows1 : chain_fast._FirstRows
        The first filter's rows of the whole time line (their truth columns are seeds of F).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    pr = c.prep
    t0 = pr.problem.t0
    nt, n1, n2 = c.nt, c.n1, c.n2
    Pt = _pattern(pr.problem.truth.dynamics, pr.st, t0)
    P1 = _pattern(pr.problem.filter.system.dynamics, pr.sf, t0)
    P2 = _pattern(c.d2, c.s2, t0)
    T1, Tr, Tx, S = (np.asarray(m) != 0 for m in (c.T1, c.Tr, c.Tx, c.S))
    n = nt + n1 + n2
    A = np.zeros((n, n), dtype=bool)
    x, e1, e2 = slice(0, nt), slice(nt, nt + n1), slice(nt + n1, n)
    M1 = _bool_dot(T1, Pt) | _bool_dot(P1, T1)
    A[x, x] = Pt
    A[e1, x], A[e1, e1] = M1, P1
    A[e2, x] = _bool_dot(S, Pt) | _bool_dot(Tr, M1) | _bool_dot(P2, S)
    A[e2, e1] = _bool_dot(P2, Tr) | _bool_dot(Tr, P1)
    A[e2, e2] = P2
    G = np.vstack([np.eye(nt, dtype=bool), T1, Tx])
    A |= _bool_dot(_bool_dot(G, Pt), G.T)
    _k, label = connected_components(csr_matrix(A | A.T), directed=False)
    seeds = np.zeros(n, dtype=bool)
    seeds[e1] = True
    seeds[nt + n1 + np.flatnonzero(np.any(Tr, axis=1))] = True
    seeds[np.flatnonzero(np.any(rows1.ax != 0, axis=0) | np.any(T1, axis=0))] = True
    inF = np.isin(label, np.unique(label[seeds]))
    xF, xL = np.flatnonzero(inF[:nt]), np.flatnonzero(~inF[:nt])
    e2F, e2L = np.flatnonzero(inF[nt + n1:]), np.flatnonzero(~inF[nt + n1:])
    if len(e2L) == 0 or len(xL) == 0:
        return None
    return SplitLayout(c, xF, xL, e2F, e2L)


class _SplitState:
    """The blocks of the split joint covariance and mean (module docstring)."""

    def __init__(self, c, lay: SplitLayout) -> None:
        from navsofe.estimation.chain import _initial

        P, m, P1, P2, _G = _initial(c)
        zF, zL, xL = lay.zF, lay.zL, lay.xL
        ze = zL[lay.nxL:]
        c_ = np.ascontiguousarray
        self.Pxx, self.PEx, self.PEE = c_(P[np.ix_(xL, xL)]), c_(P[np.ix_(ze, xL)]), c_(P[np.ix_(ze, ze)])
        self.mL = c_(m[zL], dtype=float)
        self.PFF, self.CFx, self.CFe = c_(P[np.ix_(zF, zF)]), c_(P[np.ix_(zF, xL)]), c_(P[np.ix_(zF, ze)])
        self.mF = c_(m[zF], dtype=float)
        self.P1, self.P2 = c_(P1, dtype=float), c_(P2, dtype=float)

    def errors(self, lay: SplitLayout) -> tuple[np.ndarray, np.ndarray]:
        """(PEE, mE) over E = [e1; e2] (internal orders), as the joint path records them."""
        C = np.block([[self.PFF, self.CFe], [self.CFe.T, self.PEE]])
        mc = np.concatenate([self.mF, self.mL[lay.nxL:]])
        return C[np.ix_(lay.idxE, lay.idxE)], mc[lay.idxE]

    def reset(self, lay: SplitLayout, idx, cov) -> None:
        """Truth states idx drawn anew (as :meth:`~navsofe.estimation.chain._JointCovariance.reset`)."""
        idx = np.asarray(idx)
        cov = np.atleast_2d(np.asarray(cov, dtype=float))
        f, l_ = lay.posF[idx], lay.posL[idx]
        inF, inL = f >= 0, l_ >= 0
        if np.any(cov[np.ix_(inF, inL)] != 0):
            raise ValueError("filter chain: a reset correlates states of the receiver group with the rest")
        if np.any(inF):
            p = f[inF]
            self.PFF[p, :] = 0.0
            self.PFF[:, p] = 0.0
            self.PFF[np.ix_(p, p)] = cov[np.ix_(inF, inF)]
            self.CFx[p] = 0.0
            self.CFe[p] = 0.0
            self.mF[p] = 0.0
        if np.any(inL):
            p = l_[inL]
            self.Pxx[p, :] = 0.0
            self.Pxx[:, p] = 0.0
            self.Pxx[np.ix_(p, p)] = cov[np.ix_(inL, inL)]
            self.PEx[:, p] = 0.0
            self.CFx[:, p] = 0.0
            self.mL[p] = 0.0


def _collapse(*arrays) -> tuple:
    """(arrays, map): arrays (K, ...) reduced to their first entry where every k holds the same
    values, with the map k -> entry."""
    K = len(arrays[0])
    if K > 1 and all(bool(np.all(a == a[:1])) for a in arrays):
        return tuple(a[:1] for a in arrays), np.zeros(K, dtype=np.int64)
    return arrays, np.arange(K)


class _Windowed:
    """A model's step arrays restricted to the split, a window of steps at a time: from the
    window of a :class:`~navsofe.estimation.chain_fast._Planned` (vectorised), or from the one
    transition of a time-invariant model (a window of one)."""

    def __init__(self, planned, restrict, shared: tuple = ()) -> None:
        self.p, self.restrict, self.shared = planned, restrict, shared
        self.src, self.out, self.cache = None, None, {}

    def __call__(self, k: int, items: tuple) -> tuple:
        """The restricted arrays of step k, whose own arrays are ``items`` (the same objects
        for every step of a window entry, so that the results are shared too)."""
        p = self.p
        if p is None:
            if self.src is not items[0]:
                self._load(items[0], tuple(a if i in self.shared else np.asarray(a)[None]
                                           for i, a in enumerate(items)))
            j = 0
        else:
            if self.src is not p.items:
                self._load(p.items, p.items)
            j = int(p.index[k - p.lo])
        hit = self.cache.get(j)
        if hit is None:
            hit = self.cache[j] = self.pick(j)
        return hit

    def _load(self, src, arrays) -> None:
        self.src, self.cache = src, {}
        self.out = self.restrict(arrays)

    def pick(self, j: int) -> tuple:
        """(per-step arrays of entry j, keyed per distinct entry)."""
        return self.out(j)


class _FTables:
    """The receiver group's step tables (A_F, Qd_F, Phi_1, Qd_1), each distinct one once."""

    def __init__(self, lay: SplitLayout) -> None:
        self.lay = lay
        self.by_id: dict = {}
        self.by_value: dict = {}
        self.items: list = []
        self.stacked = None

    def index(self, Phi, Qt, phi1, q1, p2) -> int:
        """The table of a step: F's truth Phi, Qd, the first filter's phi1, q1 and Phi_2 on e2_F."""
        key = (id(Phi), id(phi1), id(p2))
        hit = self.by_id.get(key)
        if hit is not None and hit[0] is Phi and hit[1] is phi1 and hit[2] is p2:
            return hit[3]
        vkey = b"".join(np.ascontiguousarray(a).tobytes() for a in (Phi, Qt, phi1, q1, p2))
        j = self.by_value.get(vkey)
        if j is None:
            A, Q = self.lay.step_F(Phi, Qt, phi1, p2)
            j = self.by_value[vkey] = len(self.items)
            self.items.append((A, Q, np.ascontiguousarray(phi1), np.ascontiguousarray(q1)))
            self.stacked = None
        if len(self.by_id) > 64:
            self.by_id.clear()
        self.by_id[key] = (Phi, phi1, p2, j)
        return j

    def arrays(self) -> tuple:
        """(A_F in sparse rows: ptr (T, nF + 1), col (T, m), val (T, m); QF, phi1, q1) stacked
        over the tables."""
        if self.stacked is None:
            from navsofe.estimation.chain_fast import _sparse_rows

            sp = [_sparse_rows(it[0]) for it in self.items]
            m = max(1, max(len(c) for _p, c, _v in sp))
            col = np.zeros((len(sp), m), dtype=np.int64)
            val = np.zeros((len(sp), m))
            for i, (_p, c, v) in enumerate(sp):
                col[i, :len(c)], val[i, :len(v)] = c, v
            self.stacked = (np.ascontiguousarray(np.stack([p for p, _c, _v in sp])), col, val,
                            *(np.ascontiguousarray(np.stack([it[k] for it in self.items])) for k in (1, 2, 3)))
        return self.stacked


def _truth_split(lay: SplitLayout, planned) -> _Windowed:
    """Per step: (L's truth tables, F's truth Phi, F's truth Qd), the F part shared across the
    steps of a window where it does not change."""

    def restrict(tt):
        L = lay.truth_L(tt)
        (Phi, Q), imap = _collapse(*lay.truth_F(tt))
        F = [(Phi[i], Q[i]) for i in range(len(Phi))]
        return lambda j: ((L[0][j], L[1][j], L[2], L[3][j], L[4][j], L[5][j], L[6][j]), *F[imap[j]])

    return _Windowed(planned, restrict, shared=(2,))


def _second_split(lay: SplitLayout, planned) -> _Windowed:
    """Per step: the second filter's Phi on e2_L, and on e2_F (shared where it does not change)."""

    def restrict(items):
        Phi = items[0]
        pL = np.ascontiguousarray(Phi[:, lay.e2L][:, :, lay.e2L])
        (pF,), imap = _collapse(np.ascontiguousarray(Phi[:, lay.e2F][:, :, lay.e2F]))
        F = [pF[i] for i in range(len(pF))]
        return lambda j: (pL[j], F[imap[j]])

    return _Windowed(planned, restrict)


def run_split(c, lay: SplitLayout, plans, nominal, rows1, rows2, progress):
    """Covariance analysis of a prepared chain on the split (module docstring).

    Parameters
    ----------
    c : _Chain
        The prepared chain.
    lay : SplitLayout
        Its split (:func:`split_layout`).
    plans, nominal, rows1, rows2
        The compiled chain's step tables, nominal forcing and rows of both filters
        (:func:`navsofe.estimation.chain_fast.run_fast`).
    progress : callable or None
        Called with the current time [s].

    Returns
    -------
    ChainResult
        The outputs of :func:`~navsofe.estimation.chain.run_chain_covariance`.
    """
    from navsofe.estimation.chain import _Outputs
    from navsofe.estimation.chain_fast import _step_tables, _Tables
    from navsofe.estimation.problem import substeps

    pr = c.prep
    J = _SplitState(c, lay)
    out = _Outputs(c)
    tab = _Tables()
    ftab = _FTables(lay)
    split_t, split_2 = _truth_split(lay, plans[0]), _second_split(lay, plans[2])
    rA = np.zeros((len(rows1.rt), lay.nF))
    rA[:, :lay.nxF] = rows1.ax[:, lay.xF]
    rA[:, lay.o1:lay.o2] = rows1.hf
    rH, rrf, rrt = rows1.hf, rows1.rf, rows1.rt
    empty1, emptyTr, empty_d = np.zeros((0, 0)), np.zeros((lay.n2L, 0)), np.zeros(0)
    ops: list = []
    forcing: list = [np.zeros(lay.nF)]
    nonpos = 0

    acc = (np.zeros((len(lay.cL), len(lay.cL))), np.zeros((len(lay.cL), len(lay.dL))), np.zeros(len(lay.dL)),
           np.zeros((len(lay.cL), len(lay.cL))), np.zeros((len(lay.cL), len(lay.dL))), np.zeros(len(lay.dL)),
           np.zeros((lay.n2L, lay.n2L)))
    pending = 0

    def step_L() -> None:
        """L over its steps since its last event, in one transition (their product)."""
        cc, cd, lam, qcc, qcd, qdd, p2 = acc
        drv = np.flatnonzero(np.any(cd != 0, axis=0)).astype(np.int64)
        tt = (cc, np.ascontiguousarray(cd[:, drv]), drv, lam, qcc, qcd, qdd)
        kernels.propagate_chain(J.Pxx, J.PEx, J.PEE, J.mL, *tt, empty1, p2, emptyTr, *lay.maps_L, empty_d)
        split_kernels.right_cross(J.CFx, J.CFe, *tt[:4], p2, *lay.maps_L)

    def flush() -> int:
        if not ops:
            return 0
        a_ptr, a_col, a_val, QF, P1s, Q1s = ftab.arrays()
        bad = split_kernels.receiver_window(J.PFF, J.CFx, J.CFe, J.mF, J.P1, np.array(ops, dtype=np.int64), a_ptr,
                                            a_col, a_val, QF, np.array(forcing), P1s, Q1s, rA, rH, rrf, rrt, lay.GK,
                                            lay.gain_rows)
        ops.clear()
        del forcing[1:]
        return bad

    t = pr.problem.t0
    k = 0
    zL, zF = lay.zL, lay.zF
    for tev, ev, upd2 in c.events:
        for ts, h in substeps(t, tev, c.step_limit):
            tt, phi1, q1, phi2, q2, d1 = _step_tables(c, plans, tab, nominal, k, ts, h)
            ttL, PhiF, QtF = split_t(k, tt)
            p2L, p2F = split_2(k, (phi2, q2))
            split_kernels.compose_step(*acc, pending == 0, *ttL, p2L, J.P2, phi2, q2)
            pending += 1
            f = 0
            if d1 is not None:
                f = len(forcing)
                forcing.append(np.concatenate([np.zeros(lay.nxF), d1, -lay.TrF @ d1]))
            ops.append((0, ftab.index(PhiF, QtF, phi1, q1, p2F), f))
            k += 1
        t = tev
        if pending and (upd2 or (ev is not None and (ev.output is not None or ev.reset))):
            step_L()
            pending = 0
        if ev is not None and ev.reset:
            nonpos += flush()
            for idx, cov in pr.resets(tev)[0]:
                J.reset(lay, idx, cov)
        for i, _comps in (ev.updates if ev is not None else ()):
            ops.append((1, *rows1.span[i, tev]))
        if upd2 or (ev is not None and ev.output is not None):
            nonpos += flush()
        for j, comps in upd2:
            a, hf, rt, rf = rows2.rows(j, tev, J.P1)
            res, res_t = np.empty(len(rf)), np.empty(len(rf))
            nonpos += split_kernels.update_split(J.Pxx, J.PEx, J.PEE, J.mL, J.PFF, J.CFx, J.CFe, J.mF, J.P2,
                                                 np.ascontiguousarray(a[:, zL]), np.ascontiguousarray(a[:, zF]),
                                                 np.ascontiguousarray(hf, dtype=float), _c(rf), _c(rt), lay.e2L,
                                                 lay.fpos, lay.e2F, res, res_t)
            name = c.sec.measurements[j].name
            for q in range(len(rf)):
                out.scalar(tev, name, comps[q] if q < len(comps) else str(q), res[q], res_t[q])
        if ev is not None and ev.output is not None:
            PEE, mE = J.errors(lay)
            out.record(ev.output, tev, PEE, J.P1, J.P2, mE)
        if progress is not None:
            progress(tev)
    if pending:
        step_L()
    nonpos += flush()
    return out.result(nonpos, form="filter chain: split covariance (receiver group [x_F; e1; e2_F] in compiled "
                                   "windows, the rest [x_L; e2_L] on structured steps), Joseph-form filter updates")


def _c(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)
