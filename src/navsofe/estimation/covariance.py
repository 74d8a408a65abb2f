"""Covariance analysis: the filter's computed covariance and its TRUE error covariance.

Truth x (n_t), filter estimate x_hat (n_f) of T x, error e = T x - x_hat. Between updates
(Maybeck 1979 §6.8; MSOFE covariance mode)

    x+ = Phi_t x + w_t,           x_hat+ = Phi_f x_hat,
    e+ = M x + Phi_f e + T w_t,   M = T Phi_t - Phi_f T,

so the joint covariance of [x; e] propagates as

    Ptt+ = Phi_t Ptt Phi_t^T + Qt
    Pte+ = Phi_t (Ptt M^T + Pte Phi_f^T) + Qt T^T
    Pee+ = M Ptt M^T + M Pte Phi_f^T + (.)^T + Phi_f Pee Phi_f^T + T Qt T^T.

At a scalar update with filter row h, gain k (from the filter's own covariance), truth row
H_t and truth noise r_t, with g = H_t - h T (model mismatch),

    e+ = (I - k h) e - k g x - k v
    Pte+ = Pte - (Pte h^T + Ptt g^T) k^T
    Pee+ = Pee - k c^T - c k^T + alpha k k^T,  c = Pee h^T + Pte^T g^T,
    alpha = h Pee h^T + g Ptt g^T + 2 h Pte^T g^T + r_t  (the true residual variance).

For a matched filter (the filter *is* the truth model) Pee equals the filter covariance and
only that is propagated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import blas

from navsofe.estimation._kernels import bierman_inplace
from navsofe.estimation.problem import Prepared, Problem, blas_single_thread, substeps
from navsofe.estimation.ud import ud_factor, ud_to_cov


@dataclass
class CovarianceResult:
    times: np.ndarray
    state_names: list[str]
    state_units: list[str]
    state_groups: list[str]
    sigma_filter: np.ndarray  # (time, n_f)
    sigma_true: np.ndarray
    derived: dict[str, tuple[str, np.ndarray, np.ndarray]]  # name -> (unit, sigma_true, sigma_filter)
    scalar_times: np.ndarray
    scalar_types: list[str]
    scalar_components: list[str]
    residual_sigma: np.ndarray  # filter-predicted sqrt(h P h^T + r)
    residual_sigma_true: np.ndarray
    final: dict[str, np.ndarray] = field(default_factory=dict)
    form: str = "event loop"  # how the filter covariance was carried (compiled U-D, covariance form)


class FilterCovariance:
    """The filter's own covariance and its scalar updates (UD/Bierman or Joseph)."""

    def __init__(self, P: np.ndarray, method: str, dtype) -> None:
        self.method = method
        self.dtype = dtype
        self.P = np.asarray(P, dtype=dtype)
        self._ud: tuple[np.ndarray, np.ndarray] | None = None
        self._fortran = False
        self._sym_ok = True  # both triangles of P are current
        self._tril = None

    def begin_epoch(self) -> None:
        if self.method == "ud":
            self._ud = ud_factor(self.P)

    def update(self, h: np.ndarray, r: float) -> tuple[np.ndarray, float]:
        """Scalar update; returns (gain k, innovation variance h P h^T + r)."""
        h = np.asarray(h, dtype=self.dtype)
        if self.method == "ud":
            U, d = self._ud  # owned by this object: updated in place
            k, a = bierman_inplace(U, d, h, self.dtype(r))
            return k, float(a)
        return self._joseph_inplace(h, r)

    def _joseph_inplace(self, h: np.ndarray, r: float) -> tuple[np.ndarray, float]:
        """Scalar Joseph update as one symmetric rank-2 BLAS update (syr2), O(n^2), in place.

        P+ = P - k u^T - u k^T + s k k^T = P - k w^T - w k^T with u = P h, s = h u + r,
        k = u / s, w = u - (s/2) k. Only one triangle is updated; it is mirrored at the end of
        the epoch (:meth:`end_epoch`).
        """
        if not self._fortran:
            self.P = np.array(self.P, order="F")
            self._fortran = True
        P = self.P
        symv = blas.dsymv if P.dtype == np.float64 else blas.ssymv
        u = symv(1.0, P, h, lower=1)  # reads the lower triangle only
        s = float(h @ u) + r
        k = u / s
        w = u - 0.5 * s * k
        syr2 = blas.dsyr2 if P.dtype == np.float64 else blas.ssyr2
        syr2(-1.0, k, w, a=P, lower=1, overwrite_a=1)
        self._sym_ok = False
        return k, s

    def end_epoch(self) -> None:
        if self.method == "ud" and self._ud is not None:
            self.P = ud_to_cov(*self._ud)
            self._ud = None
        elif self.method == "joseph" and not self._sym_ok:
            n = self.P.shape[0]
            if self._tril is None or len(self._tril[0]) != n * (n - 1) // 2:
                self._tril = np.tril_indices(n, -1)
            i, j = self._tril
            P = np.ascontiguousarray(self.P)
            P[j, i] = P[i, j]  # mirror the updated lower triangle
            self.P = P
            self._fortran = False
            self._sym_ok = True


