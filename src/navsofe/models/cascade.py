"""The GPS receiver's navigation filter and the INS filter it feeds: the cascade of seed
§1.2-1.3 (Figs 1.1-1.3), as the two filters of :mod:`navsofe.estimation.chain`
(docs/architectures.md).

Receiver filter (Fig 1.3, no INS aiding), 8 states ``rcv.*`` in GPS ECEF: position p [m],
velocity v [m/s], clock bias b [m] and drift d [m/s]; dp/dt = v, dv/dt = w_a (white
acceleration, spectral density q_a per axis), db/dt = d + w_b, dd/dt = w_d. Its states are
deviations from the true (nominal) trajectory s(t) = (r(t), v(t), 0, 0), which its
constant-velocity model does not follow: over a step the vehicle's true motion leaves the
deterministic error d1 = s(t+h) - Phi s(t) (:meth:`ReceiverNavDynamics.nominal_state`; zero
for a vehicle at rest). It processes the pseudorange and delta-range of the 22-state GPS truth
(models/gps): the true measurement is the GPS-error part of the integrated row (the INS columns
are zero: the receiver's position error is its own), its own row is
[a_p, a_v, H_b, H_d] with (a_p, a_v) the row's dependence on the ECEF position and velocity
(H_ins = [a_p a_v] [J_r; J_v], J the Jacobian of the INS-indicated position and velocity).

INS filter (Fig 1.1): LN-93 states chosen from the truth (a :class:`ReducedFilter`, retuned by
added Q), optionally six first-order Markov states ``mk.*`` for the receiver's output errors
(position and velocity, ECEF axes). Its measurements: the INS-indicated position (velocity)
minus the receiver's estimate, in east-north-up axes at the nominal position:

    z = C_en (r_ins - r_rcv) = C_en J_r x_ins - C_en p_hat          (Cx = C_en J_r, Cr = -C_en)

modelled as C_en J_r x_ins (- C_en mk_p with Markov states) plus white noise of R: fixed
sigmas, or the receiver's own claimed covariance C_en P_pp C_en^T times a factor (the naive and
the inflated designs).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from navsofe import frames
from navsofe.estimation.chain import LinkedMeasurement
from navsofe.estimation.system import (
    Dynamics,
    MatrixEntries,
    Measurement,
    Schedule,
    State,
    StateSpace,
)
from navsofe.models.generic import ReducedFilter
from navsofe.models.gps import INS_LOCAL, NominalTrajectory
from navsofe.models.gps.geometry import ins_indicated_nominal, ins_indicated_nominal_many

__all__ = [
    "AugmentedMarkov",
    "ReceiverMeasurement",
    "ReceiverNavDynamics",
    "ReceiverTruthMeasurement",
    "ReceiverOutput",
    "ins_filter",
    "ins_local_indices",
    "receiver_output_measurement",
    "truth_measurement_link",
]

RECEIVER_STATES = ("pos_x", "pos_y", "pos_z", "vel_x", "vel_y", "vel_z", "clock_bias", "clock_drift")


class ReceiverNavDynamics(Dynamics):
    """The receiver's 8-state position/velocity/clock filter model (ECEF, SI).

    Parameters
    ----------
    nominal : NominalTrajectory
        The true trajectory (the states are deviations from it).
    accel_psd : float
        q_a, white-acceleration spectral density per axis [m^2/s^3].
    clock_q : tuple of float
        (q_b [m^2/s], q_d [m^2/s^3]).
    p0 : sequence of float
        Initial variances (8,) in the states' units squared.
    prefix : str
        State prefix.
    """

    time_invariant = True

    def __init__(self, nominal: NominalTrajectory, accel_psd: float, clock_q: tuple[float, float],
                 p0: Sequence[float], prefix: str = "rcv") -> None:
        units = ("m", "m", "m", "m/s", "m/s", "m/s", "m", "m/s")
        self.states = StateSpace([State(n, u, "receiver") for n, u in zip(RECEIVER_STATES, units, strict=True)],
                                 prefix)
        self.nominal = nominal
        F = np.zeros((8, 8))
        F[0:3, 3:6] = np.eye(3)
        F[6, 7] = 1.0
        Q = np.zeros((8, 8))
        Q[3:6, 3:6] = accel_psd * np.eye(3)
        Q[6, 6], Q[7, 7] = clock_q
        self._F, self._Q = F, Q
        self._P0 = np.diag(np.asarray(p0, float))

    def matrices(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self._F, self._Q

    def initial_covariance(self) -> np.ndarray:
        return self._P0

    def coupled_states(self):
        return [0, 1, 2, 6]

    def nominal_state(self, t: float) -> np.ndarray:
        """s(t) = (r, v, 0, 0): the true ECEF position and velocity the deviations refer to [m, m/s]."""
        r, v = self.nominal.ecef(float(t))
        return np.concatenate([r, v, [0.0, 0.0]])

    def nominal_states(self, times) -> np.ndarray:
        """:meth:`nominal_state` at many times (k, 8), the same values."""
        r, v = self.nominal.ecef_many(times)
        return np.hstack([r, v, np.zeros((len(r), 2))])

    def derived_outputs(self, t: float):
        """East/north/up position [m] and velocity [m/s] errors and the clock bias error [m]."""
        row = self.nominal.at(float(t))
        C = frames.dcm_nav_from_gps(row[0], row[1])
        out = []
        for k, ax in enumerate(("east", "north", "up")):
            r = np.zeros(8)
            r[0:3] = C[k]
            out.append((f"{ax}_error", "m", r))
        for k, ax in enumerate(("east", "north", "up")):
            r = np.zeros(8)
            r[3:6] = C[k]
            out.append((f"vel_{ax}_error", "m/s", r))
        r = np.zeros(8)
        r[6] = 1.0
        out.append(("clock_bias_error", "m", r))
        return out


def _rows_pv(H: np.ndarray, ins_idx: np.ndarray, nominal_row: np.ndarray) -> np.ndarray:
    """(m, 6): the dependence of truth rows H on the ECEF position and velocity, from their
    INS columns: H_ins = [a_p a_v] [J_r; J_v] solved by least squares (exact: the integrated
    measurements see the INS states only through the indicated position and velocity)."""
    key = np.asarray(nominal_row, float).tobytes()
    pinv = _PINV.get(key)
    if pinv is None:
        _r, _v, J_r, J_v = ins_indicated_nominal(nominal_row)
        pinv = np.linalg.pinv(np.vstack([J_r, J_v]))  # (7, 6): J (6, 7) has full row rank
        if len(_PINV) > 4096:
            _PINV.clear()
        _PINV[key] = pinv
    return np.atleast_2d(H)[:, ins_idx] @ pinv


_PINV: dict[bytes, np.ndarray] = {}
#: id(parent) -> (parent, t, its nominal rows at t): the receiver's true and modelled rows of a
#: measurement come from the same integrated rows at the same time
_LAST_ROWS: dict[int, tuple] = {}


def _parent_rows(parent: Measurement, t: float) -> np.ndarray:
    """``parent.jacobian(None, t)`` (read-only), computed once for the two receiver rows at t."""
    hit = _LAST_ROWS.get(id(parent))
    if hit is not None and hit[0] is parent and hit[1] == t:
        return hit[2]
    H = np.array(parent.jacobian(None, t), dtype=float)
    H.flags.writeable = False
    if len(_LAST_ROWS) > 64:
        _LAST_ROWS.clear()
    _LAST_ROWS[id(parent)] = (parent, t, H)
    return H


def _indicated_pinv(nominal: NominalTrajectory, times) -> np.ndarray:
    """pinv([J_r; J_v]) (K, 7, 6) of the INS-indicated Jacobians at ``times``, batched; the last
    call is kept on the trajectory (the pseudorange's and the delta-range's receiver rows share it)."""
    key = np.asarray(times, dtype=float).tobytes()
    last = nominal.__dict__.get("_indicated_pinv")
    if last is not None and last[0] == key:
        return last[1]
    rows, first = np.unique(nominal.at_many(times), axis=0, return_inverse=True)  # a vehicle at rest: one row
    _r, _v, J_r, J_v = ins_indicated_nominal_many(rows)
    pinv = np.linalg.pinv(np.concatenate([J_r, J_v], axis=1))[first.reshape(-1)]  # each matrix's own SVD
    nominal._indicated_pinv = (key, pinv)
    return pinv


def _parent_components_at(parent: Measurement, times) -> list[list[str]]:
    """The parent's components at many times (its ``components_at`` where it has it)."""
    many = getattr(parent, "components_at", None)
    return many(times) if many is not None else [parent.components(t) for t in times]


