"""Generic building blocks that implement the engine's protocol (:mod:`navsofe.estimation.system`).

* :class:`LinearTimeInvariant`: constant F, Qc and P0 given as arrays;
* :class:`CompositeDynamics`: several dynamics models stacked block-diagonally, with couplings;
* :class:`LinearMeasurement`: z = H x + v with constant or time-dependent H and constant R.

They are models, not protocol: the engine never names them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from navsofe.estimation.system import Dynamics, MatrixEntries, Measurement, Schedule, StateSpace


class LinearTimeInvariant(Dynamics):
    """Dynamics with constant F, Qc and P0 given as arrays."""

    time_invariant = True

    def __init__(self, states: StateSpace, F: np.ndarray, Qc: np.ndarray, P0: np.ndarray) -> None:
        n = len(states)
        self.states = states
        self.F = _check_square(F, n, "F")
        self.Qc = _check_square(Qc, n, "Qc")
        self.P0 = _check_square(P0, n, "P0")

    def matrices(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.F, self.Qc

    def initial_covariance(self) -> np.ndarray:
        return self.P0


class CompositeDynamics(Dynamics):
    """Several dynamics models stacked into one block-diagonal system.

    ``couplings`` adds off-diagonal F blocks: a mapping ``(row_model, col_model) ->
    callable(t) -> array`` for models that drive each other.
    """

    def __init__(
        self,
        parts: Sequence[Dynamics],
        couplings: Mapping[tuple[int, int], Callable[[float], np.ndarray]] | None = None,
    ) -> None:
        self.parts = list(parts)
        self.states = StateSpace.concat([p.states for p in self.parts])
        sizes = [len(p.states) for p in self.parts]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.couplings = dict(couplings or {})
        self.time_invariant = all(p.time_invariant for p in self.parts) and not self.couplings
        #: the parts' entries_at concatenated, pure when every part's is (no couplings: those
        #: come from matrices(), whose Qc cache is state)
        self.pure_entries = all(p.pure_entries for p in self.parts) and not self.couplings

    def _slice(self, k: int) -> slice:
        return slice(self.offsets[k], self.offsets[k + 1])

    def matrices(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.states)
        F = np.zeros((n, n))
        parts = [p.matrices(t) for p in self.parts]
        for k, (f, _q) in enumerate(parts):
            F[self._slice(k), self._slice(k)] = f
        for (i, j), fn in self.couplings.items():
            F[self._slice(i), self._slice(j)] = fn(t)
        # Qc: the same object while every part returns the same Qc objects (they rarely change)
        q_ids = tuple(id(q) for _f, q in parts)
        cached = getattr(self, "_qc_cache", None)
        if cached is not None and cached[0] == q_ids and all(a is q for a, (_f, q) in zip(cached[2], parts, strict=True)):
            return F, cached[1]
        Qc = np.zeros((n, n))
        for k, (_f, q) in enumerate(parts):
            Qc[self._slice(k), self._slice(k)] = q
        Qc.setflags(write=False)
        self._qc_cache = (q_ids, Qc, [q for _f, q in parts])
        return F, Qc

    def entries_at(self, times: np.ndarray) -> MatrixEntries:
        """F and Qc at many times from the parts' own :meth:`entries_at` (block-diagonal;
        with couplings, the default: :meth:`matrices` at each time)."""
        if self.couplings:
            return super().entries_at(times)
        times = np.asarray(times, dtype=float)
        parts = [p.entries_at(times) for p in self.parts]
        off = self.offsets

        def cat(name: str, k: int | None = None) -> np.ndarray:
            return np.concatenate([getattr(e, name) + (off[i] if k is None else 0)
                                   for i, e in enumerate(parts)], axis=0 if k is None else 1)

        return MatrixEntries(times, cat("f_rows"), cat("f_cols"), cat("f_values", 1),
                             cat("q_rows"), cat("q_cols"), cat("q_values", 1))

    def initial_covariance(self) -> np.ndarray:
        n = len(self.states)
        P0 = np.zeros((n, n))
        for k, p in enumerate(self.parts):
            P0[self._slice(k), self._slice(k)] = p.initial_covariance()
        return P0

    def initial_mean(self) -> np.ndarray:
        return np.concatenate([p.initial_mean() for p in self.parts])

    def reset(self, t: float) -> list[tuple[list[int], np.ndarray]]:
        out = []
        for k, p in enumerate(self.parts):
            for idx, cov in p.reset(t):
                out.append(([int(self.offsets[k]) + i for i in idx], cov))
        return out

    def reset_times(self) -> list[float]:
        return sorted({tt for p in self.parts for tt in p.reset_times()})

    def coupled_states(self) -> list[int]:
        """The parts' declared coupled states (``coupled_states()``), in composite indices."""
        out: list[int] = []
        for k, p in enumerate(self.parts):
            f = getattr(p, "coupled_states", None)
            if f is not None:
                out.extend(int(self.offsets[k]) + int(i) for i in (f() if callable(f) else f))
        return out

    def trajectory_sensitivity(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The parts' dF/de_k (:meth:`Dynamics.trajectory_sensitivity`) in composite indices;
        None when no part depends on the trajectory (couplings are taken as independent of it)."""
        n = len(self.states)
        sens_parts = [p.trajectory_sensitivity(t) for p in self.parts]
        ids = tuple(None if s is None else id(s[1]) for s in sens_parts)
        hit = getattr(self, "_sens_cache", None)
        if hit is not None and hit[0] == ids and all(
                a is None or a is s[1] for a, s in zip(hit[2], sens_parts, strict=True)):
            return hit[1]
        ks, Gs = [], []
        for k, sens in enumerate(sens_parts):
            if sens is None:
                continue
            idx, G = sens
            sl = self._slice(k)
            full = np.zeros((len(idx), n, n))
            full[:, sl, sl] = G
            ks.append(np.asarray(idx, dtype=int) + int(self.offsets[k]))
            Gs.append(full)
        out = (np.concatenate(ks), np.concatenate(Gs)) if ks else None
        if out is not None:
            out[1].setflags(write=False)
        self._sens_cache = (ids, out, [None if s is None else s[1] for s in sens_parts])
        return out

    @property
    def unmasked_sensitivity(self) -> tuple[int, ...]:
        """The parts' directions used whole by the EKF relinearisation, composite indices."""
        return tuple(int(self.offsets[k]) + int(i) for k, p in enumerate(self.parts)
                     for i in getattr(p, "unmasked_sensitivity", ()))

    def matrices_along(self, t: float, errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """F (B, n, n) with each part's block evaluated on the filter trajectories; Qc as
        :meth:`matrices` (the parts' Qc do not depend on the trajectory error)."""
        errors = np.atleast_2d(errors)
        F, Qc = self.matrices(t)
        F = np.broadcast_to(F, (errors.shape[0],) + F.shape).copy()
        for k, p in enumerate(self.parts):
            if p.trajectory_sensitivity(t) is not None:
                sl = self._slice(k)
                F[:, sl, sl] = p.matrices_along(t, errors[:, sl])[0]
        return F, Qc

    def error_sources(self) -> tuple[list[str], list[str]]:
        """The parts' error-budget groups, concatenated."""
        initial: list[str] = []
        process: list[str] = []
        for p in self.parts:
            a, b = p.error_sources()
            initial += a
            process += b
        return initial, process

    def derived_outputs(self, t: float) -> list[tuple[str, str, np.ndarray]]:
        n = len(self.states)
        out = []
        for k, p in enumerate(self.parts):
            for name, unit, row in p.derived_outputs(t):
                full = np.zeros(n)
                full[self._slice(k)] = row
                out.append((name, unit, full))
        return out


class LinearMeasurement(Measurement):
    """z = H x + v with constant (or time-dependent, via ``H_of_t``) H and R."""

    def __init__(
        self,
        name: str,
        H: np.ndarray | Callable[[float], np.ndarray],
        R: np.ndarray | float,
        schedule: Schedule,
        components: Sequence[str] | None = None,
        threshold: float | None = None,
        unit: str = "",
    ) -> None:
        self.name = name
        self._H = H
        R = np.atleast_2d(np.asarray(R, dtype=float))
        self._R = R
        self.schedule = schedule
        self.threshold = threshold
        self.unit = unit
        m = R.shape[0]
        self._components = list(components) if components is not None else (
            [name] if m == 1 else [f"{name}[{i}]" for i in range(m)]
        )

    @classmethod
    def of_states(
        cls,
        name: str,
        states: StateSpace,
        rows: Sequence[Mapping[str, float]] | Mapping[str, float],
        R: np.ndarray | float,
        schedule: Schedule,
        **kw,
    ) -> LinearMeasurement:
        """Build H from rows given as {state name: coefficient}."""
        if isinstance(rows, Mapping):
            rows = [rows]
        H = np.zeros((len(rows), len(states)))
        for i, row in enumerate(rows):
            for sname, coef in row.items():
                H[i, states.index(sname)] = coef
        return cls(name, H, R, schedule, **kw)

    @property
    def linear(self) -> bool:
        return True

    @property
    def constant(self) -> bool:
        """H given as an array (not a function of time) and R constant."""
        return not callable(self._H)

    def components(self, t: float) -> list[str]:
        return self._components

    def H_at(self, t: float) -> np.ndarray:
        return np.atleast_2d(self._H(t) if callable(self._H) else self._H)

    def h(self, x: np.ndarray, t: float) -> np.ndarray:
        return np.asarray(x) @ self.H_at(t).T

    def jacobian(self, x: np.ndarray | None, t: float) -> np.ndarray:
        H = self.H_at(t)
        if x is not None and np.ndim(x) == 2:
            return np.broadcast_to(H, (np.shape(x)[0],) + H.shape)
        return H

    def noise(self, t: float) -> np.ndarray:
        return self._R


def _check_square(a: np.ndarray, n: int, what: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape != (n, n):
        raise ValueError(f"{what} must be {n}x{n}, got {a.shape}")
    return a