def _sqrt_diag(P: np.ndarray) -> np.ndarray:
    return np.sqrt(np.clip(np.diagonal(P, axis1=-2, axis2=-1), 0.0, None))


def run_covariance(problem: Problem, progress=None, force_joint: bool = False,
                   compiled: bool = True) -> CovarianceResult:
    """Covariance analysis of ``problem.filter`` against ``problem.truth``.

    ``force_joint`` propagates the joint [x; e] covariance even for a matched filter (tests
    use it to check that the two coincide). ``compiled=False`` keeps a matched analysis on
    the NumPy event loop instead of the compiled one (tests compare the two).
    """
    with blas_single_thread():
        return _run_covariance(problem, progress, force_joint, compiled)


def _run_covariance(problem: Problem, progress, force_joint: bool, compiled: bool = True) -> CovarianceResult:
    prep = Prepared(problem)
    design = problem.filter
    dtype = design.dtype
    matched = prep.matched and not force_joint
    if matched and compiled:
        from navsofe.estimation import compiled_covariance

        if compiled_covariance.applies(problem):
            return compiled_covariance.run_matched(problem, prep, progress)
    T = prep.T
    nt, nf = prep.nt, prep.nf

    if problem.initial is not None:
        ini = problem.initial
        Ptt = prep.st.permute(ini.p_tt)
        Pte = ini.p_te[np.ix_(prep.st.order, prep.sf.order)]
        Pee = prep.sf.permute(ini.p_ee)
        Pf0 = prep.sf.permute(ini.p_filter)
    else:
        _, Ptt = prep.truth_initial()
        Pte = Ptt @ T.T
        Pee = T @ Ptt @ T.T
        Pf0 = prep.filter_initial()
    filt = FilterCovariance(Pf0, design.update, dtype)

    n_out = len(prep.output_times)
    sig_f = np.zeros((n_out, nf))
    sig_t = np.zeros((n_out, nf))
    drows = prep.derived_rows(problem.t0)
    derived = {name: (unit, np.zeros(n_out), np.zeros(n_out)) for name, unit, _ in drows}
    n_sc = len(prep.scalars)
    res_sig = np.zeros(n_sc)
    res_sig_true = np.zeros(n_sc)

    cache_f: dict[int, object] = {}
    cache_qt: dict[int, np.ndarray] = {}

    def ftrans(tr):
        if dtype == np.float64:
            return tr
        key = id(tr)
        if key not in cache_f:
            cache_f.clear()
            cache_f[key] = tr.astype(dtype)
        return cache_f[key]

    t = problem.t0
    isc = 0
    for ev in prep.events:
        # ---- propagate to the event ----
        for ts, h in substeps(t, ev.time, prep.step_limit):
            tr_t, tr_f = prep.transitions(ts, h)
            filt.P = ftrans(tr_f).propagate_cov(filt.P)
            if matched and problem.keep_truth:
                Ptt = tr_t.propagate_cov(Ptt)
            if not matched:
                key = id(tr_t)
                if key not in cache_qt:
                    cache_qt.clear()
                    Qt = tr_t.qd()
                    Phit = tr_t.phi()
                    M = T @ Phit - tr_f.phi() @ T if not prep.matched else np.zeros((nf, nt))
                    cache_qt[key] = (Qt @ T.T, T @ Qt @ T.T, M, bool(np.any(M)))
                QtT, TQtT, M, has_m = cache_qt[key]
                Z = tr_f.right_t(Pte)  # Pte Phi_f^T
                if has_m:
                    Y = Ptt @ M.T
                    MZ = M @ Z
                    Pee_new = M @ Y + MZ + MZ.T + tr_f.sandwich(Pee) + TQtT
                    Pte = tr_t.left(Y + Z) + QtT
                else:
                    Pee_new = tr_f.sandwich(Pee) + TQtT
                    Pte = tr_t.left(Z) + QtT
                Pee = 0.5 * (Pee_new + Pee_new.T)
                Ptt = tr_t.propagate_cov(Ptt)
        t = ev.time
        if progress is not None:
            progress(t)
        # ---- resets (a channel changes satellite, ...) ----
        if ev.reset:
            rt, rf = prep.resets(t)
            Ptt, Pte, Pee, filt.P = _apply_resets(Ptt, Pte, Pee, filt.P, T, rt, rf, matched)
        # ---- measurement updates ----
        if ev.updates:
            filt.begin_epoch()
            for i, comps in ev.updates:
                Ht, Rt, Hf, Rf = prep.measurement_rows(i, t)
                Ht, rt_vec, Hf, rf_vec = _scalarise(Ht, Rt, Hf, Rf, prep.pairs[i][0].name)
                for j in range(len(comps)):
                    hf = Hf[j]
                    k, s = filt.update(hf, rf_vec[j])
                    res_sig[isc] = np.sqrt(s)
                    if matched:
                        res_sig_true[isc] = np.sqrt(s)
                    else:
                        k64 = np.asarray(k, dtype=float)
                        g = Ht[j] - hf @ T
                        u = Pee @ hf
                        w = Pte.T @ g
                        alpha = float(hf @ u + g @ Ptt @ g + 2.0 * hf @ w + rt_vec[j])
                        res_sig_true[isc] = np.sqrt(max(alpha, 0.0))
                        c = u + w
                        Pte = Pte - np.outer(Pte @ hf + Ptt @ g, k64)
                        kc = np.outer(k64, c)
                        Pee = Pee - kc - kc.T + alpha * np.outer(k64, k64)
                    isc += 1
            filt.end_epoch()
        # ---- output ----
        if ev.output is not None:
            k = ev.output
            Pf = filt.P
            sig_f[k] = _sqrt_diag(Pf)
            Pe = Pf if matched else Pee
            sig_t[k] = _sqrt_diag(Pe)
            for name, _unit, row in prep.derived_rows(t):
                derived[name][1][k] = np.sqrt(max(float(row @ Pe @ row), 0.0))
                derived[name][2][k] = np.sqrt(max(float(row @ Pf @ row), 0.0))

    inv_f = prep.sf.inverse
    inv_t = prep.st.inverse
    Pf64 = np.asarray(filt.P, dtype=float)
    final = {"p_filter": Pf64[np.ix_(inv_f, inv_f)]}
    if matched:
        final["p_ee"] = final["p_filter"]
        if problem.keep_truth:  # matched filter: cov(x, e) = P (orthogonality of x_hat and e)
            final["p_tt"] = Ptt[np.ix_(inv_t, inv_t)]
            final["p_te"] = final["p_filter"].copy()
    else:
        final["p_ee"] = Pee[np.ix_(inv_f, inv_f)]
        final["p_tt"] = Ptt[np.ix_(inv_t, inv_t)]
        final["p_te"] = Pte[np.ix_(inv_t, inv_f)]
    return CovarianceResult(
        times=prep.output_times,
        **prep.result_labels(),
        sigma_filter=sig_f[:, inv_f],
        sigma_true=sig_t[:, inv_f],
        derived=derived,
        residual_sigma=res_sig,
        residual_sigma_true=res_sig_true,
        final=final,
    )