def _padded_parent_rows(parent: Measurement, times):
    """The parent's nominal rows of every channel at ``times`` (``padded_jacobians``), or None
    where it has no such batch."""
    f = getattr(parent, "padded_jacobians", None)
    return None if f is None else f(times)


def _parent_compact(parent: Measurement, times):
    """The parent's rows of every channel at ``times`` on the columns they touch, (cols, values
    (K, n_channels, q), active (K, n_channels)): its ``compact_rows``, or its padded rows on
    every column; None where it has neither."""
    f = getattr(parent, "compact_rows", None)
    if f is not None:
        return f(times)
    padded = _padded_parent_rows(parent, times)
    if padded is None:
        return None
    H, active = padded
    mask = np.zeros(H.shape[:2], dtype=bool)
    for k, ch in enumerate(active):
        mask[k, ch] = True
    return np.arange(H.shape[-1]), H, mask


def _columns(cols: np.ndarray, V: np.ndarray, wanted) -> np.ndarray:
    """Columns ``wanted`` of rows given on the columns ``cols`` (sorted) only, (..., len(wanted)):
    zero where a wanted column is not among them."""
    wanted = np.asarray(wanted, dtype=int).reshape(-1)
    pos = np.minimum(np.searchsorted(cols, wanted), max(len(cols) - 1, 0))
    out = V[..., pos]
    absent = cols[pos] != wanted if len(cols) else np.ones(len(wanted), dtype=bool)
    if np.any(absent):
        out[..., absent] = 0.0
    return out


