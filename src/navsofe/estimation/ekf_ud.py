"""The Monte Carlo EKF's covariances as per-run U-D factors carried through the run (compiled).

The per-run extended Kalman filter (``linearization = "estimate"``) of
:mod:`navsofe.estimation.montecarlo` keeps one covariance per run. Propagated as a matrix and
factored, updated (Bierman) and re-formed at every update epoch, each run costs O(n^3) per
epoch. Here each run's covariance is kept as U-D factors for the whole run instead, as the
compiled covariance analysis does (:mod:`navsofe.estimation.compiled_covariance`, path
"ud-carried", seed §2.7.2): a block U-D time update on the run's own Phi_r and Qd_r
(:mod:`navsofe.estimation.ekf`: Phi0 + sum_k e_k dPhi_k; the runs share the pattern of Phi,
only the trajectory-dependent entries of the coupled rows differ), Agee-Turner rank-one terms
for Qd on its support, Bierman's scalar updates, and P re-formed only where an output record
or a reset needs it. The kernels are in :mod:`navsofe.estimation._ekf_kernels`.

The same equations as the covariance form, so the results agree with it to rounding
(``tests/estimation/test_ekf_ud.py``). Used for U-D filters in double precision when numba is
there (:func:`carried_applies`); the covariance form remains for the Joseph update, single
precision and the NumPy fallback. Should the factors leave a safe range (a regression
coefficient beyond 1e46: a noise-free Markov state decaying while correlated) or a diagonal
state's exp(lambda dt) fall below 1e-150, the block hands over to the covariance form from
the current factors.
"""

from __future__ import annotations

import numpy as np

from navsofe.estimation._ekf_kernels import HAVE_NUMBA
from navsofe.estimation.compiled_covariance import _MIN_LAM, kernel_order
from navsofe.estimation.ekf import RunTransitions
from navsofe.estimation.filter_covariance import TransitionCast, reset_filter_covariance
from navsofe.estimation.kernel_threads import run_split
from navsofe.estimation.ud import ud_factor

__all__ = ["CarriedRunFilters", "carried_applies", "CARRIED", "HANDOVER_LIMIT", "CHECK_EVERY"]

#: Run the Monte Carlo EKF on carried U-D factors where it applies (False: the covariance form
#: everywhere, the reference the tests compare with).
CARRIED = True

#: Largest regression coefficient |U_ij| the carried factors may reach before the block hands
#: over to the covariance form (far from overflow: U^2 d stays finite).
HANDOVER_LIMIT = float(np.finfo(np.float64).max) ** 0.15
#: Steps between two checks of the factors' range while no diagonal state decays fast.
CHECK_EVERY = 16


def carried_applies(update: str, dtype) -> bool:
    """Whether the Monte Carlo EKF runs on carried U-D factors.

    Parameters
    ----------
    update : str
        The filter's update form ("ud" or "joseph").
    dtype : type
        The filter's precision.

    Returns
    -------
    bool
        True for U-D filters in double precision with numba available (and :data:`CARRIED`).
    """
    return CARRIED and HAVE_NUMBA and update == "ud" and np.dtype(dtype) == np.float64