def _reset_filter(P: np.ndarray, rf) -> np.ndarray:
    """The filter side of :func:`_apply_resets`: P_f,J <- C_f, cross terms zero."""
    P = np.array(P)
    for idx, cov in rf:
        P[idx, :] = 0.0
        P[:, idx] = 0.0
        P[np.ix_(idx, idx)] = cov
    return P


def _scalarise(Ht, Rt, Hf, Rf, name):
    """Sequential-scalar form of one vector measurement (decorrelated with the filter's R)."""
    if np.count_nonzero(Rf - np.diag(np.diagonal(Rf))) == 0:
        if np.count_nonzero(Rt - np.diag(np.diagonal(Rt))) != 0:
            raise ValueError(f"measurement {name!r}: a correlated truth R needs the same R in the filter")
        return Ht, np.diagonal(Rt), Hf, np.diagonal(Rf)
    L = np.linalg.cholesky(Rf)
    Hf2 = np.linalg.solve(L, Hf)
    Ht2 = np.linalg.solve(L, Ht)
    Rt2 = np.linalg.solve(L, np.linalg.solve(L, Rt).T)
    if np.abs(Rt2 - np.diag(np.diagonal(Rt2))).max() > 1e-9 * np.abs(Rt2).max():
        raise ValueError(f"measurement {name!r}: truth and filter R must whiten together")
    return Ht2, np.diagonal(Rt2), Hf2, np.ones(Rf.shape[0])


def _apply_resets(Ptt, Pte, Pee, Pf, T, rt, rf, matched):
    """Re-initialise reset states: x_I <- fresh N(0, C); the filter's x_hat_J <- 0, P_f,J <- C_f.

    Joint [x; e] transform: x' = A x + B xi, x_hat' = A_f x_hat, so
    e' = (T A - A_f T) x + A_f e + T B xi (dense; resets are rare).
    """
    nt = Ptt.shape[0]
    nf = Pf.shape[0]
    A = np.eye(nt)
    Qn = np.zeros((nt, nt))
    for idx, cov in rt:
        A[idx, idx] = 0.0
        Qn[np.ix_(idx, idx)] = cov
    Af = np.eye(nf)
    for idx, _cov in rf:
        Af[idx, idx] = 0.0
    Pf = _reset_filter(Pf, rf)
    if matched:
        return Ptt, Pte, Pf.copy(), Pf
    J = np.zeros((nt + nf, nt + nf))
    J[:nt, :nt] = A
    J[nt:, :nt] = T @ A - Af @ T
    J[nt:, nt:] = Af
    Bn = np.vstack([np.eye(nt), T])
    P = np.block([[Ptt, Pte], [Pte.T, Pee]])
    P = J @ P @ J.T + Bn @ Qn @ Bn.T
    P = 0.5 * (P + P.T)
    return P[:nt, :nt], P[:nt, nt:], P[nt:, nt:], Pf
