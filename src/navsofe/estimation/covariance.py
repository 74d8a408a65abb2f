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

import warnings
from dataclasses import dataclass, field

import numpy as np

from navsofe.errors import UserError
from navsofe.estimation import _kernels
from navsofe.estimation.filter_covariance import (
    FilterCovariance,
    TransitionCast,
    reset_filter_covariance,
)
from navsofe.estimation.problem import FILTER_PATHS, Prepared, Problem, blas_single_thread, substeps
from navsofe.estimation.whitening import decorrelate_pair

#: The compiled path that runs each scalar update form.
COMPILED_PATH = {"ud": "ud-carried", "joseph": "covariance-form"}
#: Relative difference of T Phi_t and Phi_f T below which a time-varying map's D is taken as zero
ROUNDOFF = 1e-12


class NonPositiveInnovationWarning(RuntimeWarning):
    """Scalar updates met h P h^T + r <= 0: the filter covariance lost positive definiteness."""


@dataclass
class CovarianceResult:
    """What a covariance analysis computed, in model order (see :func:`run_covariance`).

    ``sigma_filter`` / ``sigma_true`` (time, n_f): filter-computed and true error sigmas;
    ``derived``: name -> (unit, true sigma, filter sigma) per output time; ``residual_sigma``
    / ``residual_sigma_true`` (one per scalar update): filter-predicted and true residual
    sigmas; ``final``: the final covariances for restarts. ``path``: the covariance path that
    ran (:data:`~navsofe.estimation.problem.FILTER_PATHS`), ``handover_time`` [s]: when a
    ``"ud-carried"`` run went on in covariance form (None: it did not), ``form``: the same in
    words; ``nonpositive_innovations``: scalar updates whose h P h^T + r was <= 0.
    """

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
    form: str = "event loop"  # how the filter covariance was carried, in words
    path: str = "event-loop"
    handover_time: float | None = None
    nonpositive_innovations: int = 0


def _sqrt_diag(P: np.ndarray) -> np.ndarray:
    return np.sqrt(np.clip(np.diagonal(P, axis1=-2, axis2=-1), 0.0, None))


def run_covariance(problem: Problem, progress=None) -> CovarianceResult:
    """Covariance analysis of ``problem.filter`` against ``problem.truth``.

    Parameters
    ----------
    problem : Problem
        Truth system, filter design (its ``path`` picks the covariance path), time line.
    progress : callable, optional
        Called with the current time [s] as the run advances.

    Returns
    -------
    CovarianceResult
        Filter-computed and true sigmas, residual sigmas, final covariances, the path that
        ran and the count of non-positive innovation variances (a
        :class:`NonPositiveInnovationWarning` is issued when it is not zero).

    Raises
    ------
    UserError
        If ``problem.filter.path`` names a path that cannot run this problem.

    References
    ----------
    Maybeck (1979) §6.8 (true error covariance of a mismatched filter); seed §2.6
    (eqs 2.24–2.43), MSOFE's covariance mode.
    """
    from navsofe.estimation.heap import long_lived_frozen

    with long_lived_frozen():  # no full scans of the caller's objects during the run
        return _run_covariance(problem, progress)