class CarriedRunFilters:
    """Extended Kalman filters, one U-D factor pair per run, carried (the interface of
    :mod:`navsofe.estimation.montecarlo`'s per-run filters).

    Parameters
    ----------
    prep : Prepared
        The prepared problem (its filter structure and kernel order).
    Pf0 : ndarray, shape (n, n)
        The filter's initial covariance, internal order.
    B : int
        Number of runs in the block.
    fallback : callable
        ``fallback(P)`` with P (B, n, n) internal order returns the covariance-form filters
        the block hands over to.
    """

    def __init__(self, prep, Pf0: np.ndarray, B: int, fallback) -> None:
        self.c = prep.sf.nc
        self.q = kernel_order(prep)  # kernel index -> internal index
        self.qinv = np.empty_like(self.q)
        self.qinv[self.q] = np.arange(len(self.q))
        self.p = self.q[self.c:] - self.c  # kernel D index -> internal D index
        self.B = B
        self.cast = TransitionCast(np.float64)
        self._fallback_factory = fallback
        self.fallback = None
        #: time-ordered note of a hand-over to the covariance form (None while carried)
        self.handover = None
        self._tables: dict = {}
        self._deriv_tables: tuple | None = None
        self._steps = -1
        U, d = ud_factor(np.asarray(Pf0, dtype=float)[np.ix_(self.q, self.q)])
        self.L = np.ascontiguousarray(np.broadcast_to(U.T, (B,) + U.shape))
        self.d = np.ascontiguousarray(np.broadcast_to(d, (B,) + d.shape))

    # -- the filter interface ------------------------------------------------------------
    def propagate(self, trf, Xh: np.ndarray) -> np.ndarray:
        """x_hat+ = Phi_r x_hat and the factors of Phi_r' P_r Phi_r'^T + Qd_r for every run, Phi_r' the
        estimate step's Jacobian (:meth:`~navsofe.estimation.ekf.RunTransitions.covariance_transition`)."""
        if self.fallback is not None:
            return self.fallback.propagate(trf, Xh)
        from navsofe.estimation import _ekf_kernels as kernels

        if isinstance(trf, RunTransitions) and "ek" in trf.__dict__:
            base, deriv, ek, jw = trf.base, trf.deriv, trf.ek, float(trf.jacobian_weight)
            jst = np.ascontiguousarray(deriv.states, dtype=np.int64)
        else:
            base, deriv, ek, jw = trf, None, np.zeros((Xh.shape[0], 0)), 0.0
            jst = np.zeros(0, dtype=np.int64)
        if jw != 0.0 and np.any(jst >= self.c):
            self._hand_over("a trajectory state among the diagonal states (its Jacobian column in Phi_cd)")
            return self.fallback.propagate(trf, Xh)
        tables = self._tables_for(base, deriv)
        if tables is None:
            self._hand_over("a diagonal state's exp(lambda dt) below 1e-150")
            return self.fallback.propagate(trf, Xh)
        Xh = np.ascontiguousarray(Xh, dtype=float)
        out = np.empty_like(Xh)
        # the factors grow at most by 1/min(lam) per step: checked at every step where that
        # exceeds 1e3, else every CHECK_EVERY steps (from below 1e46 they stay below 1e94)
        self._steps += 1
        check = self._steps % CHECK_EVERY == 0 or tables[7].max(initial=1.0) > 1e3
        bigs = np.zeros(Xh.shape[0])  # each thread's max |L| in the first entry of its runs

        def step(L, d, X, e, o, big):
            big[0] = kernels.propagate_runs(L, d, X, self.c, e, jst, jw, *tables, check, o)

        run_split(step, Xh.shape[0], (self.L, self.d, Xh, ek), (), (out, bigs), _chunk_args)
        big = bigs.max(initial=0.0)
        out[:, self.c:] = Xh[:, self.c:] * base.lam
        if not big <= HANDOVER_LIMIT:
            self._hand_over("factors out of range")
        return out

    def reset(self, rf) -> None:
        if self.fallback is not None:
            return self.fallback.reset(rf)
        self._set(reset_filter_covariance(self.covariance(), rf))

    def rows(self, mf, Xhm, t: float, H_nominal, order):
        return mf.jacobian(Xhm, t)[..., order] if not mf.linear else H_nominal

    def begin_epoch(self) -> None:
        if self.fallback is not None:
            self.fallback.begin_epoch()

    def end_epoch(self) -> None:
        if self.fallback is not None:
            self.fallback.end_epoch()

    def update(self, Xh, hj, rvar: float, r, threshold):
        """One scalar update of every run; returns (x_hat, predicted residual sigma, accepted)."""
        if self.fallback is not None:
            return self.fallback.update(Xh, hj, rvar, r, threshold)
        from navsofe.estimation import _ekf_kernels as kernels

        B = Xh.shape[0]
        H = np.ascontiguousarray(np.atleast_2d(hj)[:, self.q], dtype=float)
        gains = np.empty((B, len(self.q)))
        sig = np.empty(B)
        ok = np.empty(B, dtype=np.bool_)
        res = np.ascontiguousarray(r, dtype=float)
        gate, thr = threshold is not None, 0.0 if threshold is None else float(threshold)
        per_run_h = H.shape[0] > 1

        def update(L, d, res_, *rest):
            h = rest[0] if per_run_h else H
            kernels.update_runs(L, d, h, float(rvar), res_, thr, gate, *rest[per_run_h:])

        run_split(update, B, (self.L, self.d, res, *((H,) if per_run_h else ())), (), (gains, sig, ok), _chunk_args)
        return Xh + gains[:, self.qinv] * res[:, None], sig, ok

    def output_statistics(self, E: np.ndarray, R: np.ndarray):
        """(sigmas (B, n), R_k P R_k^T (B, K), NEES (B,)) of every run from its factors,
        internal order, for estimation errors E (B, n) and rows R (K, n); None once handed
        over. NEES = e^T P^+ e: the states with d_j = 0 (no variance) are left out, as the
        covariance form leaves out the states without variance."""
        if self.fallback is not None:
            return None
        from navsofe.estimation import _ekf_kernels as kernels

        B, n = E.shape
        sd = np.empty((B, n))
        s2 = np.empty((B, len(R)))
        nees = np.empty(B)
        Rq = np.ascontiguousarray(R[:, self.q], dtype=float)

        def output(L, d, Eq, *outs):
            kernels.output_runs(L, d, Eq, Rq, *outs)

        run_split(output, B, (self.L, self.d, np.ascontiguousarray(E[:, self.q])), (), (sd, s2, nees), _chunk_args)
        return sd[:, self.qinv], s2, nees

    def covariance(self) -> np.ndarray:
        """P (B, n, n) of every run, internal order."""
        if self.fallback is not None:
            return self.fallback.covariance()
        from navsofe.estimation import _ekf_kernels as kernels

        P = np.empty((self.B,) + self.L.shape[1:])
        kernels.covariance_runs(self.L, self.d, self.q, P)
        return P

    # -- internals -------------------------------------------------------------------------
    def _set(self, P: np.ndarray) -> None:
        """New factors from P (B, n, n), internal order."""
        U, d = ud_factor(np.asarray(P, dtype=float)[:, self.q[:, None], self.q[None, :]])
        self.L = np.ascontiguousarray(np.swapaxes(U, 1, 2))
        self.d = np.ascontiguousarray(d)

    def _hand_over(self, why: str) -> None:
        self.handover = why
        self.fallback = self._fallback_factory(self.covariance())

    def _tables_for(self, base, deriv):
        """The kernel's tables for a reference transition and its derivatives (cached by
        identity); None when a diagonal state's transition is too small to divide by."""
        key = (id(base), id(deriv))
        hit = self._tables.get(key)
        if hit is not None and hit[0] is base and hit[1] is deriv:
            return hit[2]
        dt = self._deriv_tables
        if dt is None or dt[0] is not deriv:
            dt = self._deriv_tables = (deriv, _derivative_tables(deriv, self.c, self.p))
        tables = _kernel_tables(base, dt[1], self.c, self.p)
        if len(self._tables) > 64:
            self._tables.clear()
        self._tables[key] = (base, deriv, tables)  # the references keep the ids unique
        return tables


