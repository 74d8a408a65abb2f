"""Pseudorange, delta-range and baro-altitude measurements of the integrated GPS/INS (seed §4.4.2).

Each is written in error-state form about the true (nominal) trajectory: the measurement is
the receiver's observable minus the same quantity predicted from the INS-indicated position
and velocity and the broadcast satellite position,

    z = (observed) − (predicted from INS + broadcast ephemeris) = h(x, t) + v,

with h nonlinear in the error state x where the physics is (the ranges and line-of-sight
vectors from the INS-indicated position to the broadcast satellite position) and
H = ∂h/∂x analytic. The Monte Carlo EKF evaluates H at each run's estimate, i.e. with the
line of sight from the estimated INS position (seed §4.4.1, eqs 4.7-4.18); see
docs/gps-ins.md §4 for the relation to the seed's filter trajectory.

Notation: r, v true receiver ECEF position/velocity; s, ṡ true satellite position/velocity
(transmit time, Sagnac-rotated); r_ins(x), v_ins(x) from
:func:`navsofe.models.gps.geometry.ins_indicated`; δs = C_l^g (sat_x, sat_y, sat_z) the
broadcast-minus-true satellite position; b, d the clock bias and drift; a_k, c_k the
channel's atmospheric and code-loop errors.

* pseudorange (eqs 4.19-4.26): h_k = |s_k − r| − |s_k + δs_k − r_ins| + b + a_k + c_k
  (+ the channel bias of §5.2.1). H: +u_kᵀ ∂r_ins/∂x for the INS states, −u_kᵀ C_l^g for the
  satellite states, +1 for b, a_k, c_k, with u_k the unit vector from r_ins to s_k + δs_k.
  (The seed's eq 4.26 has −LOS / +LOS: its INS and satellite errors are "true minus
  indicated", navsofe's LN-93 states "indicated minus true".)
* delta-range, ``model = "rate"`` (eqs 4.27-4.31, the seed's approximation DR ≈ T Ṙ):
  h_k = T [u⁰_k·(ṡ_k − v) − u_k·(ṡ_k − v_ins) + d], T the count interval.
* delta-range, ``model = "difference"``: the change of range over the count interval,
  h_k = [ρ_k(t) − ρ_k(t−T)] − [ρ^ins_k(t) − ρ^ins_k(t−T)] + T d with ρ^ins(t−T) from
  r_ins(t−T) = r(t−T) + δr − T δv (the INS error carried back with its own velocity error;
  the true geometry at t − T is exact) and b(t) − b(t−T) = T d (exact: no clock noise).
* baro (eqs 4.32-4.33): z = h_INS − h_baro = δh + v, linear.

Receiver error models beyond the seed (options of the ``gps`` model, docs/gps-ins.md §10-§13)
enter as: + Σ g_s(E_k) s_k for the elevation-mapped states s = iono, tropo, mp and + sa_k in
the pseudorange; + T (Σ_j f_j + sa_rate_k) in the delta-range (flicker-frequency clock states and
the SA rate; the white-FM phase noise over the count, c² h0 T/2, is added to its R).
The pseudorange's ``quantization`` (§4.4.3's single-precision residuals) is applied by the
Monte Carlo engine through :meth:`ChannelMeasurement.quantize`.
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np

from navsofe.estimation.system import Measurement, Schedule, StateSpace
from navsofe.frames import DCM_GPS_FROM_LITTON
from navsofe.gnss.geometry import elevation_azimuth
from navsofe.models.base import LinearMeasurement

from . import parameters as par
from .channel_geometry import ChannelGeometry
from .geometry import INS_LOCAL, ins_indicated, ins_indicated_nominal, ins_indicated_nominal_many
from .model import GPSErrorDynamics


class ChannelMeasurement(Measurement):
    """Common part of the per-channel GPS measurements (one scalar per tracking channel)."""

    unit = "m"

    def __init__(
        self,
        name: str,
        states: StateSpace,
        gps: GPSErrorDynamics,
        R: float,
        schedule: Schedule,
        threshold: float | None = None,
        ins_prefix: str = "ins",
        gps_prefix: str = "gps",
        quantization: str | float | None = None,
    ) -> None:
        if not (quantization is None or quantization == "float32"
                or (isinstance(quantization, float) and quantization > 0)):
            raise ValueError(f"quantization must be None, 'float32' or a positive step [m], got {quantization!r}")
        self.quantization = quantization
        self.name = name
        self.gps = gps
        self.schedule = schedule
        self.threshold = threshold
        self._R = float(R)
        self.n = len(states)
        self.ins_idx = np.array([states.index(f"{ins_prefix}.{s}") for s in INS_LOCAL])
        self.i_bias = states.index(f"{gps_prefix}.clock_bias")
        self.i_drift = states.index(f"{gps_prefix}.clock_drift")
        nc = gps.n_channels
        def per_channel(state: str) -> np.ndarray:
            return np.array([states.index(f"{gps_prefix}.ch{k}.{state}") for k in range(1, nc + 1)])

        self.i_atm = per_channel("atm") if "atm" in gps.per_channel_states else None
        #: elevation-mapped states (iono, tropo, mp): name -> index per channel
        self.i_mapped = {m: per_channel(m) for m in gps.mapped_states}
        sa = gps.selective_availability
        self.i_sa, self.i_sa_rate = (per_channel("sa"), per_channel("sa_rate")) if sa else (None, None)
        nfl = gps.n_global - 2
        self.i_flicker = np.array([states.index(f"{gps_prefix}.clock_flicker{j}") for j in range(1, nfl + 1)], dtype=int)
        self._g: dict[float, dict[str, np.ndarray]] = {}
        self._rho: dict[float, np.ndarray] = {}
        self.i_code = np.array([states.index(f"{gps_prefix}.ch{k}.code") for k in range(1, nc + 1)])
        self.i_sat = np.array([
            [states.index(f"{gps_prefix}.ch{k}.sat_{a}") for a in "xyz"] for k in range(1, nc + 1)
        ])
        self.i_svb = (
            np.array([states.index(f"{gps_prefix}.ch{k}.bias") for k in range(1, nc + 1)])
            if gps.bias_drift else None
        )
        #: the channel geometry at schedule epochs, as arrays over epochs, and t -> the
        #: geometry tuple: shared by the channel measurements of one GPS model (t only)
        self._table: ChannelGeometry = gps.__dict__.get("_channel_table") or gps.__dict__.setdefault(
            "_channel_table", ChannelGeometry(gps))
        self._geo: dict[float, tuple] = gps.__dict__.setdefault("_channel_geometry", {})
        self._h_nominal: dict[float, np.ndarray] = {}

    # -- geometry at one time, cached --
    #: epochs whose geometry tuple is kept (a run's epochs are visited by its time line, then by the rows)
    GEOMETRY_CACHE = 16384

    def geometry(self, t: float) -> tuple:
        """(active channels, nominal row, r, v, s (m, 3), ṡ (m, 3)) at t: from the model's
        :class:`~navsofe.models.gps.channel_geometry.ChannelGeometry` at a schedule epoch (the
        next epochs computed together on a miss), else computed alone."""
        t = float(t)
        hit = self._geo.get(t)
        if hit is not None:
            return hit
        k = self._table.find(t, self.schedule)
        if k is None:
            return self._geometry_one(t)
        hit = self._table.epoch(k)
        if len(self._geo) > self.GEOMETRY_CACHE:
            self._geo.clear()
        self._geo[t] = hit
        return hit

    def _geometry_one(self, t: float) -> tuple:
        sats = self.gps.channel_satellites(t)
        ch = np.nonzero(sats >= 0)[0]
        row = self.gps.nominal.at(t)
        r, v = self.gps.nominal.ecef(t)
        s, sd = self.gps.satellites(t, sats[ch], r)
        out = (ch, row, r, v, s, sd)
        if len(self._geo) > 4096:
            self._geo.clear()
        self._geo[t] = out
        return out

    def components(self, t: float) -> list[str]:
        return [f"ch{c + 1}" for c in self.geometry(t)[0]]

    def components_at(self, times) -> list[list[str]]:
        """:meth:`components` at many times (the time line), from the geometry tables.

        Parameters
        ----------
        times : sequence of float
            Times [s], visited in order.

        Returns
        -------
        list of list of str
            The active channels' names at each time.
        """
        times = [float(t) for t in times]
        idx = self._table.rows_of(times, self.schedule)
        if not len(idx):
            return []
        active = self._table.tables()[0][idx] >= 0
        codes = (active * (1 << np.arange(active.shape[1]))).sum(axis=1)
        names: dict[int, list[str]] = {}
        for c in np.unique(codes).tolist():
            names[c] = [f"ch{j + 1}" for j in range(active.shape[1]) if c >> j & 1]
        return [list(names[c]) if k >= 0 else self.components(t)
                for t, k, c in zip(times, idx.tolist(), codes.tolist(), strict=True)]

    def mapping_factors(self, t: float) -> dict[str, np.ndarray]:
        """g(E) of the elevation-mapped states (iono, tropo, mp) for the active channels at t."""
        t = float(t)
        hit = self._g.get(t)
        if hit is None:
            _ch, _row, r, _v, s, _sd = self.geometry(t)
            el, _ = elevation_azimuth(r, s)
            hit = {m: self.gps.mapping(m, el, t) for m in self.i_mapped}
            if len(self._g) > 4096:
                self._g.clear()
            self._g[t] = hit
        return hit

    def _mapped_terms(self, x: np.ndarray, t: float, ch: np.ndarray) -> np.ndarray | float:
        """Σ g_s(E) s_k over the mapped states (0 when there are none)."""
        if not self.i_mapped:
            return 0.0
        g = self.mapping_factors(t)
        return sum(g[m] * x[..., idx[ch]] for m, idx in self.i_mapped.items())

    def _mapped_columns(self, H: np.ndarray, t: float, ch: np.ndarray) -> None:
        if self.i_mapped:
            g = self.mapping_factors(t)
            rows = np.arange(len(ch))
            for m, idx in self.i_mapped.items():
                H[..., rows, idx[ch]] = g[m]

    # -- quantisation of the recorded measurement (seed §4.4.3) --
    @property
    def quantized(self) -> bool:
        """True when the stored measurement is quantised (``quantization`` set)."""
        return self.quantization is not None

    def true_ranges(self, t: float) -> np.ndarray:
        """|s − r| [m] of the active channels at t (the large part of the pseudorange)."""
        t = float(t)
        hit = self._rho.get(t)
        if hit is None:
            _ch, _row, r, _v, s, _sd = self.geometry(t)
            hit = np.linalg.norm(s - r, axis=-1)
            if len(self._rho) > 4096:
                self._rho.clear()
            self._rho[t] = hit
        return hit

    def quantize(self, values: np.ndarray, t: float, j: int) -> np.ndarray:
        """Component j's error-state value as stored by a computer that keeps the whole
        pseudorange ρ + value (ρ = |s − r|, the value containing the clock bias): in single
        precision in feet (``"float32"``, MSOFE's single-precision variables, §4.4.3) or rounded
        to a multiple of the step; returns the stored pseudorange minus ρ [m]."""
        rho = self.true_ranges(t)[j]
        full = rho + np.asarray(values, dtype=float)
        if self.quantization == "float32":
            return (full / par.FT).astype(np.float32).astype(float) * par.FT - rho
        q = float(self.quantization)
        return np.round(full / q) * q - rho

    def jacobian(self, x: np.ndarray | None, t: float) -> np.ndarray:
        """H = ∂h/∂x at x ((n,) or (B, n)); at the nominal (x None) cached per time."""
        if x is not None:
            return self._jacobian(x, t)
        t = float(t)
        H = self._h_nominal.get(t)
        if H is None:
            H = self._jacobian(None, t)
            H.setflags(write=False)
            if len(self._h_nominal) > 64:
                self._h_nominal.clear()
            self._h_nominal[t] = H
        return H

    def noise(self, t: float) -> np.ndarray:
        return self.noise_variance() * np.eye(len(self.geometry(t)[0]))

    def _sat_error(self, x: np.ndarray, ch: np.ndarray) -> np.ndarray:
        """δs in GPS ECEF (..., m, 3) from the Litton-frame satellite states."""
        dl = x[..., self.i_sat[ch]]  # (..., m, 3) Litton components
        return np.einsum("ij,...mj->...mi", DCM_GPS_FROM_LITTON, dl)

    def _prepare(self, x):
        if x is None:
            return None, np.zeros(self.n), ()
        x = np.asarray(x, dtype=float)
        return x, x, x.shape[:-1]

    # -- rows: the geometric columns (per subclass) and the fixed ones --
    @abstractmethod
    def _geometric_rows(self, s, sd, r_ins, v_ins, J_r, J_v, ds, t):
        """(H_ins, hs): the rows' INS columns and satellite-state columns from the geometry."""

    @abstractmethod
    def _fixed_columns(self, H: np.ndarray, ch: np.ndarray, t: float) -> None:
        """Fill, in place, the columns that do not depend on the geometry (clock, atmosphere, code loop)."""

    def _assemble(self, H_ins: np.ndarray, hs: np.ndarray, ch: np.ndarray, shape: tuple, t: float) -> np.ndarray:
        """H (shape + (m, n)) from the INS and satellite-state columns and the fixed ones."""
        m = len(ch)
        H = np.zeros(shape + (m, self.n))
        H[..., self.ins_idx] = H_ins
        rows = np.arange(m)
        for a in range(3):
            H[..., rows, self.i_sat[ch, a]] = hs[..., a]
        self._fixed_columns(H, ch, t)
        return H

    #: whether :meth:`jacobians_at` evaluates its times together
    batch_rows = True

    def jacobians_at(self, times) -> list[np.ndarray]:
        """``jacobian(None, t)`` at many times (a list of (m_t, n)), vectorised over time where
        :attr:`batch_rows` (every channel's row at every time, the idle ones dropped), else
        time by time; the same values to round-off.

        Parameters
        ----------
        times : sequence of float
            Times [s].

        Returns
        -------
        list of numpy.ndarray
            The nominal rows of the active channels at each time.
        """
        padded = self.padded_jacobians(times)
        if padded is None:
            return [self.jacobian(None, t) for t in times]
        H, active = padded
        return [H[k, ch] for k, ch in enumerate(active)]

    def noise_variance(self) -> float:
        """The variance of each channel's scalar [m^2]: ``noise(t)`` is it times the identity."""
        return self._R

    def stacked_jacobians(self, times) -> tuple[np.ndarray, np.ndarray] | None:
        """The rows of :meth:`jacobians_at` stacked, (H (R, n), rows per time (K,)), or None where
        :attr:`batch_rows` is False."""
        got = self.stacked_columns(times)
        if got is None:
            return None
        cols, V, counts = got
        H = np.zeros((len(V), self.n))
        H[:, cols] = V
        return H, counts

    def stacked_columns(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The rows of :meth:`stacked_jacobians` on the columns they may touch: (cols (q,),
        values (R, q), rows per time (K,)), the other columns zero; None where
        :attr:`batch_rows` is False.

        Parameters
        ----------
        times : sequence of float
            Times [s].

        Returns
        -------
        tuple of numpy.ndarray or None
            The columns, the stacked rows on them, the rows per time.
        """
        got = self.compact_rows(times)
        if got is None:
            return None
        cols, V, mask = got
        return cols, V[mask], mask.sum(axis=1).astype(np.int64)

    def stacked_noise(self, times) -> np.ndarray:
        """The diagonals of :meth:`diagonal_noise_at` stacked (R,) [m^2]."""
        got = self.compact_rows(times)
        if got is not None:
            return np.full(int(got[2].sum()), self.noise_variance())
        return np.concatenate(self.diagonal_noise_at(times)) if len(times) else np.zeros(0)

    def diagonal_noise_at(self, times) -> list[np.ndarray]:
        """The diagonal of ``noise(t)`` at many times (a list of (m_t,)) [m^2]."""
        got = self.compact_rows(times)
        counts = got[2].sum(axis=1).tolist() if got is not None else [len(self.geometry(t)[0]) for t in times]
        var = self.noise_variance()
        return [np.full(m, var) for m in counts]

    def padded_jacobians(self, times) -> tuple[np.ndarray, list[np.ndarray]] | None:
        """Nominal rows of every channel at every time, (H (K, n_channels, n), the active
        channels at each time), or None where :attr:`batch_rows` is False (from
        :meth:`compact_rows`)."""
        got = self.compact_rows(times)
        if got is None:
            return None
        cols, V, mask = got
        H = np.zeros(V.shape[:2] + (self.n,))
        H[..., cols] = V
        return H, [np.flatnonzero(m) for m in mask]

    def compact_rows(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Nominal rows of every channel at every time on the columns they may touch: (cols
        (q,), values (K, n_channels, q), active (K, n_channels) bool), or None where
        :attr:`batch_rows` is False. The geometric columns (INS, satellite states) from the
        geometry tables of all the times at once, the others constant (:meth:`_fixed_columns`
        at every channel). The last call is kept (the receiver's true and modelled rows share it).

        Parameters
        ----------
        times : sequence of float
            Times [s].

        Returns
        -------
        tuple of numpy.ndarray or None
            The columns, the rows on them, the active channels.
        """
        if not self.batch_rows:
            return None
        times = [float(t) for t in times]
        key = np.asarray(times).tobytes()
        last = self.__dict__.get("_last_compact")
        if last is not None and last[0] == key:
            return last[1]
        nch, K = self.gps.n_channels, len(times)
        idx = self._table.rows_of(times, self.schedule)
        if K and np.all(idx >= 0):  # every epoch in the tables: gathered at once
            sats, rows, _r, _v, s, sd = (x[idx] for x in self._table.tables())
            idle = sats < 0
            sd[idle] = 0.0
        else:
            s, sd = np.zeros((K, nch, 3)), np.zeros((K, nch, 3))
            rows = np.empty((K, 7))
            idle = np.ones((K, nch), dtype=bool)
            for k, t in enumerate(times):
                ch, row, _r, _v, sk, sdk = self.geometry(t)
                s[k, ch], sd[k, ch], rows[k], idle[k, ch] = sk, sdk, row, False
        r_ins, v_ins, J_r, J_v = ins_indicated_nominal_many(rows)
        s[idle] = (2.0 * r_ins[:, None, :] + 1.0).repeat(nch, axis=1)[idle]  # any finite direction (dropped)
        H_ins, hs = self._geometric_rows(s, sd, r_ins, v_ins, J_r, J_v, 0.0, None)
        fixed = np.zeros((nch, self.n))
        self._fixed_columns(fixed, np.arange(nch), None)  # constant where batch_rows (no mapped states)
        cols = np.union1d(np.union1d(self.ins_idx, self.i_sat), np.flatnonzero(np.any(fixed != 0, axis=0)))
        V = np.empty((K, nch, len(cols)))
        V[:] = fixed[:, cols]
        V[..., np.searchsorted(cols, self.ins_idx)] = H_ins
        chans = np.arange(nch)
        for a in range(3):
            V[:, chans, np.searchsorted(cols, self.i_sat[:, a])] = hs[..., a]
        out = (cols, V, ~idle)
        self._last_compact = (key, out)
        return out


class Pseudorange(ChannelMeasurement):
    """Pseudorange residual per channel (seed eqs 4.19-4.26), R = 1026 ft^2 by default."""

    def h(self, x: np.ndarray, t: float) -> np.ndarray:
        ch, row, r, _v, s, _sd = self.geometry(t)
        x = np.asarray(x, dtype=float)
        r_ins, _ = ins_indicated(row, x[..., self.ins_idx])
        d0 = s - r
        e = (r_ins - r)[..., None, :] - self._sat_error(x, ch)  # d0 − d, small
        if self.i_atm is not None:
            z = _norm_difference(d0, d0 - e, e) + x[..., self.i_bias, None] + x[..., self.i_atm[ch]] + x[..., self.i_code[ch]]
        else:
            z = _norm_difference(d0, d0 - e, e) + x[..., self.i_bias, None] + x[..., self.i_code[ch]]
        if self.i_svb is not None:
            z = z + x[..., self.i_svb[ch]]
        if self.i_mapped:
            z = z + self._mapped_terms(x, t, ch)
        if self.i_sa is not None:
            z = z + x[..., self.i_sa[ch]]
        return z

    def _jacobian(self, x: np.ndarray | None, t: float) -> np.ndarray:
        ch, row, r, v, s, sd = self.geometry(t)
        _, xx, shape = self._prepare(x)
        if x is None:
            r_ins, v_ins, J_r, J_v = ins_indicated_nominal(row)
        else:
            r_ins, v_ins, J_r, J_v = ins_indicated(row, xx[..., self.ins_idx], jacobian=True)
        H_ins, hs = self._geometric_rows(s, sd, r_ins, v_ins, J_r, J_v, self._sat_error(xx, ch), t)
        return self._assemble(H_ins, hs, ch, shape, t)

    def _geometric_rows(self, s, sd, r_ins, v_ins, J_r, J_v, ds, t):
        """(INS columns (..., m, 7), satellite-state columns (..., m, 3)): +u^T J_r and
        -u^T C_l^g with u the unit vector from r_ins to s + δs (leading axes broadcast: runs
        of one time, or times)."""
        d = s + ds - r_ins[..., None, :]
        u = d / np.linalg.norm(d, axis=-1, keepdims=True)  # (..., m, 3)
        return u @ J_r, -np.einsum("...mi,ij->...mj", u, DCM_GPS_FROM_LITTON)

    @property
    def batch_rows(self) -> bool:
        """Rows of many times at once without elevation-mapped states (their factors are per time)."""
        return not self.i_mapped

    def _fixed_columns(self, H: np.ndarray, ch: np.ndarray, t: float) -> None:
        """The rows' unit columns (clock bias, atmosphere, code loop, channel bias, SA) and the
        elevation-mapped ones at t."""
        rows = np.arange(len(ch))
        H[..., self.i_bias] = 1.0
        if self.i_atm is not None:
            H[..., rows, self.i_atm[ch]] = 1.0
        H[..., rows, self.i_code[ch]] = 1.0
        if self.i_svb is not None:
            H[..., rows, self.i_svb[ch]] = 1.0
        if self.i_sa is not None:
            H[..., rows, self.i_sa[ch]] = 1.0
        self._mapped_columns(H, t, ch)


class DeltaRange(ChannelMeasurement):
    """Delta-range residual per channel over the count interval T (seed eqs 4.27-4.31).

    ``model = "rate"``: the seed's DR ≈ T Ṙ (eq 4.29); ``"difference"``: the change of range
    over [t − T, t]. R = 0.16 ft^2 (eq 4.30; §4.4.3 moved to 0.5 ft^2).
    """

    def __init__(self, *args, interval: float = 1.0, model: str = "rate", **kw) -> None:
        super().__init__(*args, **kw)
        if model not in ("rate", "difference"):
            raise ValueError(f"delta-range model must be 'rate' or 'difference', got {model!r}")
        if not interval > 0:
            raise ValueError("delta-range interval must be positive")
        self.interval = float(interval)
        self.model = model
        self._geo0: dict[float, tuple] = {}
        #: white-FM clock phase noise over the count interval, c^2 h0 T / 2 [m^2] (0: the seed's clock)
        self.clock_noise = self.gps.clock_white_fm_variance(self.interval)

    def noise_variance(self) -> float:
        """R plus the white-FM clock phase noise over the count [m^2]."""
        return self._R + self.clock_noise if self.clock_noise else self._R

    def _rate_terms(self, x: np.ndarray, ch: np.ndarray) -> np.ndarray | float:
        """T (Σ flicker + sa_rate_k): the clock's flicker frequency and the SA rate over the count."""
        out = 0.0
        if self.i_flicker.size:
            out = self.interval * x[..., self.i_flicker].sum(axis=-1)[..., None]
        if self.i_sa_rate is not None:
            out = out + self.interval * x[..., self.i_sa_rate[ch]]
        return out

    def _previous(self, t: float) -> tuple:
        """True receiver and satellite geometry at t − T for the satellites tracked at t."""
        t = float(t)
        hit = self._geo0.get(t)
        if hit is not None:
            return hit
        ch = self.geometry(t)[0]
        sats = self.gps.channel_satellites(t)[ch]
        tp = t - self.interval
        r0, _ = self.gps.nominal.ecef(tp)
        s0, _ = self.gps.satellites(tp, sats, r0)
        out = (r0, s0)
        if len(self._geo0) > 4096:
            self._geo0.clear()
        self._geo0[t] = out
        return out

    def h(self, x: np.ndarray, t: float) -> np.ndarray:
        ch, row, r, v, s, sd = self.geometry(t)
        x = np.asarray(x, dtype=float)
        T = self.interval
        r_ins, v_ins = ins_indicated(row, x[..., self.ins_idx])
        ds = self._sat_error(x, ch)
        d1 = s + ds - r_ins[..., None, :]
        drift = T * x[..., self.i_drift, None]
        if self.model == "rate":
            # u0·g0 − u1·g1 = (u0 − u1)·g0 + u1·(v_ins − v), with
            # u0 − u1 = e/ρ0 − d1 (ρ0 − ρ1)/(ρ0 ρ1), e = d0 − d1 (small): no large cancellations
            d0 = s - r
            e = (r_ins - r)[..., None, :] - ds
            rho0 = np.linalg.norm(d0, axis=-1, keepdims=True)
            rho1 = np.linalg.norm(d1, axis=-1, keepdims=True)
            drho = _norm_difference(d0, d1, e)[..., None]
            du = e / rho0 - d1 * (drho / (rho0 * rho1))
            u1 = d1 / rho1
            diff = np.sum(du * (sd - v), axis=-1) + np.sum(u1 * (v_ins - v)[..., None, :], axis=-1)
            if self.i_flicker.size or self.i_sa_rate is not None:
                return T * diff + drift + self._rate_terms(x, ch)
            return T * diff + drift
        r0, s0 = self._previous(t)
        # d1 − d2 = (s − s0) − (r − r0) − T (v_ins − v), formed without the large terms
        step0 = (s - s0) - (r - r0)
        step1 = step0 - T * (v_ins - v)[..., None, :]
        true_dr = _norm_difference(s - r, s0 - r0, step0)
        ins_dr = _norm_difference(d1, d1 - step1, step1)
        if self.i_flicker.size or self.i_sa_rate is not None:
            return true_dr - ins_dr + drift + self._rate_terms(x, ch)
        return true_dr - ins_dr + drift

    def _jacobian(self, x: np.ndarray | None, t: float) -> np.ndarray:
        ch, row, r, v, s, sd = self.geometry(t)
        _, xx, shape = self._prepare(x)
        if x is None:
            r_ins, v_ins, J_r, J_v = ins_indicated_nominal(row)
        else:
            r_ins, v_ins, J_r, J_v = ins_indicated(row, xx[..., self.ins_idx], jacobian=True)
        H_ins, hs = self._geometric_rows(s, sd, r_ins, v_ins, J_r, J_v, self._sat_error(xx, ch), t)
        return self._assemble(H_ins, hs, ch, shape, t)

    @property
    def batch_rows(self) -> bool:
        """The rows of many times at once (:meth:`jacobians_at`): the rate model (the difference
        model's geometry at t - T is evaluated time by time)."""
        return self.model == "rate"

    def _geometric_rows(self, s, sd, r_ins, v_ins, J_r, J_v, ds, t):
        """(INS columns (..., m, 7), satellite-state columns (..., m, 3)) of the rate or the
        difference model (module docstring; leading axes broadcast)."""
        T = self.interval
        d1 = s + ds - r_ins[..., None, :]
        rho1 = np.linalg.norm(d1, axis=-1, keepdims=True)
        u1 = d1 / rho1
        if self.model == "rate":
            g = sd - v_ins[..., None, :]  # relative velocity (..., m, 3)
            # ∂(u·g)/∂d = (I − u uᵀ) g / ρ
            w = (g - np.sum(u1 * g, axis=-1, keepdims=True) * u1) / rho1
            return T * (w @ J_r + u1 @ J_v), -T * np.einsum("...mi,ij->...mj", w, DCM_GPS_FROM_LITTON)
        _ch, _row, r, v, _s, _sd = self.geometry(t)
        r0, s0 = self._previous(t)
        r_prev = r0 + (r_ins - r) - T * (v_ins - v)
        d2 = s0 + ds - r_prev[..., None, :]
        u2 = d2 / np.linalg.norm(d2, axis=-1, keepdims=True)
        return u1 @ J_r - u2 @ (J_r - T * J_v), -np.einsum("...mi,ij->...mj", u1 - u2, DCM_GPS_FROM_LITTON)

    def _fixed_columns(self, H: np.ndarray, ch: np.ndarray, t: float) -> None:
        """The rows' constant columns: T on the clock drift, the flicker states and the SA rate."""
        T = self.interval
        H[..., self.i_drift] = T
        if self.i_flicker.size:
            H[..., self.i_flicker] = T
        if self.i_sa_rate is not None:
            H[..., np.arange(len(ch)), self.i_sa_rate[ch]] = T


def _norm_difference(a: np.ndarray, b: np.ndarray, a_minus_b: np.ndarray) -> np.ndarray:
    """|a| − |b| = (a − b)·(a + b) / (|a| + |b|), without the cancellation of two ~2e7 m norms."""
    return np.sum(a_minus_b * (a + b), axis=-1) / (np.linalg.norm(a, axis=-1) + np.linalg.norm(b, axis=-1))


def baro_measurement(name: str, states: StateSpace, R: float, schedule: Schedule,
                     threshold: float | None = None, ins_prefix: str = "ins") -> LinearMeasurement:
    """Baro altitude (seed eqs 4.32-4.33): z = h_INS - h_measured = delta h + v (H = e_dh).

    Parameters
    ----------
    name : str
        The measurement's name.
    states : StateSpace
        The system's states (it holds ``<ins_prefix>.dh``).
    R : float
        Noise variance [m^2].
    schedule : Schedule
        When it is taken.
    threshold : float, optional
        Residual monitoring threshold [sigma].
    ins_prefix : str
        Prefix of the LN-93 states.

    Returns
    -------
    LinearMeasurement
        The measurement.
    """
    return LinearMeasurement.of_states(name, states, {f"{ins_prefix}.dh": 1.0}, R, schedule,
                                       threshold=threshold, unit="m")