def choose_path(problem: Problem, requested: str | None = None) -> str:
    """The covariance path that runs ``problem``.

    Parameters
    ----------
    problem : Problem
        The problem; ``problem.filter.path`` is the request unless ``requested`` is given.
    requested : str, optional
        One of :data:`~navsofe.estimation.problem.FILTER_PATHS`.

    Returns
    -------
    str
        ``"ud-carried"``, ``"covariance-form"`` or ``"event-loop"`` (``"auto"`` resolved: the
        compiled path of ``update`` for a matched filter with numba and no truth covariance
        kept; ``"ud-carried"`` for a mismatched filter with ``update="ud"`` in float64 and
        numba, the compiled joint path of :mod:`.compiled_joint`; else the event loop; a
        Magnus rule on a time-varying model with ``update = "ud"`` runs the event loop,
        :func:`_signed_noise`).

    Raises
    ------
    UserError
        If the requested path cannot run the problem (the other ``update``, a mismatched
        filter other than U-D float64, a matched filter with a kept truth covariance, no
        numba) or is not a path.
    """
    design = problem.filter
    path = design.path if requested is None else requested
    if path not in FILTER_PATHS:
        raise UserError(f"filter path must be one of {', '.join(map(repr, FILTER_PATHS))}, got {path!r}")
    compiled = COMPILED_PATH.get(design.update)
    signed_noise = _signed_noise(problem)
    if path == "auto":
        if not design.matched:
            return "ud-carried" if _joint_compiled(design) and not signed_noise else "event-loop"
        ok = (compiled and not problem.keep_truth and _kernels.HAVE_NUMBA
              and not (signed_noise and compiled == "ud-carried"))
        return compiled if ok else "event-loop"
    if path == "event-loop":
        return path
    if signed_noise and path == "ud-carried":
        raise UserError(f"filter path 'ud-carried' adds Qd as positive rank-one terms, which the "
                        f"time rule {problem.time_rule!r} does not give (its Qd is not positive "
                        "semi-definite to within its truncation error): use path 'event-loop' or 'auto'")
    if path != compiled:
        need = next(u for u, p in COMPILED_PATH.items() if p == path)
        raise UserError(f"filter path {path!r} runs update = {need!r}, but the filter has update = {design.update!r}")
    if not design.matched and not _joint_compiled(design):
        raise UserError(f"filter path {path!r} needs a matched filter (the filter is the truth model) or, for a "
                        "reduced or mistuned filter, update = 'ud' in float64 with numba; else use path 'event-loop'")
    if not design.matched:
        return path  # the compiled joint path (compiled_joint) keeps the truth covariance anyway
    if problem.keep_truth:
        raise UserError(f"filter path {path!r} does not propagate the truth covariance that a restart "
                        "file needs (save_restart): use path 'event-loop' or 'auto'")
    if not _kernels.HAVE_NUMBA:
        raise UserError(f"filter path {path!r} is compiled with numba, which is not available "
                        "(NAVSOFE_NO_NUMBA is set or numba is not installed): use path 'event-loop' or 'auto'")
    return path


def _signed_noise(problem: Problem) -> bool:
    """Whether the steps' Qd may be indefinite: a Magnus rule on a time-varying model.

    The Magnus step's effective noise (docs/engine.md, "The rule in time") carries commutator
    terms F_2 Qc_1 + Qc_1 F_2^T - ..., which are not positive semi-definite, so Qd has negative
    eigenvalues of the size of the rule's truncation error (correlation-scaled -5e-3 on LN-93
    at 1 s, -2e-9 at 1/16 s). The U-D carried kernel adds Qd as positive rank-one terms from
    its U-D factors, which cannot hold those; P propagated as a matrix (the event loop, the
    covariance form) takes Qd as it is.
    """
    if problem.time_rule in ("midpoint", "adaptive"):  # "adaptive" projects its Magnus Qd (adaptive_rule)
        return False
    dyns = (problem.truth.dynamics, problem.filter.system.dynamics)
    return not all(d.time_invariant for d in dyns)


def _joint_compiled(design) -> bool:
    """Whether a mismatched design runs on the compiled joint path (:mod:`.compiled_joint`):
    Bierman (U-D) updates in float64, with numba."""
    return design.update == "ud" and np.dtype(design.dtype) == np.float64 and _kernels.HAVE_NUMBA


def _run_covariance(problem: Problem, progress=None, *, force_joint: bool = False,
                    path: str | None = None) -> CovarianceResult:
    """:func:`run_covariance` with the test switches: ``path`` overrides the design's path,
    ``force_joint`` propagates the joint [x; e] covariance even for a matched filter (on the
    event loop; the tests check that the two coincide)."""
    with blas_single_thread():
        prep = Prepared(problem)
        ran = "event-loop" if force_joint else choose_path(problem, path)
        if ran == "event-loop":
            res = _event_loop(problem, prep, progress, force_joint)
        elif not problem.filter.matched:
            from navsofe.estimation import compiled_joint

            try:
                res = compiled_joint.run_joint(problem, prep, progress)
            except compiled_joint.JointFallbackError:
                res = _event_loop(problem, Prepared(problem), progress, False)
        else:
            from navsofe.estimation import compiled_covariance

            res = compiled_covariance.run_matched(problem, prep, progress)
    if res.nonpositive_innovations:
        warnings.warn(
            f"{problem.name}: {res.nonpositive_innovations} of {len(prep.scalars)} scalar updates met a "
            "non-positive innovation variance h P h^T + r (the filter covariance is not positive definite "
            "there); their residual sigma is recorded as 0 on the compiled paths, NaN on the event loop "
            "(count in the result attribute nonpositive_innovations)",
            NonPositiveInnovationWarning, stacklevel=3)
    return res


