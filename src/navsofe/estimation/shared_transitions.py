"""A reduced filter's transitions taken from the truth's discretisation of the same step.

A filter model that is the truth's restricted to some of its states (no retuning: F_f =
F_t[keep, keep], Qc_f = Qc_t[keep, keep]), possibly with extra first-order Markov or random-walk
states of its own (combination states), declares it with ``transition_restriction()`` ->
``(parent, keep, lam_rate, q)`` (``keep``: the truth states of its first ``len(keep)`` states,
model order; ``lam_rate``, ``q``: F and Qc of its extra diagonal states). When every coupled
truth state is kept (in the same internal order) and no dropped truth state both drives the
coupled ones and has noise of its own, the filter's Phi and Qd over a step are the truth's on
the kept states, exactly (Phi_cc, Qd_cc and Qd_cd involve only the coupled states and the
noisy drivers, which the two share; Phi_cd and Phi_dd are taken column by column), plus, for
the extra states, lam = exp(f h) and Qd = q (exp(2 f h) - 1) / (2 f) (q h for a random walk).
The filter then needs no discretisation of its own (docs/engine.md, "The compiled joint loop").
"""

from __future__ import annotations

import numpy as np

from navsofe.estimation.discretize import Structure, Transition

__all__ = ["RestrictedTransitions"]