class ReceiverTruthMeasurement(Measurement):
    """The true pseudorange/delta-range residual of a receiver without INS: the integrated
    measurement's truth row with its INS columns zeroed (the receiver's own position error is
    the first filter's, not a truth state)."""

    def __init__(self, parent: Measurement, ins_idx: np.ndarray) -> None:
        self.parent = parent
        self.name = parent.name
        self.schedule = parent.schedule
        self.unit = parent.unit
        self.threshold = None
        self.ins_idx = np.asarray(ins_idx, int)

    def components(self, t: float) -> list[str]:
        return self.parent.components(t)

    def components_at(self, times) -> list[list[str]]:
        """:meth:`components` at many times (the parent's ``components_at`` where it has it)."""
        return _parent_components_at(self.parent, times)

    def jacobian(self, x, t):
        H = np.array(_parent_rows(self.parent, t))
        H[..., self.ins_idx] = 0.0
        return H

    def jacobians_at(self, times) -> list[np.ndarray]:
        """:meth:`jacobian` at many times (the parent's rows of all of them at once where it
        has them: :meth:`~navsofe.models.gps.measurements.ChannelMeasurement.jacobians_at`)."""
        padded = _padded_parent_rows(self.parent, times)
        if padded is None:
            return [self.jacobian(None, t) for t in times]
        H, active = padded
        H = H.copy()
        H[..., self.ins_idx] = 0.0
        return [H[k, ch] for k, ch in enumerate(active)]

    def diagonal_noise_at(self, times) -> list[np.ndarray] | None:
        """The parent's noise diagonals at many times (None where it has none)."""
        f = getattr(self.parent, "diagonal_noise_at", None)
        return None if f is None else f(times)

    def stacked_jacobians(self, times) -> tuple[np.ndarray, np.ndarray] | None:
        """The rows of :meth:`jacobians_at` stacked (rows (R, n), rows per time), or None."""
        if getattr(self.parent, "stacked_columns", None) is None:  # a parent with dense rows only
            f = getattr(self.parent, "stacked_jacobians", None)
            got = None if f is None else f(times)
            if got is None:
                return None
            H = got[0].copy()
            H[:, self.ins_idx] = 0.0
            return H, got[1]
        got = self.stacked_columns(times)
        if got is None:
            return None
        cols, V, counts = got
        H = np.zeros((len(V), self.parent.n))  # a channel measurement's state count
        H[:, cols] = V
        return H, counts

    def stacked_columns(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The rows of :meth:`stacked_jacobians` on the columns they touch: (cols (q,), values
        (R, q), rows per time), the parent's without its INS columns; or None.

        Parameters
        ----------
        times : sequence of float
            Times [s].

        Returns
        -------
        tuple of numpy.ndarray or None
            The columns, the stacked rows on them, the rows per time.
        """
        f = getattr(self.parent, "stacked_columns", None)
        got = None if f is None else f(times)
        if got is None:
            g = getattr(self.parent, "stacked_jacobians", None)
            dense = None if g is None else g(times)
            if dense is None:
                return None
            got = (np.arange(dense[0].shape[1]), dense[0], dense[1])
        cols, V, counts = got
        keep = ~np.isin(cols, self.ins_idx)
        return cols[keep], V[:, keep], counts

    def stacked_noise(self, times) -> np.ndarray | None:
        """The parent's stacked noise diagonals (None where it has none)."""
        f = getattr(self.parent, "stacked_noise", None)
        return None if f is None else f(times)

    def h(self, x, t):
        return np.asarray(x) @ self.jacobian(None, t).T

    def noise(self, t: float) -> np.ndarray:
        return self.parent.noise(t)


class ReceiverMeasurement(Measurement):
    """The receiver filter's model of a pseudorange/delta-range: rows [a_p, a_v, H_b, H_d]."""

    def __init__(self, parent: Measurement, nominal: NominalTrajectory, ins_idx, i_bias: int, i_drift: int,
                 R: float | None = None) -> None:
        self.parent = parent
        self.name = parent.name
        self.schedule = parent.schedule
        self.unit = parent.unit
        self.threshold = None
        self.nominal = nominal
        self.ins_idx = np.asarray(ins_idx, int)
        self.i_bias, self.i_drift = int(i_bias), int(i_drift)
        self._R = R

    def components(self, t: float) -> list[str]:
        return self.parent.components(t)

    def components_at(self, times) -> list[list[str]]:
        """:meth:`components` at many times (the parent's ``components_at`` where it has it)."""
        return _parent_components_at(self.parent, times)

    def jacobian(self, x, t):
        H = np.atleast_2d(_parent_rows(self.parent, t))
        out = np.zeros((H.shape[0], 8))
        out[:, 0:6] = _rows_pv(H, self.ins_idx, self.nominal.at(float(t)))
        out[:, 6] = H[:, self.i_bias]
        out[:, 7] = H[:, self.i_drift]
        return out

    def jacobians_at(self, times) -> list[np.ndarray]:
        """:meth:`jacobian` at many times: the parent's rows at once and the pseudo-inverses of
        the INS Jacobians [J_r; J_v] (K, 6, 7) in one batched call (the same values to round-off)."""
        padded = _padded_parent_rows(self.parent, times)
        if padded is None:
            return [self.jacobian(None, t) for t in times]
        H, active = padded
        return [r[ch] for r, ch in zip(self._padded_rows(H, times), active, strict=True)]

    def _padded_rows(self, H: np.ndarray, times, cols: np.ndarray | None = None) -> np.ndarray:
        """(K, n_channels, 8) from the parent's padded rows H (on its columns ``cols``; None:
        all): [a_p, a_v] by the batched pseudo-inverses of the INS Jacobians, H_b, H_d."""
        cols = np.arange(H.shape[-1]) if cols is None else cols
        pinv = _indicated_pinv(self.nominal, times)
        out = np.zeros(H.shape[:2] + (8,))
        out[..., 0:6] = _columns(cols, H, self.ins_idx) @ pinv
        out[..., 6:8] = _columns(cols, H, [self.i_bias, self.i_drift])
        return out

    def stacked_jacobians(self, times) -> tuple[np.ndarray, np.ndarray] | None:
        """The rows of :meth:`jacobians_at` stacked (rows (R, 8), rows per time), or None."""
        got = self.stacked_columns(times)
        return None if got is None else (got[1], got[2])

    def stacked_columns(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """:meth:`stacked_jacobians` as (cols (8,), rows (R, 8), rows per time), or None.

        Parameters
        ----------
        times : sequence of float
            Times [s].

        Returns
        -------
        tuple of numpy.ndarray or None
            Every column, the stacked rows, the rows per time.
        """
        got = _parent_compact(self.parent, times)
        if got is None:
            return None
        cols, V, mask = got
        return np.arange(8), self._padded_rows(V, times, cols)[mask], mask.sum(axis=1).astype(np.int64)

    def stacked_noise(self, times) -> np.ndarray | None:
        """The stacked noise diagonals (None where the parent has none)."""
        f = getattr(self.parent, "stacked_noise", None)
        if f is None:
            return None
        d = f(times)
        return np.full(len(d), self._R) if self._R is not None else d

    def diagonal_noise_at(self, times) -> list[np.ndarray] | None:
        """:meth:`noise`'s diagonals at many times (None where the parent has none)."""
        f = getattr(self.parent, "diagonal_noise_at", None)
        if f is None:
            return None
        return [np.full(len(d), self._R) for d in f(times)] if self._R is not None else f(times)

    def h(self, x, t):
        return np.asarray(x) @ self.jacobian(None, t).T

    def noise(self, t: float) -> np.ndarray:
        R = np.atleast_2d(self.parent.noise(t))
        if self._R is None:
            return R
        return self._R * np.eye(R.shape[0])


class AugmentedMarkov(Dynamics):
    """``base`` with first-order Markov states appended: dm/dt = -m/tau + w,
    E[w w] = 2 sigma^2/tau, P0 = sigma^2 (seed eq 2.22 for a Markov state).

    Parameters
    ----------
    base : Dynamics
        The model extended.
    extra : sequence of (name, unit, tau [s], sigma)
        The appended states.
    prefix : str
        Prefix of their names.
    """

    def __init__(self, base: Dynamics, extra: Sequence[tuple[str, str, float, float]], prefix: str = "mk") -> None:
        self.base = base
        self.nb = len(base.states)
        st = [State(n, u, "receiver_error") for n, u, _t, _s in extra]
        self.states = StateSpace.concat([base.states, StateSpace(st, prefix)])
        self.lam = np.array([-1.0 / tau for _n, _u, tau, _s in extra])
        self.var = np.array([s * s for _n, _u, _t, s in extra])
        self.time_invariant = base.time_invariant
        self.pure_entries = bool(getattr(base, "pure_entries", False))  # entries_at reads fixed arrays only

    def _pad(self, F, Q):
        n = self.nb + len(self.lam)
        Fo = np.zeros((n, n))
        Qo = np.zeros((n, n))
        Fo[: self.nb, : self.nb] = F
        Qo[: self.nb, : self.nb] = Q
        i = np.arange(self.nb, n)
        Fo[i, i] = self.lam
        Qo[i, i] = -2.0 * self.lam * self.var
        return Fo, Qo

    def matrices(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self._pad(*self.base.matrices(t))

    def entries_at(self, times: np.ndarray) -> MatrixEntries:
        """:meth:`matrices` at many times: the base's entries and the Markov diagonals."""
        be = self.base.entries_at(times)
        k = len(be.times)
        i = np.arange(self.nb, self.nb + len(self.lam))
        return MatrixEntries(be.times, np.concatenate([be.f_rows, i]), np.concatenate([be.f_cols, i]),
                             np.hstack([be.f_values, np.broadcast_to(self.lam, (k, len(i)))]),
                             np.concatenate([be.q_rows, i]), np.concatenate([be.q_cols, i]),
                             np.hstack([be.q_values, np.broadcast_to(-2.0 * self.lam * self.var, (k, len(i)))]))

    def initial_covariance(self) -> np.ndarray:
        n = self.nb + len(self.lam)
        P = np.zeros((n, n))
        P[: self.nb, : self.nb] = self.base.initial_covariance()
        P[self.nb:, self.nb:] = np.diag(self.var)
        return P

    def coupled_states(self):
        f = getattr(self.base, "coupled_states", None)
        return [] if f is None else list(f() if callable(f) else f)

    def reset_times(self) -> list[float]:
        """The base's (the Markov states are never reset)."""
        return self.base.reset_times()

    def reset(self, t: float):
        """The base's resets (its state indices are the same here)."""
        return self.base.reset(t)

    def derived_outputs(self, t: float):
        k = len(self.lam)
        return [(n, u, np.concatenate([np.asarray(r), np.zeros(k)])) for n, u, r in self.base.derived_outputs(t)]


def ins_filter(truth: Dynamics, keep: Sequence[int], q_add: np.ndarray | None = None,
               markov: tuple[float, float, float] | None = None) -> tuple[Dynamics, int]:
    """The cascade's INS filter: the truth's states ``keep`` (LN-93 ``ins.*``), Q added, and with
    ``markov = (tau [s], sigma_p [m], sigma_v [m/s])`` six Markov states of the receiver's output
    errors (``mk.pos_x`` ... ``mk.vel_z``, ECEF axes).

    Parameters
    ----------
    truth : Dynamics
        The truth dynamics (LN-93 + GPS).
    keep : sequence of int
        Truth indices of the INS filter's states.
    q_add : ndarray, optional
        Spectral density added to each kept state.
    markov : tuple, optional
        The Markov states' (tau, sigma_p, sigma_v).

    Returns
    -------
    (Dynamics, int)
        The model and its number of Markov states.
    """
    base = ReducedFilter(truth, keep, q_add=q_add)
    if markov is None:
        return base, 0
    tau, sp, sv = markov
    extra = [(f"pos_{a}", "m", tau, sp) for a in "xyz"] + [(f"vel_{a}", "m/s", tau, sv) for a in "xyz"]
    return AugmentedMarkov(base, extra), 6


@dataclass
class ReceiverOutput:
    """How the INS filter sees the receiver's position or velocity output.

    Parameters
    ----------
    quantity : {"position", "velocity"}
        Which output.
    nominal : NominalTrajectory
        The true trajectory.
    ins_idx : ndarray
        Truth indices of the 7 LN-93 states of :data:`INS_LOCAL`.
    keep : ndarray
        Truth indices of the INS filter's LN-93 states.
    n_markov : int
        0 or 6 (the Markov states follow the kept ones).
    r_mode : {"receiver", "fixed"}
        R from the receiver's claimed covariance (times ``r_scale``) or fixed ``sigma``.
    r_scale : float
        Factor on the receiver's covariance.
    sigma : float
        Fixed sigma per axis [m or m/s].
    n_truth, n_first : int
        State counts of the truth and the receiver filter.
    schedule : Schedule, optional
        When the rows are asked (their geometry is then computed many epochs at a time; set by
        :func:`receiver_output_measurement`).
    """

    quantity: str
    nominal: NominalTrajectory
    ins_idx: np.ndarray
    keep: np.ndarray
    n_markov: int
    r_mode: str
    r_scale: float
    sigma: float
    n_truth: int
    n_first: int = 8
    schedule: Schedule | None = None

    #: epochs whose geometry is computed together on a cache miss (the schedule's next ones)
    PREFETCH = 512

    def _geometry(self, t: float):
        """(C_en (3, 3), J (3, 7)) at t: the schedule's next epochs computed together on a miss
        (:func:`~navsofe.models.gps.geometry.ins_indicated_nominal_many`; the same values)."""
        t = float(t)
        cache = self.__dict__.setdefault("_geo", {})
        hit = cache.get(t)
        if hit is None:
            times = [t]
            sch = self.schedule
            if sch is not None and sch.times is None and sch.period:
                ahead = sch.times_in(t, t + sch.period * (self.PREFETCH - 1))
                times += [float(x) for x in ahead if x > t + 1e-9]
            rows = self.nominal.at_many(times)
            C = frames.dcm_nav_from_gps(rows[:, 0], rows[:, 1])
            _r, _v, J_r, J_v = ins_indicated_nominal_many(rows)
            J = J_r if self.quantity == "position" else J_v
            if len(cache) > 4 * self.PREFETCH:
                cache.clear()
            for k, x in enumerate(times):
                cache[x] = (C[k], J[k])
            hit = cache[t]
        return hit

    def _rows(self, C: np.ndarray, J: np.ndarray) -> tuple:
        """(Cx, Cr, h) from the geometry C_en (..., 3, 3), J (..., 3, 7) (one time or stacked)."""
        CJ = C @ J
        lead = C.shape[:-2]
        off = 0 if self.quantity == "position" else 3
        Cx = np.zeros(lead + (3, self.n_truth))
        Cx[..., self.ins_idx] = CJ
        Cr = np.zeros(lead + (3, self.n_first))
        Cr[..., off:off + 3] = -C
        pairs = self.__dict__.get("_pairs")
        if pairs is None:  # (columns of C J, filter columns) of the INS states the filter keeps
            pos = {int(k): j for j, k in enumerate(self.keep)}
            kept = [(col, pos[int(k)]) for col, k in enumerate(self.ins_idx) if int(k) in pos]
            pairs = self._pairs = (np.array([a for a, _b in kept], int), np.array([b for _a, b in kept], int))
        nk = len(self.keep)
        h = np.zeros(lead + (3, nk + self.n_markov))
        h[..., pairs[1]] = CJ[..., pairs[0]]
        if self.n_markov:
            h[..., nk + off:nk + off + 3] = -C
        return Cx, Cr, h

    def truth_rows(self, t: float):
        """Cx = C_en J (on the truth's INS states), Cr = -C_en (on the receiver's p or v), R_t = 0."""
        Cx, Cr, _h = self._rows(*self._geometry(t))
        return Cx, Cr, np.zeros((3, 3))

    def filter_rows(self, t: float, p_first: np.ndarray):
        """The INS filter's rows (C_en J on its LN-93 states, -C_en on its Markov states) and R."""
        return self._rows(*self._geometry(t))[2], self.filter_noise(t, p_first)

    def filter_noise(self, t: float, p_first: np.ndarray) -> np.ndarray:
        """The INS filter's R (3, 3): ``r_scale`` C_en P_first C_en^T of the receiver's claimed
        position (velocity) covariance, or sigma^2 I."""
        if self.r_mode == "receiver":
            C, _J = self._geometry(t)
            off = 0 if self.quantity == "position" else 3
            blk = p_first[off:off + 3, off:off + 3]
            R = self.r_scale * (C @ blk @ C.T)
            return 0.5 * (R + R.T) + 1e-12 * np.eye(3)
        return self.sigma ** 2 * np.eye(3)

    def _many(self, times) -> tuple:
        """(C_en (K, 3, 3), J (K, 3, 7)) at many times (:meth:`_geometry`), the last ones kept
        (:meth:`rows_many` and :meth:`noise_form` ask for the same)."""
        times = [float(t) for t in times]
        last = self.__dict__.get("_last_many")
        if last is not None and last[0] == times:
            return last[1]
        geo = [self._geometry(t) for t in times]
        out = (np.array([g[0] for g in geo]).reshape(-1, 3, 3), np.array([g[1] for g in geo]).reshape(-1, 3, 7))
        self._last_many = (times, out)
        return out

    def noise_form(self, times) -> tuple:
        """:meth:`filter_noise` as a linear map of the receiver's covariance at many times:
        (s, G (K, 3, n_first), R0 (K, 3, 3)) with R = 0.5 (Q + Q^T) + R0, Q = s G P_first G^T
        (G = C_en on the receiver's position or velocity, s = ``r_scale``, R0 = 1e-12 I; or
        s = 0, R0 = sigma^2 I)."""
        K = len(times)
        G = np.zeros((K, 3, self.n_first))
        if self.r_mode == "receiver":
            off = 0 if self.quantity == "position" else 3
            G[:, :, off:off + 3] = self._many(times)[0]
            return self.r_scale, G, np.repeat(1e-12 * np.eye(3)[None], K, axis=0)
        return 0.0, G, np.repeat(self.sigma ** 2 * np.eye(3)[None], K, axis=0)

    def rows_many(self, times) -> tuple:
        """:meth:`truth_rows` and :meth:`filter_rows`' rows at many times, stacked: (Cx (K, 3, n_t),
        Cr (K, 3, n_first), R_t (K, 3, 3), h (K, 3, n_filter))."""
        Cx, Cr, h = self._rows(*self._many(times))
        return Cx, Cr, np.zeros((len(Cx), 3, 3)), h


def receiver_output_measurement(name: str, out: ReceiverOutput, schedule: Schedule) -> LinkedMeasurement:
    """The INS filter's measurement of the receiver's position or velocity output (east, north, up).

    Parameters
    ----------
    name : str
        Its name.
    out : ReceiverOutput
        The rows.
    schedule : Schedule
        Update times (the INS filter's interval).

    Returns
    -------
    LinkedMeasurement
        For :class:`~navsofe.estimation.chain.SecondFilter`.
    """
    unit = "m" if out.quantity == "position" else "m/s"
    if out.schedule is None:
        out.schedule = schedule
    return LinkedMeasurement(name, schedule, lambda t: ["east", "north", "up"], out.truth_rows, out.filter_rows, unit,
                             rows_many=out.rows_many, filter_noise=out.filter_noise, noise_form=out.noise_form)


def truth_measurement_link(m: Measurement, keep: Sequence[int], n_filter: int) -> LinkedMeasurement:
    """A truth measurement (baro, alignment velocity) processed by the INS filter directly: Cx = H,
    Cr = 0, the filter's rows H[:, keep] (zero on its Markov states), the same R.

    Parameters
    ----------
    m : Measurement
        The truth measurement.
    keep : sequence of int
        Truth indices of the filter's leading states.
    n_filter : int
        The filter's state count.

    Returns
    -------
    LinkedMeasurement
        For :class:`~navsofe.estimation.chain.SecondFilter`.
    """
    keep = np.asarray(keep, int)

    def truth_rows(t):
        H = np.atleast_2d(m.jacobian(None, t))
        return H, np.zeros((H.shape[0], 8)), np.atleast_2d(m.noise(t))

    def filter_rows(t, p_first):
        H = np.atleast_2d(m.jacobian(None, t))
        h = np.zeros((H.shape[0], n_filter))
        h[:, : len(keep)] = H[:, keep]
        return h, np.atleast_2d(m.noise(t))

    return LinkedMeasurement(m.name, m.schedule, m.components, truth_rows, filter_rows, getattr(m, "unit", ""),
                             constant=bool(getattr(m, "constant", False)))


def ins_local_indices(states: StateSpace, prefix: str = "ins") -> np.ndarray:
    """Truth indices of the 7 LN-93 states the integrated measurements use (:data:`INS_LOCAL`)."""
    return np.array([states.index(f"{prefix}.{s}") for s in INS_LOCAL])