def initial_joint(problem: Problem, prep: Prepared) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The initial joint covariance in internal orders: (Ptt, Pte, Pee, P_filter).

    Parameters
    ----------
    problem : Problem
        Its ``initial`` (a restart) when given, else the models' P0 with e0 = T x0
        (Pte = P0 Tᵀ, Pee = T P0 Tᵀ, T = M(t0) for a StateMap).
    prep : Prepared
        ``Prepared(problem)``.

    Returns
    -------
    tuple of ndarray
        Ptt (n_t, n_t), Pte (n_t, n_f), Pee (n_f, n_f), the filter's P0 (n_f, n_f).
    """
    if problem.initial is not None:
        ini = problem.initial
        return (prep.st.permute(ini.p_tt), ini.p_te[np.ix_(prep.st.order, prep.sf.order)],
                prep.sf.permute(ini.p_ee), prep.sf.permute(ini.p_filter))
    T = prep.T
    _, Ptt = prep.truth_initial()
    return Ptt, Ptt @ T.T, T @ Ptt @ T.T, prep.filter_initial()


def _event_loop(problem: Problem, prep: Prepared, progress, force_joint: bool) -> CovarianceResult:
    """The NumPy event loop: P (and for a mismatched filter the joint [x; e] covariance)
    propagated as matrices, U-D factors formed and re-formed at each update epoch."""
    design = problem.filter
    dtype = design.dtype
    matched = prep.matched and not force_joint
    T = prep.T
    nt, nf = prep.nt, prep.nf

    Ptt, Pte, Pee, Pf0 = initial_joint(problem, prep)
    filt = FilterCovariance(Pf0, design.update, dtype)

    n_out = len(prep.output_times)
    sig_f = np.zeros((n_out, nf))
    sig_t = np.zeros((n_out, nf))
    drows = prep.derived_rows(problem.t0)
    derived = {name: (unit, np.zeros(n_out), np.zeros(n_out)) for name, unit, _ in drows}
    n_sc = len(prep.scalars)
    res_sig = np.zeros(n_sc)
    res_sig_true = np.zeros(n_sc)

    ftrans = TransitionCast(dtype)
    cache_qt: dict[int, np.ndarray] = {}

    t = problem.t0
    isc = 0
    for ev in prep.events:
        # ---- propagate to the event ----
        for ts, h in substeps(t, ev.time, prep.step_limit):
            tr_t, tr_f = prep.transitions(ts, h)
            filt.P = ftrans(tr_f).propagate_cov(filt.P)
            if matched and problem.keep_truth:
                Ptt = tr_t.propagate_cov(Ptt)
            if not matched and prep.state_map is not None:
                Ptt, Pte, Pee = _propagate_joint_varying(prep, tr_t, tr_f, Ptt, Pte, Pee, ts, h, cache_qt)
            elif not matched:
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
            if prep.state_map is None:
                Ptt, Pte, Pee, filt.P = _apply_resets(Ptt, Pte, Pee, filt.P, T, rt, rf, matched)
            else:
                Ptt, Pte, Pee, filt.P = _apply_resets(Ptt, Pte, Pee, filt.P, prep.mapping_at(t), rt, rf, matched,
                                                      T_before=prep.mapping_at(t, before=True))
        elif prep.state_map is not None and not matched:  # M(t) jumps without a reset
            Tb, Ta = prep.mapping_at(t, before=True), prep.mapping_at(t)
            if not np.array_equal(Tb, Ta):
                Ptt, Pte, Pee, filt.P = _apply_resets(Ptt, Pte, Pee, filt.P, Ta, [], [], matched, T_before=Tb)
        Tcur = T if prep.state_map is None else prep.mapping_at(t)
        # ---- measurement updates ----
        if ev.updates:
            filt.begin_epoch()
            for i, comps in ev.updates:
                Ht, Rt, Hf, Rf = prep.measurement_rows(i, t)
                Ht, rt_vec, Hf, rf_vec = decorrelate_pair(Ht, Rt, Hf, Rf, prep.pairs[i][0].name)
                for j in range(len(comps)):
                    hf = Hf[j]
                    k, s = filt.update(hf, rf_vec[j])
                    res_sig[isc] = np.sqrt(s)
                    if matched:
                        res_sig_true[isc] = np.sqrt(s)
                    else:
                        k64 = np.asarray(k, dtype=float)
                        g = Ht[j] - hf @ Tcur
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
        nonpositive_innovations=filt.nonpositive,
    )


def _apply_resets(Ptt, Pte, Pee, Pf, T, rt, rf, matched, T_before=None):
    """Re-initialise reset states: x_I <- fresh N(0, C); the filter's x_hat_J <- 0, P_f,J <- C_f.

    Joint [x; e] transform: x' = A x + B xi, x_hat' = A_f x_hat, so
    e' = (T A - A_f T) x + A_f e + T B xi (dense; resets are rare). With a time-varying map
    that jumps at the reset (``T_before`` = M(t-), ``T`` = M(t+)):
    e' = (M+ A - A_f M-) x + A_f e + M+ B xi.
    """
    if T_before is None:
        T_before = T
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
    Pf = reset_filter_covariance(Pf, rf)
    if matched:
        return Ptt, Pte, Pf.copy(), Pf
    J = np.zeros((nt + nf, nt + nf))
    J[:nt, :nt] = A
    J[nt:, :nt] = T @ A - Af @ T_before
    J[nt:, nt:] = Af
    Bn = np.vstack([np.eye(nt), T])
    P = np.block([[Ptt, Pte], [Pte.T, Pee]])
    P = J @ P @ J.T + Bn @ Qn @ Bn.T
    P = 0.5 * (P + P.T)
    return P[:nt, :nt], P[:nt, nt:], P[nt:, nt:], Pf


def _propagate_joint_varying(prep: Prepared, tr_t, tr_f, Ptt, Pte, Pee, ts: float, h: float, cache: dict):
    """One step of the joint [x; e] covariance with a time-varying map (docs/engine.md):
    e+ = M1 x+ - x_hat+ = (M1 Phi_t - Phi_f M0) x + Phi_f e + M1 w with M0 = M(ts) and
    M1 = M((ts + h)-), so the constant-T equations hold with D = M1 Phi_t - Phi_f M0 for
    T Phi_t - Phi_f T and M1 for T in the noise terms. D is used on its nonzero columns only,
    and M1 Qt M1^T from the cached T Qt T^T of M(t0) when M has moved only where Qt is zero."""
    T0 = prep.mapping_at(ts)
    T1 = prep.mapping_at(ts + h, before=True)
    key = id(tr_t)
    hit = cache.get(key)
    Tref = prep.T
    if hit is None:
        cache.clear()
        Qt = tr_t.qd()
        Phit, Phif = tr_t.phi(), tr_f.phi()
        A, B = Tref @ Phit, Phif @ Tref
        Dref = A - B
        # where the filter's own Phi_f reproduces the truth's (the same F on the states it keeps)
        # the two products differ only by the discretisations' round-off: exactly zero there
        Dref[np.abs(Dref) <= ROUNDOFF * (np.abs(A) + np.abs(B))] = 0.0
        hit = cache[key] = (Qt, Phit, Phif, Qt @ Tref.T, Tref @ Qt @ Tref.T, np.any(Qt != 0, axis=0), Dref,
                            np.any(Dref != 0, axis=0))
    Qt, Phit, Phif, QtT, TQtT, noisy, Dref, dcols = hit
    d0, d1 = T0 != Tref, T1 != Tref
    moved = np.flatnonzero(np.any(d0, axis=0) | np.any(d1, axis=0))
    if moved.size and np.any(noisy[moved]):
        QtT = Qt @ T1.T
        TQtT = T1 @ QtT
    if moved.size:  # D = Dref + (T1 - Tref) Phi_t - Phi_f (T0 - Tref), on the rows and columns that moved
        rows = np.flatnonzero(np.any(d0, axis=1) | np.any(d1, axis=1))
        D = Dref.copy()
        D[rows] += (T1[rows] - Tref[rows])[:, moved] @ Phit[moved]
        D[:, moved] -= Phif[:, rows] @ (T0[rows] - Tref[rows])[:, moved]
        cols = np.flatnonzero(np.any(D != 0, axis=0))
    else:
        D = Dref
        cols = np.flatnonzero(dcols)
    Z = tr_f.right_t(Pte)  # Pte Phi_f^T
    if cols.size:
        Dc = D[:, cols]
        Y = Ptt[:, cols] @ Dc.T  # Ptt D^T
        DZ = Dc @ Z[cols]
        Pee_new = Dc @ Y[cols] + DZ + DZ.T + tr_f.sandwich(Pee) + TQtT
        Pte = tr_t.left(Y + Z) + QtT
    else:
        Pee_new = tr_f.sandwich(Pee) + TQtT
        Pte = tr_t.left(Z) + QtT
    return tr_t.propagate_cov(Ptt), Pte, 0.5 * (Pee_new + Pee_new.T)
