"""Monte Carlo analysis: simulated truth, measurements and the filter, vectorised over runs.

Each run r draws from its own random streams, derived from the study seed and r alone
(``numpy.random.SeedSequence(seed, spawn_key=(r,))``), so a run's numbers do not depend on
how runs are grouped into blocks or spread over workers. Runs are processed in blocks; each
block returns the means and centred second moments of the aligned dyadic intervals of runs it
covers, and the study's statistics are reduced along one fixed tree over the run numbers
(:mod:`navsofe.estimation.reduction`), so they are the same bit for bit whatever the batch
size, the number of workers, the order in which blocks finish or where a study resumed.

Per run: x0 ~ N(mean, P0); x_{k+1} = Phi x_k + w_k with w_k = L_Qd xi_k drawn exactly from
Qd; z = h_truth(x) + v, v ~ N(0, R_truth). The filter is either an extended Kalman filter
("estimate": covariance, gain and H per run, relinearised about each run's estimate) or a
linearised filter ("nominal": one covariance and gain sequence computed about the nominal,
shared by all runs). Residual monitoring rejects |r| > k sqrt(h P h^T + R) per run.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from navsofe.errors import UserError
from navsofe.estimation.ekf import RunTransitions, relinearization
from navsofe.estimation.ekf_ud import CarriedRunFilters, carried_applies
from navsofe.estimation.faults import ZeroStream
from navsofe.estimation.filter_covariance import (
    FilterCovariance,
    TransitionCast,
    reset_filter_covariance,
)
from navsofe.estimation.nonlinear_truth import nonlinear_truth
from navsofe.estimation.problem import FILTER_PATHS, Prepared, Problem, blas_single_thread, substeps
from navsofe.estimation.reduction import combine_pieces, dyadic_pieces, piece_means, piece_moments
from navsofe.estimation.second_order import SecondOrderTerm, second_order_applies
from navsofe.estimation.ud import joseph_update, ud_factor, ud_to_cov, ud_update_inplace
from navsofe.estimation.whitening import decorrelate

#: Process-noise draws are made in chunks of this many steps (does not change the stream).
NOISE_CHUNK = 256
#: Output times whose per-run values a block keeps before reducing them (changes no number).
OUTPUT_CHUNK = 64


@dataclass
class BlockResult:
    """Moments over one block of runs (see :func:`combine_blocks`), model order, per piece:
    ``pieces`` (k, 2) holds the (first run, number of runs) of the aligned dyadic intervals the
    block covers (:func:`navsofe.estimation.reduction.dyadic_pieces`), and every statistic has
    that leading axis k.

    Per output time (k, n_out, n_f): ``err_mean`` and ``err_m2``, the mean and centred second
    moment of the estimation error e = T x - x_hat (states' units, squared); ``sigf_mean`` the
    mean filter-computed sigma; ``nees_mean`` (k, n_out) the mean NEES. ``derived``: name ->
    (mean, second moment, mean filter sigma). Per scalar update (k, n_scalar): residual mean and
    second moment, mean predicted sigma, mean NIS; ``rejected`` (n_scalar,) the block's count of
    rejecting runs.
    """

    block: int
    n_runs: int
    err_mean: np.ndarray  # (n_out, n_f), model order
    err_m2: np.ndarray
    sigf_mean: np.ndarray  # mean over runs of the filter-computed sigma
    nees_mean: np.ndarray  # (n_out,)
    derived: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    res_mean: np.ndarray | None = None  # (n_scalar,)
    res_m2: np.ndarray | None = None
    res_sigma_mean: np.ndarray | None = None
    nis_mean: np.ndarray | None = None
    rejected: np.ndarray | None = None  # counts
    pieces: np.ndarray | None = None  # (k, 2): first run, number of runs


def run_streams(seed: int, run: int) -> tuple[np.random.Generator, ...]:
    """The four independent random streams of one run.

    Parameters
    ----------
    seed : int
        The study's seed.
    run : int
        The run's number (0-based, over the whole study).

    Returns
    -------
    tuple of numpy.random.Generator
        Streams for the initial state, the process noise, the measurement noise and the
        resets, from ``SeedSequence(seed, spawn_key=(run,))``: a run's numbers depend only on
        the seed and its number, not on blocks, workers or executor.
    """
    ss = np.random.SeedSequence(seed, spawn_key=(run,))
    return tuple(np.random.default_rng(s) for s in ss.spawn(4))


def run_block(problem: Problem, seed: int, runs: range, block: int = 0, prepared: Prepared | None = None,
              noise_free: bool = False) -> BlockResult:
    """Simulate one block of Monte Carlo runs and return their sums.

    Parameters
    ----------
    problem : Problem
        Truth system, filter design and time line. ``problem.filter.linearization`` chooses an
        extended Kalman filter per run (``"estimate"``) or one gain sequence about the nominal
        shared by the runs (``"nominal"``); ``problem.filter.path`` must be ``"auto"`` or
        ``"event-loop"`` (Monte Carlo filters run the event loop).
    seed : int
        The study's seed (see :func:`run_streams`).
    runs : range
        The runs of this block (their numbers in the study).
    block : int
        The block's number; :func:`combine_blocks` merges blocks in this order.
    prepared : Prepared, optional
        ``Prepared(problem)``, to share between blocks.
    noise_free : bool
        Draw zeros for every random number (x0 = mean, w = v = 0): the deterministic response
        to the problem's faults (:mod:`navsofe.estimation.faults`).

    Returns
    -------
    BlockResult
        Means and centred second moments over the block's runs.

    References
    ----------
    Seed §2.6 (eqs 2.21–2.43: truth x0 ~ N(0, P0), x+ = Phi x + w, z = h(x) + v; the filter's
    propagation and scalar updates); Maybeck (1979) on Monte Carlo filter evaluation.
    """
    return run_blocks(problem, seed, [(block, runs)], prepared, noise_free)[0]


def run_blocks(problem: Problem, seed: int, blocks: Sequence[tuple[int, range]], prepared: Prepared | None = None,
               noise_free: bool = False) -> list[BlockResult]:
    """Simulate several blocks of Monte Carlo runs side by side, step by step.

    Every block keeps its own arrays (so its numbers are those of :func:`run_block` alone, bit
    for bit), and what does not depend on the runs is computed once per step for all of them:
    the truth's and the filter's transitions Phi, Qd and the noise square root, and with
    ``linearization = "nominal"`` the one covariance and gain sequence the runs share (the
    first block computes it, the others replay its gains) and the eigen-decomposition of that
    covariance at each output (NEES).

    Parameters
    ----------
    problem : Problem
        As :func:`run_block`.
    seed : int
        The study's seed.
    blocks : sequence of (int, range)
        (block number, its runs) of each block.
    prepared : Prepared, optional
        ``Prepared(problem)``.
    noise_free : bool
        As :func:`run_block`.

    Returns
    -------
    list of BlockResult
        One per block, in the order given.
    """
    path = problem.filter.path
    if path not in ("auto", "event-loop"):
        raise UserError(f"filter path {path!r} is not a Monte Carlo path: Monte Carlo filters run the event "
                        "loop (path 'auto' or 'event-loop')" if path in FILTER_PATHS else
                        f"filter path must be one of {', '.join(map(repr, FILTER_PATHS))}, got {path!r}")
    if not blocks:
        return []
    with blas_single_thread():
        return _run_lockstep(problem, seed, blocks, prepared, noise_free)


class _BlockRun:
    """One block's state in :func:`run_blocks`: its runs' streams, truth and estimates, filters,
    noise and sums."""

    def __init__(self, prep: Prepared, seed: int, runs: range, block: int, noise_free: bool, shared=None,
                 n_steps: int | None = None) -> None:
        problem = prep.problem
        self.runs, self.block = runs, block
        # A block of one run is simulated twice over: matrix products of one row take other BLAS
        # paths (gemv) than those of several (gemm), and a run's numbers must not depend on its block.
        self.streams = [run_streams(seed, r) if not noise_free else (ZeroStream(),) * 4
                        for r in (runs if len(runs) > 1 else [runs[0], runs[0]])]
        B = len(self.streams)
        self.X, Xh, Pf0 = _initial_draws(prep, self.streams)
        design = problem.filter
        self.truth_nl = nonlinear_truth(prep)
        second = second_order_applies(design.second_order, design.linearization, self.truth_nl is not None)
        if design.linearization == "estimate" and carried_applies(design.update, design.dtype) and not second:
            self.filt = CarriedRunFilters(prep, Pf0, B, lambda P: _RunFilters(P, B, "ud", np.float64))
        elif design.linearization == "estimate":  # the second-order term: covariance form (second_order.py)
            self.filt = _RunFilters(Pf0, B, design.update, design.dtype, SecondOrderTerm() if second else None)
        elif shared is not None:  # a later block of a group: the first block's gains
            self.filt = _SharedFollower(shared)
        else:
            self.filt = _SharedFilter(Pf0, design.update, design.dtype)
        self.Xh = Xh.astype(design.dtype)
        self.noise = _NoisePlan(self.streams, len(prep.scalars), prep.nt, n_steps)
        self.sums = _BlockSums(prep, runs)
        self.relin = relinearization(prep) if design.linearization == "estimate" else None
        if self.relin is not None:
            self.relin.midpoint = self.truth_nl is not None
        self.isc = 0


def _run_lockstep(problem: Problem, seed: int, blocks, prepared: Prepared | None, noise_free: bool) -> list[BlockResult]:
    prep = prepared or Prepared(problem)
    n_steps, t = 0, problem.t0
    for ev in prep.events:  # the propagation steps of the study (the process-noise draws it needs)
        n_steps += len(substeps(t, ev.time, prep.step_limit))
        t = ev.time
    lead = _BlockRun(prep, seed, blocks[0][1], blocks[0][0], noise_free, None, n_steps)
    shared = lead.filt if isinstance(lead.filt, _SharedFilter) else None
    group = [lead] + [_BlockRun(prep, seed, runs, b, noise_free, shared, n_steps) for b, runs in blocks[1:]]
    t = problem.t0
    for ev in prep.events:
        for ts, h in substeps(t, ev.time, prep.step_limit):
            tr_t, tr_f = prep.transitions(ts, h)
            cast = None
            for g in group:
                if cast is None or g.relin is not None:
                    cast = _step(prep, ts, h, tr_t, tr_f, g)
                else:
                    g.X, g.Xh = _step_states(prep, ts, h, tr_t, cast, g)
        t = ev.time
        if ev.reset:
            for g in group:
                g.X, g.Xh = _resets(prep, t, g.X, g.Xh, g.filt, g.streams)
        if ev.updates:
            for g in group:
                g.Xh, g.isc = _update_epoch(prep, ev.updates, t, g.X, g.Xh, g.filt, g.noise, g.sums, g.isc)
        if ev.output is not None:
            memo: dict = {}
            for g in group:
                g.sums.output(prep, ev.output, t, g.X, g.Xh, g.filt, memo)
    return [g.sums.result(g.block, len(g.runs)) for g in group]


def _initial_draws(prep: Prepared, streams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truth states X (runs, n_t), filter estimates (runs, n_f) and the filter's P0, in
    internal order: x0 ~ N(mean, P0) and x_hat0 = T mean (seed eqs 2.26-2.27), or a joint
    draw of [x; e] from the initial condition of a restart."""
    problem = prep.problem
    T, nt, nf = prep.T, prep.nt, prep.nf
    if problem.initial is not None:
        ini = problem.initial
        Pj = np.block([[ini.p_tt, ini.p_te], [ini.p_te.T, ini.p_ee]])
        Lj = _chol_psd(Pj)
        mean = np.zeros(nt) if ini.x_mean is None else np.asarray(ini.x_mean, float)
        draws = np.stack([s[0].standard_normal(nt + nf) for s in streams]) @ Lj.T
        X = (draws[:, :nt] + mean)[:, prep.st.order]
        E0 = draws[:, nt:][:, prep.sf.order]
        return X, X @ T.T - E0, prep.sf.permute(ini.p_filter)
    mean, P0 = prep.truth_initial()
    L0 = _chol_psd(P0)
    X = np.stack([s[0].standard_normal(nt) for s in streams]) @ L0.T + mean
    Xh = np.broadcast_to(T @ mean, (len(streams), nf)).copy()
    return X, Xh, prep.filter_initial()


class _NoisePlan:
    """Standard normals of the runs: measurement noise for every scalar event, drawn up front,
    and process noise in chunks of :data:`NOISE_CHUNK` steps (the chunking does not change
    the streams). Given the study's number of steps ``n_steps``, the next chunk is drawn on a
    background thread while the current one is used (numpy's generators release the GIL while
    they fill an array; each run's process-noise stream is drawn by that thread alone, in
    order, so the numbers are the same), never beyond the last step."""

    def __init__(self, streams, n_scalars: int, nt: int, n_steps: int | None = None) -> None:
        self.streams, self.nt = streams, nt
        B = len(streams)
        self.v_std = np.stack([s[2].standard_normal(n_scalars) for s in streams]) if n_scalars else np.zeros((B, 0))
        self._buf = None
        self._pos = NOISE_CHUNK
        self._chunks = -(-n_steps // NOISE_CHUNK) if n_steps is not None else None  # chunks the study needs
        self._drawn = 0
        self._pending = None

    def _fill(self, buf: np.ndarray | None) -> np.ndarray:
        if buf is None:
            buf = np.empty((len(self.streams), NOISE_CHUNK, self.nt))
        for r, s in enumerate(self.streams):  # each run's chunk drawn in place (no stacked copy)
            s[1].standard_normal(out=buf[r])
        return buf

    def next_xi(self) -> np.ndarray:
        """Standard normals (runs, n_t) for one propagation step."""
        if self._pos >= NOISE_CHUNK:
            spare = self._buf
            self._buf = self._pending.result() if self._pending is not None else self._fill(None)
            self._pending = None
            self._drawn += 1
            if self._chunks is not None and self._drawn < self._chunks:
                self._pending = _noise_pool().submit(self._fill, spare)
            self._pos = 0
        xi = self._buf[:, self._pos].copy()
        self._pos += 1
        return xi


_NOISE_POOL: dict[int, ThreadPoolExecutor] = {}


def _noise_pool() -> ThreadPoolExecutor:
    """This process's one background thread for the process-noise draws (a forked child makes
    its own)."""
    pool = _NOISE_POOL.get(os.getpid())
    if pool is None:
        pool = _NOISE_POOL[os.getpid()] = ThreadPoolExecutor(max_workers=1, thread_name_prefix="navsofe-noise")
    return pool


def _truth_step(prep: Prepared, ts: float, h: float, tr_t, X, noise: _NoisePlan, truth_nl=None):
    """The truth over one step: x+ = Phi_t x + w (w drawn exactly from Qd), or with ``truth_nl``
    (:mod:`navsofe.estimation.nonlinear_truth`) each run on its own trajectory; then the
    problem's state jumps that fall in the step."""
    if truth_nl is None:
        X = tr_t.propagate_states(X) + tr_t.draw_noise(noise.next_xi())
    else:
        X = truth_nl.step(ts, h, tr_t, X, noise.next_xi())
    for f in prep.problem.faults:  # a state jump in the truth, at the end of its step
        if f.kind == "state_jump" and ts < f.time <= ts + h:
            X[:, prep.st.inverse[f.state]] += f.size
    return X


def _step(prep: Prepared, ts: float, h: float, tr_t, tr_f, g: _BlockRun):
    """One step of a block: truth x+ = Phi_t x + w, estimates x_hat+ = Phi_f x_hat and the
    filter covariance. With ``g.relin`` (the EKF, :mod:`navsofe.estimation.ekf`) each run's
    Phi_f and Qd_f are those of its own trajectory, the reference corrected by its estimation
    error at the step's start; with ``g.truth_nl`` the EKF's estimates follow the same midpoint
    rule as the truth. Returns the filter's transition as cast (for :func:`_step_states`)."""
    if g.relin is not None:
        tr_f = g.relin(ts, h, tr_f, g.X, g.Xh)
    g.X = _truth_step(prep, ts, h, tr_t, g.X, g.noise, g.truth_nl)
    cast = g.filt.cast(tr_f)
    g.Xh = g.filt.propagate(cast, g.Xh)
    return cast


def _step_states(prep: Prepared, ts: float, h: float, tr_t, cast, g: _BlockRun):
    """:func:`_step` for a block whose filter covariance another block of its group propagated
    (the shared linearised filter): its truth and estimates only."""
    return _truth_step(prep, ts, h, tr_t, g.X, g.noise, g.truth_nl), g.filt.propagate(cast, g.Xh)


def _resets(prep: Prepared, t: float, X, Xh, filt, streams):
    """Re-initialised states: the truth's x_I drawn afresh from N(0, C_I), the filter's
    estimates x_hat_J zero and covariance reset (:func:`reset_filter_covariance`)."""
    rt, rf = prep.resets(t)
    X = X.copy()
    for idx, cov in rt:
        L = _chol_psd(np.asarray(cov, dtype=float))
        xi = np.stack([s[3].standard_normal(len(idx)) for s in streams])
        X[:, idx] = xi @ L.T
    Xh = Xh.copy()
    for idx, _cov in rf:
        Xh[:, idx] = 0.0
    if rf:
        filt.reset(rf)
    return X, Xh


def _update_epoch(prep: Prepared, updates, t: float, X, Xh, filt, noise: _NoisePlan, sums, isc: int):
    """The epoch's measurements, each as sequential scalars; returns (x_hat, next scalar index).

    Per measurement: z = h_truth(x) + v with v = L_R xi (v ~ N(0, R_truth)), the residual
    z - h_filter(x_hat) whitened with the filter's R, then for scalar j the residual corrected
    for the earlier scalars' updates, r_j = z_j - h_j(x_hat^-) - H_j (x_hat - x_hat^-). A
    quantised measurement (``Measurement.quantized``, R diagonal) forms r_j from the stored
    values, Q_truth(z_j) - Q_filter(z_j - r_j) (seed §4.4.3)."""
    filt.begin_epoch()
    st_inv, sf_inv = prep.st.inverse, prep.sf.inverse
    for i, comps in updates:
        mt, mf = prep.pairs[i]
        m = len(comps)
        Xhm = Xh[:, sf_inv]
        z_true = np.asarray(mt.h(X[:, st_inv], t))
        Rt = np.atleast_2d(mt.noise(t))
        _, _, Hf_nom, Rf = prep.measurement_rows(i, t)
        lt = np.linalg.cholesky(Rt) if Rt.size > 1 else np.sqrt(Rt)
        z = z_true + noise.v_std[:, isc : isc + m] @ lt.T
        zhat = np.asarray(mf.h(Xhm, t), dtype=float)
        Hf = filt.rows(mf, Xhm, t, Hf_nom, prep.sf.order)
        Hf_w, rf, res_raw = decorrelate(Hf, Rf, z - zhat)  # sequential scalar form
        quantized = getattr(mt, "quantized", False) or getattr(mf, "quantized", False)
        if quantized and res_raw is not None and np.count_nonzero(Rf - np.diag(np.diagonal(Rf))):
            raise UserError(f"measurement {mt.name!r}: a quantised measurement needs a diagonal R")
        Xh0 = Xh.copy()
        for j in range(m):
            hj = Hf_w[..., j, :] if Hf_w.ndim == 3 else Hf_w[j]
            if Hf_w.ndim == 3:
                r = res_raw[:, j] - np.einsum("bi,bi->b", hj, Xh - Xh0)
            else:
                r = res_raw[:, j] - (Xh - Xh0) @ hj
            if quantized:  # the stored measurement minus the stored prediction
                r = mt.quantize(z[:, j], t, j) - mf.quantize(z[:, j] - r, t, j)
            Xh, sig, ok = filt.update(Xh, hj, rf[j], r, mf.threshold)
            sums.scalar(isc, r, sig, ok)
            isc += 1
    filt.end_epoch()
    return Xh, isc


def _accepted(r: np.ndarray, sig: np.ndarray, threshold: float | None) -> np.ndarray:
    """Residual monitoring: accept |r| <= k sqrt(h P h^T + R) (all when k is None)."""
    return np.ones(r.shape[0], dtype=bool) if threshold is None else np.abs(r) <= threshold * sig


class _RunFilters:
    """Extended Kalman filters, one covariance per run (``linearization = "estimate"``):
    H relinearised about each run's estimate, the scalar updates Bierman's on per-run U-D
    factors (formed at each epoch, seed eqs 2.34-2.42) or the Joseph form. With ``second_order``
    the propagation adds the second-order terms, the estimates' bias and the accumulated
    covariance (:mod:`.second_order`)."""

    def __init__(self, Pf0: np.ndarray, B: int, update: str, dtype, second_order=None) -> None:
        self.second_order = second_order
        nf = Pf0.shape[-1]
        self.P = np.broadcast_to(np.asarray(Pf0, dtype=dtype), (B, nf, nf)).copy()
        self.ud = update == "ud"
        self.dtype = dtype
        self.cast = TransitionCast(dtype)
        self._U = self._d = None

    def propagate(self, trf, Xh):
        cov = trf.covariance_transition(Xh) if isinstance(trf, RunTransitions) else trf
        P = self.P
        self.P = cov.propagate_cov(P)
        terms = self.second_order.increment(trf, P) if self.second_order is not None else None
        if terms is None:
            return trf.propagate_states(Xh)
        b, dq = terms
        c = dq.shape[1]
        self.P[:, :c, :c] += dq.astype(self.P.dtype)
        out = trf.propagate_states(Xh)
        out[:, :c] += b.astype(out.dtype)
        return out

    def reset(self, rf) -> None:
        self.P = reset_filter_covariance(self.P, rf)
        if self.second_order is not None:
            self.second_order.restart()

    def rows(self, mf, Xhm, t: float, H_nominal, order):
        return mf.jacobian(Xhm, t)[..., order] if not mf.linear else H_nominal

    def begin_epoch(self) -> None:
        if self.second_order is not None:
            self.second_order.restart()
        if self.ud:
            self._U, self._d = ud_factor(self.P)

    def update(self, Xh, hj, rvar: float, r, threshold):
        """One scalar update of every run; returns (x_hat, predicted residual sigma, accepted)."""
        B, nf = Xh.shape
        hb = np.ascontiguousarray(np.broadcast_to(hj, (B, nf)), dtype=self.dtype)
        if self.ud:
            f = np.einsum("bji,bj->bi", self._U, hb)
            a = np.einsum("bi,bi->b", self._d, f * f) + rvar
        else:
            a = np.einsum("bi,bij,bj->b", hb, self.P, hb) + rvar
        sig = np.sqrt(a)
        ok = _accepted(r, sig, threshold)
        if self.ud:
            k, _ = ud_update_inplace(self._U, self._d, hb, np.full(B, rvar, dtype=self.dtype), ok)
        else:
            P2, k = joseph_update(self.P, hb, np.full(B, rvar, dtype=self.dtype))
            self.P = np.where(ok[:, None, None], P2, self.P)
            k = np.where(ok[:, None], k, 0.0)
        return Xh + (k * r[:, None]).astype(self.dtype), sig, ok

    def end_epoch(self) -> None:
        if self.ud:
            self.P = ud_to_cov(self._U, self._d)

    def covariance(self) -> np.ndarray:
        return self.P


class _SharedFilter:
    """One covariance and gain sequence about the nominal, shared by the runs
    (``linearization = "nominal"``, as MSOFE's covariance mode analyses a filter)."""

    def __init__(self, Pf0: np.ndarray, update: str, dtype) -> None:
        self.cov = FilterCovariance(Pf0, update, dtype)
        self.cast = TransitionCast(dtype)
        self.gains: list[tuple[np.ndarray, float]] = []  # this epoch's (k, a), for _SharedFollower

    def propagate(self, trf, Xh):
        self.cov.P = trf.propagate_cov(self.cov.P)
        return trf.propagate_states(Xh)

    def reset(self, rf) -> None:
        self.cov.P = reset_filter_covariance(self.cov.P, rf).astype(self.cov.dtype)

    def rows(self, mf, Xhm, t: float, H_nominal, order):
        return H_nominal

    def begin_epoch(self) -> None:
        self.cov.begin_epoch()
        self.gains = []

    def update(self, Xh, hj, rvar: float, r, threshold):
        """One scalar update (one gain for every run); returns (x_hat, sigma, accepted)."""
        k, a = self.cov.update(hj, rvar)
        self.gains.append((np.array(k, copy=True), a))
        return _shared_gain_update(Xh, k, a, r, threshold, self.cov.dtype)

    def end_epoch(self) -> None:
        self.cov.end_epoch()

    def covariance(self) -> np.ndarray:
        return self.cov.P


def _shared_gain_update(Xh, k, a, r, threshold, dtype):
    """x_hat + k r for the runs whose residual passes monitoring; (x_hat, sigma, accepted)."""
    sig = np.full(Xh.shape[0], np.sqrt(a))
    ok = _accepted(r, sig, threshold)
    return Xh + np.where(ok[:, None], np.asarray(k)[None, :] * r[:, None], 0.0).astype(dtype), sig, ok


class _SharedFollower:
    """A later block of a :func:`run_blocks` group with the linearised filter: the first block's
    :class:`_SharedFilter` propagates and updates the covariance (it is the same for every run);
    this block applies the same transitions to its estimates and replays the epoch's gains."""

    def __init__(self, lead: _SharedFilter) -> None:
        self.lead = lead
        self.cast = lead.cast
        self._i = 0

    def propagate(self, trf, Xh):
        return trf.propagate_states(Xh)

    def reset(self, rf) -> None:  # the first block reset the covariance
        pass

    def rows(self, mf, Xhm, t: float, H_nominal, order):
        return H_nominal

    def begin_epoch(self) -> None:
        self._i = 0

    def update(self, Xh, hj, rvar: float, r, threshold):
        k, a = self.lead.gains[self._i]
        self._i += 1
        return _shared_gain_update(Xh, k, a, r, threshold, self.lead.cov.dtype)

    def end_epoch(self) -> None:
        pass

    def covariance(self) -> np.ndarray:
        return self.lead.cov.P


class _BlockSums:
    """The block's output statistics, per dyadic piece of its runs: per output time the mean and
    centred second moment of the estimation error e = T x - x_hat, the mean filter sigma and
    NEES; per scalar update the residual's mean and second moment, the mean predicted sigma,
    NIS and rejections.

    The per-run values are kept (per scalar update for the whole block, per output time for
    :data:`OUTPUT_CHUNK` outputs at a time) and reduced together: one pass of the pieces' trees
    over many columns instead of one per quantity and time, the same elementwise operations.
    """

    def __init__(self, prep: Prepared, runs: range) -> None:
        n_out, nf, n_sc = len(prep.output_times), prep.nf, len(prep.scalars)
        self.pieces = dyadic_pieces(runs.start, runs.stop)
        self.layout = [(s - runs.start, n) for s, n in self.pieces]
        self.n_runs = len(runs)
        k = len(self.pieces)
        self.err_mean = np.zeros((k, n_out, nf))
        self.err_m2 = np.zeros((k, n_out, nf))
        self.sigf_mean = np.zeros((k, n_out, nf))
        self.nees_mean = np.zeros((k, n_out))
        self.names = [n for n, _u, _r in prep.derived_rows(prep.problem.t0)]
        self.derived = {n: (np.zeros((k, n_out)), np.zeros((k, n_out)), np.zeros((k, n_out))) for n in self.names}
        self.res_mean = np.zeros((k, n_sc))
        self.res_m2 = np.zeros((k, n_sc))
        self.res_sig = np.zeros((k, n_sc))
        self.nis = np.zeros((k, n_sc))
        self.rejected = np.zeros(n_sc, dtype=np.int64)
        self._sc: list = []  # (isc, r, sigma, NIS) per scalar, reduced in result()
        self._out: list = []  # (k, E, sigma or None, NEES, derived values, derived sigmas or None)
        self._shared_sd: dict[int, np.ndarray] = {}
        self.prep_inverse = prep.sf.inverse

    def scalar(self, isc: int, r, sig, ok) -> None:
        self._sc.append((isc, np.asarray(r, float), np.asarray(sig, float), np.asarray((r / sig) ** 2, float)))
        self.rejected[isc] = int(np.count_nonzero(~ok[:self.n_runs]))

    def _reduce_scalars(self) -> None:
        if not self._sc:
            return
        lay = self.layout
        idx = [q[0] for q in self._sc]
        self.res_mean[:, idx], self.res_m2[:, idx] = piece_moments(np.stack([q[1] for q in self._sc], axis=1), lay)
        self.res_sig[:, idx] = piece_means(np.stack([q[2] for q in self._sc], axis=1), lay)
        self.nis[:, idx] = piece_means(np.stack([q[3] for q in self._sc], axis=1), lay)
        self._sc = []

    def output(self, prep: Prepared, k: int, t: float, X, Xh, filt, memo: dict | None = None) -> None:
        """Record output time k of the filters ``filt``: their covariance, per run (B, n, n) or
        shared (n, n), or the statistics carried U-D factors give directly
        (:meth:`navsofe.estimation.ekf_ud.CarriedRunFilters.output_statistics`). ``memo``: a dict
        shared by the blocks of a :func:`run_blocks` group at this output (a shared covariance's
        eigen-decomposition is computed once)."""
        E = X @ prep.mapping_at(t).T - Xh.astype(float)  # e = M(t) x - x_hat (M = T if constant)
        rows = prep.derived_rows(t)
        Rm = np.array([row for _n, _u, row in rows], dtype=float).reshape(len(rows), E.shape[1])
        stats = filt.output_statistics(E, Rm) if hasattr(filt, "output_statistics") else None
        if stats is not None:
            sd, S2, nees = stats
            per_run = True
        else:
            raw = filt.covariance()
            if memo is not None and memo.get("raw") is raw:  # the group's shared covariance, as cast
                P = memo["cast"]
            else:
                P = np.asarray(raw, dtype=float)
                if memo is not None:
                    memo.update(raw=raw, cast=P)
            per_run = P.ndim == 3
            sd = np.sqrt(np.clip(np.diagonal(P, axis1=-2, axis2=-1), 0, None))
            nees = _nees(E, P, memo)
            if per_run and rows:  # row^T P_r row of every derived row and run, one batched product
                S2 = np.sum((P @ Rm.T) * Rm.T, axis=1)
        dvals = {name: E @ row for name, _u, row in rows}
        if per_run:
            dsig = {name: np.sqrt(np.clip(S2[:, j], 0, None)) for j, (name, _u, _r) in enumerate(rows)}
        else:
            self._shared_sd[k] = sd
            for name, _u, row in rows:
                self.derived[name][2][:, k] = np.sqrt(max(float(row @ P @ row), 0.0))
            sd = dsig = None
        self._out.append((k, E, sd, nees, dvals, dsig))
        if len(self._out) >= OUTPUT_CHUNK:
            self._reduce_outputs()

    def _reduce_outputs(self) -> None:
        """The kept outputs' per-run values reduced over the pieces, all at once."""
        if not self._out:
            return
        lay, sf_inv, out = self.layout, self.prep_inverse, self._out
        ks = [q[0] for q in out]
        em, e2 = piece_moments(np.stack([q[1] for q in out], axis=1), lay)  # (pieces, m, n_f)
        self.err_mean[:, ks] = em[:, :, sf_inv]
        self.err_m2[:, ks] = e2[:, :, sf_inv]
        self.nees_mean[:, ks] = piece_means(np.stack([q[3] for q in out], axis=1), lay)
        per_run = [q for q in out if q[2] is not None]
        if per_run:
            kr = [q[0] for q in per_run]
            self.sigf_mean[:, kr] = piece_means(np.stack([q[2] for q in per_run], axis=1), lay)[:, :, sf_inv]
        for kk, sd in self._shared_sd.items():
            self.sigf_mean[:, kk] = np.broadcast_to(sd, (len(lay), sd.size))[:, sf_inv]
        self._shared_sd = {}
        for name in self.names:
            have = [q for q in out if name in q[4]]
            if have:
                dm, d2 = piece_moments(np.stack([q[4][name] for q in have], axis=1), lay)  # (pieces, m)
                kd = [q[0] for q in have]
                self.derived[name][0][:, kd] = dm
                self.derived[name][1][:, kd] = d2
            have = [q for q in per_run if name in q[5]]
            if have:
                self.derived[name][2][:, [q[0] for q in have]] = piece_means(
                    np.stack([q[5][name] for q in have], axis=1), lay)
        self._out = []

    def result(self, block: int, n_runs: int) -> BlockResult:
        self._reduce_scalars()
        self._reduce_outputs()
        return BlockResult(block, n_runs, self.err_mean, self.err_m2, self.sigf_mean, self.nees_mean,
                           self.derived, self.res_mean, self.res_m2, self.res_sig, self.nis, self.rejected,
                           np.array(self.pieces, dtype=np.int64).reshape(-1, 2))


def _nees(E: np.ndarray, P: np.ndarray, memo: dict | None = None) -> np.ndarray:
    """e^T P^-1 e per run over the states with nonzero variance.

    P is scaled to its correlation matrix first (states in rad^2 next to clock states in
    m^2 span 30 orders of magnitude, which would make a pseudo-inverse's relative cut-off drop
    the small-unit states); zero-variance states are left out (their estimate is exact by the
    filter's own account). A shared covariance (2-D) is inverted on its numerical range
    (eigenvalues of the correlation matrix above 1e-10: a rank-deficient P, e.g. two states
    that are exactly correlated, gives e^T P^+ e with dof = rank); per-run covariances are
    solved directly (pseudo-inverse only where singular); a run whose solution gives a negative
    (or NaN) NEES, a covariance that lost positive definiteness in single precision, is
    evaluated on the numerical range of its correlation matrix instead, so NEES >= 0 always.
    ``memo`` (a dict) keeps a shared covariance's scaling and eigen-decomposition for the next
    call with the same P (the blocks of a :func:`run_blocks` group at one output).
    """
    if P.ndim == 2 and memo is not None and memo.get("P") is P:
        idx, s, V, w, ok = memo["eig"]
        if idx is None:
            return np.zeros(E.shape[0])
        proj = (E[:, idx] / s) @ V[:, ok]
        return np.einsum("bi,bi->b", proj / w[ok], proj)
    d = np.diagonal(P, axis1=-2, axis2=-1)
    keep = np.any(d > 0, axis=tuple(range(d.ndim - 1))) if d.ndim > 1 else d > 0
    if not keep.any():
        if P.ndim == 2 and memo is not None:
            memo.update(P=P, eig=(None,) * 5)
        return np.zeros(E.shape[0])
    idx = np.nonzero(keep)[0]
    Pk = P[..., idx[:, None], idx[None, :]]
    s = np.sqrt(np.clip(np.diagonal(Pk, axis1=-2, axis2=-1), 0, None))
    s = np.where(s > 0, s, 1.0)
    C = Pk / (s[..., :, None] * s[..., None, :])
    Ek = E[:, idx] / s
    if C.ndim == 2:
        w, V = np.linalg.eigh(0.5 * (C + C.T))
        ok = w > 1e-10 * max(float(w[-1]), 1e-300)
        if memo is not None:
            memo.update(P=P, eig=(idx, s, V, w, ok))
        proj = Ek @ V[:, ok]
        return np.einsum("bi,bi->b", proj / w[ok], proj)
    try:
        sol = np.linalg.solve(C, Ek[..., None])[..., 0]
    except np.linalg.LinAlgError:
        Ci = np.linalg.pinv(C, rcond=1e-10, hermitian=True)
        sol = np.einsum("bij,bj->bi", Ci, Ek)
    q = np.einsum("bi,bi->b", Ek, sol)
    bad = ~(q >= 0)  # a covariance that lost definiteness (single precision): its numerical range only
    if bad.any():
        w, V = np.linalg.eigh(0.5 * (C[bad] + np.swapaxes(C[bad], -1, -2)))
        ok = w > 1e-10 * np.maximum(w[:, -1:], 1e-300)
        proj = np.einsum("bij,bi->bj", V, Ek[bad])
        q[bad] = np.sum(np.where(ok, proj**2 / np.where(ok, w, 1.0), 0.0), axis=1)
    return q


def _chol_psd(P: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(0.5 * (P + P.T))
        return V * np.sqrt(np.clip(w, 0.0, None))


@dataclass
class MonteCarloResult:
    """A Monte Carlo study's statistics (see :func:`combine_blocks`): ensemble mean and standard
    deviation of the estimation error, the mean filter-computed sigma and NEES per output time,
    derived outputs (name -> (unit, mean, std, filter sigma)), and per scalar update the
    residual mean/std, mean predicted sigma, NIS and rejection counts."""

    times: np.ndarray
    state_names: list[str]
    state_units: list[str]
    state_groups: list[str]
    n_runs: int
    error_mean: np.ndarray
    error_std: np.ndarray
    sigma_filter: np.ndarray
    nees_mean: np.ndarray
    derived: dict[str, tuple[str, np.ndarray, np.ndarray, np.ndarray]]  # unit, mean, std, sigma_filter
    scalar_times: np.ndarray
    scalar_types: list[str]
    scalar_components: list[str]
    residual_mean: np.ndarray
    residual_std: np.ndarray
    residual_sigma: np.ndarray
    nis_mean: np.ndarray
    rejected: np.ndarray


def combine_blocks(prep: Prepared, blocks: list[BlockResult]) -> MonteCarloResult:
    """Combine block sums into the study's statistics, in block order.

    Parameters
    ----------
    prep : Prepared
        The prepared problem (labels and units).
    blocks : list of BlockResult
        Every block of the study, in any order.

    Returns
    -------
    MonteCarloResult
        Means, standard deviations (ddof = 1) and mean filter sigmas over all runs, reduced
        along one fixed tree over the run numbers (:func:`navsofe.estimation.reduction.combine_pieces`):
        the same bit for bit whatever the batch size, the workers, the order in which the
        blocks finished or the point a study resumed from.

    References
    ----------
    Chan, Golub & LeVeque (1979): pairwise update of the mean and the centred second moment.
    """
    blocks = sorted(blocks, key=lambda b: b.block)
    if any(b.pieces is None for b in blocks):
        raise UserError("a checkpointed block has no run pieces (written by an older navsofe): run the study "
                        "again without --resume")
    has_sc = len(prep.scalars) > 0
    names = list(blocks[0].derived)

    def moments(b: BlockResult, i: int) -> list:
        q = [(b.err_mean[i], b.err_m2[i]), (b.sigf_mean[i], None), (b.nees_mean[i], None)]
        for name in names:
            dm, d2, ds = b.derived[name]
            q += [(dm[i], d2[i]), (ds[i], None)]
        if has_sc:
            q += [(b.res_mean[i], b.res_m2[i]), (b.res_sigma_mean[i], None), (b.nis_mean[i], None)]
        return q

    n, q = combine_pieces([(int(s0), int(size), moments(b, i)) for b in blocks
                           for i, (s0, size) in enumerate(b.pieces)])
    ddof = 1 if n > 1 else 0
    (em, e2), (sigf, _), (nees, _) = q[:3]
    std = np.sqrt(e2 / max(n - ddof, 1))
    derived = {}
    units = {name: unit for name, unit, _ in prep.derived_rows(prep.problem.t0)}
    for j, name in enumerate(names):
        (dm, d2), (sf, _) = q[3 + 2 * j: 5 + 2 * j]
        derived[name] = (units.get(name, ""), dm, np.sqrt(d2 / max(n - ddof, 1)), sf)
    if has_sc:
        (rm, r2), (rsig, _), (nis, _) = q[3 + 2 * len(names):]
        rstd = np.sqrt(r2 / max(n - ddof, 1))
    else:
        rm = rstd = rsig = nis = np.zeros(0)
    return MonteCarloResult(
        times=prep.output_times,
        **prep.result_labels(),
        n_runs=n,
        error_mean=em,
        error_std=std,
        sigma_filter=sigf,
        nees_mean=nees,
        derived=derived,
        residual_mean=rm,
        residual_std=rstd,
        residual_sigma=rsig,
        nis_mean=nis,
        rejected=sum(b.rejected for b in blocks) if has_sc else np.zeros(0, dtype=np.int64),
    )