def _derivative_tables(deriv, c: int, p: np.ndarray) -> tuple:
    """The derivative tables in kernel order (Phi_cc, Phi_cd, Qd_cc, Qd_cd; zero-size for
    none), with the columns of Phi_cd and the coupled states of Qd they touch."""
    nd = len(p)
    if deriv is None:
        z = np.zeros((0, c, nd))
        return np.zeros((0, c, c)), z, np.zeros((0, c, c)), z, np.zeros(nd, bool), np.zeros(c, bool)
    dcc = np.asarray(deriv.phi_cc, dtype=float)
    dcd = np.asarray(deriv.phi_cd, dtype=float)[:, :, p]
    dqcc = np.asarray(deriv.qd_cc, dtype=float)
    dqcd = np.asarray(deriv.qd_cd, dtype=float)[:, :, p]
    return (dcc, dcd, dqcc, dqcd, np.any(dcd != 0, axis=(0, 1)),
            np.any(np.diagonal(dqcc, axis1=1, axis2=2) != 0, axis=0))


def _kernel_tables(base, dtab: tuple, c: int, p: np.ndarray):
    """(Phi_cc0^T, dPhi_cc^T, Phi_drv0^T, dPhi_drv^T, drv, drv_x, lam, ilam, S, Q0, dQ) in kernel
    order for :func:`navsofe.estimation._ekf_kernels.propagate_runs` (Phi's blocks transposed),
    from the reference transition and :func:`_derivative_tables`.

    The drive columns are those of Phi_cd nonzero on the reference or in a derivative. The
    noise support S is C's states with a variance on the reference (or in a derivative) and
    the noisy diagonal states; Qd's correlations with a diagonal state without noise of its
    own (round-off of Van Loan's cross terms) are left out, as in the compiled covariance
    analysis."""
    dcc, dcd, dqcc, dqcd, dcols, dvar = dtab
    nd = len(p)
    phi_cd = np.asarray(base.phi_cd, dtype=float)[:, p]
    drv = np.flatnonzero(np.any(phi_cd != 0, axis=0) | dcols).astype(np.int64)
    lam = np.ascontiguousarray(np.asarray(base.lam, dtype=float)[p])
    if nd and np.any(lam < _MIN_LAM):
        return None
    qcc = np.asarray(base.qd_cc, dtype=float)
    qcd = np.asarray(base.qd_cd, dtype=float)[:, p]
    qdd = np.asarray(base.qd_dd, dtype=float)[p]
    sc = np.flatnonzero((np.diagonal(qcc) > 0) | dvar)
    sd = np.flatnonzero(qdd > 0)
    a, ns = len(sc), len(sc) + len(sd)
    m = len(dcc)
    Q0 = np.zeros((ns, ns))
    dQ = np.zeros((m, ns, ns))
    Q0[:a, :a] = qcc[np.ix_(sc, sc)]
    Q0[:a, a:] = qcd[np.ix_(sc, sd)]
    Q0[a:, :a] = Q0[:a, a:].T
    Q0[np.arange(a, ns), np.arange(a, ns)] = qdd[sd]
    dQ[:, :a, :a] = dqcc[:, sc[:, None], sc[None, :]]
    dQ[:, :a, a:] = dqcd[:, sc[:, None], sd[None, :]]
    dQ[:, a:, :a] = np.swapaxes(dQ[:, :a, a:], 1, 2)
    Q0 = 0.5 * (Q0 + Q0.T)
    dQ = 0.5 * (dQ + np.swapaxes(dQ, 1, 2))
    S = np.concatenate([sc, c + sd]).astype(np.int64)
    f = np.ascontiguousarray
    return (f(np.asarray(base.phi_cc, dtype=float).T), f(np.swapaxes(dcc, 1, 2)), f(phi_cd[:, drv].T),
            f(np.swapaxes(dcd[:, :, drv], 1, 2)), drv, (c + p[drv]).astype(np.int64), lam, 1.0 / lam, S, Q0, f(dQ))


def _chunk_args(stacked: tuple, shared: tuple, outputs: tuple) -> tuple:
    """The per-run kernels' argument list for :func:`~navsofe.estimation.kernel_threads.run_split`:
    a chunk of the runs' inputs, then its outputs (the runs are independent, so the numbers are
    those of one call whatever the split)."""
    return (*stacked, *outputs)