class RestrictedTransitions:
    """Filter transitions cut from truth transitions (module docstring).

    Parameters
    ----------
    truth, filt : Structure
        The truth's and the filter's internal orders.
    keep : ndarray of int
        Truth model index of each of the filter's first ``len(keep)`` model states.
    rate, q : ndarray
        F [1/s] and Qc of the filter's extra diagonal states (model order after the kept ones).

    Call it as ``rt(tr_t, h)``: the filter's Transition for the truth's ``tr_t`` over ``h`` [s],
    or None when the step has a dropped noisy driver (the caller discretises the filter).
    """

    def __init__(self, truth: Structure, filt: Structure, keep, rate, q) -> None:
        keep = np.asarray(keep, dtype=int)
        nk = len(keep)
        c = truth.nc
        self.nc = c
        d_model = filt.order[c:]
        self.kept_d = d_model < nk  # filter D states that are truth states
        self.truth_d = truth.inverse[keep[d_model[self.kept_d]]] - c  # their truth D positions
        self.kept_pos = np.flatnonzero(self.kept_d)
        self.extra_pos = np.flatnonzero(~self.kept_d)
        extra = d_model[~self.kept_d] - nk
        self.rate = np.asarray(rate, dtype=float)[extra]
        self.q = np.asarray(q, dtype=float)[extra]
        dropped = np.setdiff1d(np.arange(truth.n), keep)
        self.dropped_d = truth.inverse[dropped] - c
        self._cache: dict[int, tuple] = {}
        self._extra: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._last_noise: tuple | None = None
        self._batch: tuple | None = None

    @staticmethod
    def build(problem, st: Structure, sf: Structure) -> RestrictedTransitions | None:
        """The sharing for ``problem`` when its filter declares a restriction of its truth and
        the structures fit (module docstring), else None."""
        if problem.filter.matched:
            return None
        fdyn, tdyn = problem.filter.system.dynamics, problem.truth.dynamics
        declare = getattr(fdyn, "transition_restriction", None)
        r = declare() if callable(declare) else None
        if r is None or r[0] is not tdyn:
            return None
        _parent, keep, rate, q = r
        keep = np.asarray(keep, dtype=int)
        c = st.nc
        if sf.nc != c or len(keep) > len(fdyn.states):
            return None
        fc = sf.order[:c]
        if np.any(fc >= len(keep)) or not np.array_equal(keep[fc], st.order[:c]):
            return None  # the coupled states are not the truth's, in the same order
        if tdyn.time_invariant != fdyn.time_invariant:
            return None
        out = RestrictedTransitions(st, sf, keep, rate, q)
        return out if np.all(out.dropped_d >= 0) else None

    def _cut_columns(self, src_cd: np.ndarray) -> np.ndarray:
        """The filter's Phi_cd from the truth's: its kept D columns, zeros on the extra states
        (one gather: the truth's columns followed by a zero column the extra states take)."""
        idx = self.__dict__.get("_gather")
        if idx is None:
            idx = np.empty(len(self.kept_d), dtype=np.intp)
            idx[self.kept_pos] = self.truth_d
            idx[self.extra_pos] = -1  # the zero column appended below
            self._gather = idx
            self._contiguous = not self.extra_pos.size
        if self._contiguous:
            return src_cd.take(idx, axis=1)
        padded = np.empty((src_cd.shape[0], src_cd.shape[1] + 1))
        padded[:, :-1] = src_cd
        padded[:, -1] = 0.0
        return padded.take(idx, axis=1)

    def _extra_blocks(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        hit = self._extra.get(h)
        if hit is None:
            f, q = self.rate, self.q
            lam = np.exp(f * h)
            with np.errstate(divide="ignore", invalid="ignore"):
                qd = np.where(f != 0, q * np.expm1(2.0 * f * h) / np.where(f != 0, 2.0 * f, 1.0), q * h)
            hit = self._extra[h] = (lam, qd)
        return hit

    def __call__(self, tr: Transition, h: float) -> Transition | None:
        key = id(tr)
        hit = self._cache.get(key)
        if hit is not None and hit[0] is tr:
            return hit[1]
        h = float(round(h, 12))
        row = getattr(tr, "_row", None)
        if row is not None:  # a step of a TransitionBatch: the whole batch cut at once
            return self._from_batch(tr, row[0], row[1], h)
        # the same truth noise (and lambdas) give the same filter arrays, so that what is cached
        # on their identity (the U-D noise factors of the compiled loops) is found again
        last = self._last_noise
        if last is not None and (last[0][0] is tr.qd_cc and last[0][1] is tr.qd_cd and last[0][2] is tr.qd_dd
                                 and last[0][3] is tr.lam and last[0][4] == h):
            lam, qd_cd, qd_dd, has_qcd, noisy = last[1]
        else:
            src = (tr.qd_cc, tr.qd_cd, tr.qd_dd, tr.lam, h)
            dd = self.dropped_d
            noisy = dd[tr.qd_dd[dd] > 0]  # dropped states with noise of their own
            kd, td = self.kept_pos, self.truth_d
            qd_cd = np.zeros((self.nc, len(self.kept_d)))
            qd_cd[:, kd] = tr.qd_cd[:, td]
            lam = np.empty(len(self.kept_d))
            qd_dd = np.empty(len(self.kept_d))
            lam[kd] = tr.lam[td]
            qd_dd[kd] = tr.qd_dd[td]
            if self.extra_pos.size:
                lx, qx = self._extra_blocks(h)
                lam[self.extra_pos] = lx
                qd_dd[self.extra_pos] = qx
            has_qcd = bool(np.any(qd_cd))
            self._last_noise = (src, (lam, qd_cd, qd_dd, has_qcd, noisy))
        has_cd = False
        if tr.has_cd:
            src_cd = tr.phi_cd
            if noisy.size and src_cd[:, noisy].any():
                return None  # a dropped noisy driver: Qd_cc is not the filter's
            phi_cd = self._cut_columns(src_cd)
            has_cd = bool(phi_cd.any())
        else:
            phi_cd = np.zeros((self.nc, len(self.kept_d)))
        out = Transition(self.nc, tr.phi_cc, phi_cd, lam, tr.qd_cc, qd_cd, qd_dd, has_qcd=has_qcd, has_cd=has_cd)
        if len(self._cache) > 4:
            self._cache.clear()
        self._cache[key] = (tr, out)
        return out

    def _from_batch(self, tr: Transition, batch, i: int, h: float) -> Transition | None:
        """Step ``i`` of ``batch`` (its :class:`~navsofe.estimation.batch_discretize.TransitionBatch`),
        the same arrays as :meth:`__call__` step by step, gathered for every step of the batch
        on its first call (the extra states' lam and Qd filled per step, from its h)."""
        last = self._batch
        if last is None or last[0] is not batch:
            last = self._batch = (batch, _CutBatch(self, batch))
        cut = last[1]
        if cut.bad[i]:
            return None  # a dropped noisy driver: Qd_cc is not the filter's
        if self.extra_pos.size:
            lx, qx = self._extra_blocks(h)
            cut.lam[i, self.extra_pos] = lx
            cut.qd_dd[i, self.extra_pos] = qx
        out = Transition(self.nc, tr.phi_cc, cut.phi_cd[i], cut.lam[i], tr.qd_cc, cut.qd_cd[i], cut.qd_dd[i],
                         has_qcd=bool(cut.has_qcd[i]), has_cd=bool(cut.has_cd[i]))
        out._row = (cut, i)  # stack_transitions slices the cut arrays
        if len(self._cache) > 4:
            self._cache.clear()
        self._cache[id(tr)] = (tr, out)
        return out


class _CutBatch:
    """The filter's arrays of every step of one truth TransitionBatch (:class:`RestrictedTransitions`):
    phi_cc and qd_cc the truth's, phi_cd, lam, qd_cd, qd_dd on the filter's diagonal states."""

    def __init__(self, rt: RestrictedTransitions, batch) -> None:
        K = len(batch.lam)
        nkd = len(rt.kept_d)
        kd, td, dd = rt.kept_pos, rt.truth_d, rt.dropped_d
        self.phi_cc, self.qd_cc = batch.phi_cc, batch.qd_cc
        src_cd = batch.phi_cd.reshape(K, rt.nc, -1)
        truth_has_cd = np.any(src_cd.reshape(K, -1) != 0, axis=1)
        noisy = batch.qd_dd[:, dd] > 0  # (K, dropped): dropped states with noise of their own
        self.bad = truth_has_cd & np.any((src_cd[:, :, dd] != 0) & noisy[:, None, :], axis=(1, 2))
        self.phi_cd = np.zeros((K, rt.nc, nkd))
        self.phi_cd[:, :, kd] = src_cd[:, :, td]
        self.has_cd = truth_has_cd & np.any(self.phi_cd.reshape(K, -1) != 0, axis=1)
        self.qd_cd = np.zeros((K, rt.nc, nkd))
        self.qd_cd[:, :, kd] = batch.qd_cd.reshape(K, rt.nc, -1)[:, :, td]
        self.has_qcd = np.any(self.qd_cd.reshape(K, -1) != 0, axis=1)
        self.lam = np.empty((K, nkd))
        self.qd_dd = np.empty((K, nkd))
        self.lam[:, kd] = batch.lam[:, td]
        self.qd_dd[:, kd] = batch.qd_dd[:, td]
