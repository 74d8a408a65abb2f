"""The GPS receiver error model (seed §4.1-4.2, eqs 4.1-4.6) and its channel plan.

States (SI; seed values in ft converted in ``parameters.py``), prefix ``gps`` by default:

* ``clock_bias`` [m], ``clock_drift`` [m/s]: user clock, d(bias)/dt = drift, no driving
  noise (eq 4.1), P0 = 9e14 ft^2 and 9e10 ft^2/s^2;
* per channel k = 1..n (group ``chk``): ``chk.atm`` [m] atmospheric delay, first-order
  Markov τ = 500 s, Qc = 0.004 ft^2/s, P0 = 1 ft^2 (eq 4.2); ``chk.code`` [m] code-loop
  error, τ = 1 s, Qc = 0.5 ft^2/s, P0 = 0.25 ft^2 (eq 4.3); ``chk.sat_x``, ``chk.sat_y``,
  ``chk.sat_z`` [m] the error of the satellite position the receiver uses (broadcast minus
  true), Litton ECEF components X_l, Y_l (spin axis), Z_l (Greenwich) (§2.2.1, §4.1.4,
  Figure 4.7), random biases, P0 = 25 ft^2 (eq 4.4);
* optionally (``bias_drift = true``, §5.2.1) ``chk.bias`` [m] and ``chk.drift`` [m/s], a
  per-satellite pseudorange bias and drift (d(bias)/dt = drift, no noise).

Receiver error models beyond the seed (options; docs/gps-ins.md §10-§13; the seed's model is
the default): ``clock`` (:class:`~navsofe.models.gps.clock.AllanClock`: white and random-walk
FM noise on bias and drift, flicker FM as ``clock_flicker1..n`` Markov frequency states [m/s]);
``atmosphere = "iono-tropo"`` (per channel ``iono`` and ``tropo`` zenith-equivalent Markov
states [m] instead of ``atm``, mapped to the slant by :mod:`~navsofe.models.gps.delays`);
``multipath`` (``mp`` [m], zenith-equivalent, elevation-mapped); ``selective_availability``
(``sa`` [m], ``sa_rate`` [m/s], a second-order Markov process per satellite).

Four channels give the seed's 22 states (eqs 4.5-4.6); ``channels`` sets more. Channels are
assigned to satellites along the trajectory by :func:`navsofe.gnss.receiver.select_channels`
(minimum GDOP of the first four, re-selected when one sets) from the almanac constellation at
the GPS time ``epoch + t``; when a channel changes satellite its states are reset to their
initial statistics (:meth:`GPSErrorDynamics.reset`), the clock is not.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import xarray as xr

from navsofe.earth import C_LIGHT
from navsofe.estimation.system import Dynamics, State, StateSpace
from navsofe.gnss.almanac import Constellation
from navsofe.gnss.geometry import sagnac_rotate
from navsofe.gnss.receiver import select_channels

from . import delays
from . import parameters as par
from .clock import AllanClock
from .geometry import NominalTrajectory

CHANNEL_STATES = ("atm", "code", "sat_x", "sat_y", "sat_z")
BIAS_DRIFT_STATES = ("bias", "drift")
#: states whose pseudorange coefficient is the channel's elevation mapping g(E)
MAPPED_STATES = ("iono", "tropo", "mp")
_UNITS = {"atm": "m", "iono": "m", "tropo": "m", "code": "m", "sat_x": "m", "sat_y": "m", "sat_z": "m",
          "bias": "m", "drift": "m/s", "mp": "m", "sa": "m", "sa_rate": "m/s"}
#: Error-budget group of each per-channel state (one group over all channels).
BUDGET_GROUPS = {"atm": "atmosphere", "iono": "atmosphere", "tropo": "atmosphere", "code": "code_loop",
                 "sat_x": "satellite_position", "sat_y": "satellite_position", "sat_z": "satellite_position",
                 "bias": "pseudorange_bias", "drift": "pseudorange_bias", "mp": "multipath",
                 "sa": "selective_availability", "sa_rate": "selective_availability"}
_DESCRIPTIONS = {
    "atm": "atmospheric delay, first-order Markov (eq 4.2)",
    "iono": "ionospheric delay, zenith-equivalent first-order Markov (slant = obliquity x state)",
    "tropo": "tropospheric delay, zenith-equivalent first-order Markov (slant = mapping x state)",
    "code": "code-loop error, first-order Markov (eq 4.3)",
    "sat_x": "satellite position error, Litton ECEF X_l (eq 4.4)",
    "sat_y": "satellite position error, Litton ECEF Y_l (spin axis) (eq 4.4)",
    "sat_z": "satellite position error, Litton ECEF Z_l (Greenwich) (eq 4.4)",
    "bias": "per-satellite pseudorange bias (seed §5.2.1)",
    "drift": "per-satellite pseudorange drift (seed §5.2.1)",
    "mp": "code multipath, zenith-equivalent first-order Markov (slant = sigma_mp(E)/sigma_mp(90 deg) x state)",
    "sa": "selective-availability range error, second-order Markov",
    "sa_rate": "rate of the selective-availability range error",
}


class GPSErrorDynamics(Dynamics):
    """The 2 + 5n (+2n) state GPS error model along a trajectory (time invariant F, Qc).

    ``trajectory``: the scenario's trajectory Dataset; ``epoch``: GPS time [s since
    1980-01-06] of t = 0 (None: the almanac's time of applicability); ``constellation``: the
    satellites (:class:`navsofe.gnss.almanac.Constellation` of an almanac Dataset, e.g.
    ``Constellation(navsofe.io.almanac.read_default_almanac())``; the model reads no files).
    See the module docstring for the states; the other keyword arguments are the SI parameters
    (``atm_tau`` [s], ``atm_q`` [m^2/s], ``atm_var0`` [m^2], ...).
    """

    time_invariant = True
    #: matrices() returns the stored F and Qc: entries_at touches no state
    pure_entries = True

    def __init__(
        self,
        trajectory: xr.Dataset,
        epoch: float | None = None,
        *,
        constellation: Constellation,
        channels: int = par.N_CHANNELS,
        nav_channels: int | None = None,
        mask_angle: float = np.deg2rad(par.MASK_ANGLE_DEG),
        reselect: str = "full",
        selection_interval: float = 1.0,
        frozen_satellites: bool = False,
        clock_bias_var0: float = par.CLOCK_BIAS_VAR0,
        clock_drift_var0: float = par.CLOCK_DRIFT_VAR0,
        atm_tau: float = par.ATM_TAU,
        atm_q: float = par.ATM_Q,
        atm_var0: float = par.ATM_VAR0,
        code_tau: float = par.CODE_TAU,
        code_q: float = par.CODE_Q,
        code_var0: float = par.CODE_VAR0,
        sat_var0: float = par.SAT_VAR0,
        bias_drift: bool = False,
        sv_bias_var0: float = par.SV_BIAS_VAR0,
        sv_drift_var0: float = par.SV_DRIFT_VAR0,
        prefix: str = "gps",
        clock: AllanClock | None = None,
        atmosphere: str = "seed",
        iono_sigma: float | None = None,
        iono_tau: float = par.IONO_TAU,
        iono_shell_height: float = delays.IONO_SHELL_HEIGHT,
        tropo_sigma: float = delays.TROPO_SIGMA_ZENITH,
        tropo_tau: float = par.TROPO_TAU,
        tropo_mapping: str = "black-eisner",
        multipath: bool = False,
        multipath_tau: float = par.MULTIPATH_TAU,
        selective_availability: bool = False,
        sa_sigma: float = par.SA_SIGMA,
        sa_omega: float = par.SA_OMEGA,
        sa_damping: float = par.SA_DAMPING,
    ) -> None:
        if channels < 4:
            raise ValueError(f"channels must be >= 4, got {channels}")
        self.n_channels = int(channels)
        self.nav_channels = int(min(4, channels) if nav_channels is None else nav_channels)
        self.nominal = NominalTrajectory(trajectory)
        self.constellation = constellation
        self.epoch = float(self.constellation.t_toa if epoch is None else epoch)
        self.frozen_satellites = bool(frozen_satellites)
        self.bias_drift = bool(bias_drift)
        self.mask_angle = float(mask_angle)
        if atmosphere not in ("seed", "iono-tropo"):
            raise ValueError(f"atmosphere must be 'seed' or 'iono-tropo', got {atmosphere!r}")
        if tropo_mapping not in ("black-eisner", "niell"):
            raise ValueError(f"tropo_mapping must be 'black-eisner' or 'niell', got {tropo_mapping!r}")
        self.clock = clock
        self.atmosphere = atmosphere
        self.tropo_mapping = tropo_mapping
        self.iono_shell_height = float(iono_shell_height)
        self.multipath = bool(multipath)
        self.selective_availability = bool(selective_availability)
        atm = ("atm",) if atmosphere == "seed" else ("iono", "tropo")
        per = atm + CHANNEL_STATES[1:] + (BIAS_DRIFT_STATES if bias_drift else ())
        per += ("mp",) if multipath else ()
        per += ("sa", "sa_rate") if selective_availability else ()
        self.per_channel_states = per
        self.per_channel = len(per)
        n_flicker = clock.n_flicker if clock is not None else 0
        self.n_global = 2 + n_flicker
        states = [
            State("clock_bias", "m", "clock", "user clock bias (range units), seed eq 4.1"),
            State("clock_drift", "m/s", "clock", "user clock drift (range-rate units), seed eq 4.1"),
        ]
        for j in range(n_flicker):
            states.append(State(f"clock_flicker{j + 1}", "m/s", "clock",
                                f"flicker-frequency Markov state {j + 1} (tau = {clock.flicker_taus[j]:g} s)"))
        for k in range(1, self.n_channels + 1):
            for s in per:
                states.append(State(f"ch{k}.{s}", _UNITS[s], f"ch{k}", f"channel {k}: {_DESCRIPTIONS[s]}"))
        self.states = StateSpace(states, prefix)
        n = len(states)
        F = np.zeros((n, n))
        q = np.zeros(n)
        p0 = np.zeros(n)
        F[0, 1] = 1.0
        p0[0], p0[1] = clock_bias_var0, clock_drift_var0
        if clock is not None:
            q[0], q[1] = clock.white_fm_psd(), clock.random_walk_fm_psd()
            fk, qk, vk = clock.flicker_blocks()
            for j in range(n_flicker):
                F[0, 2 + j] = 1.0
                F[2 + j, 2 + j] = fk[j]
                q[2 + j], p0[2 + j] = qk[j], vk[j]
        if atmosphere == "iono-tropo" and iono_sigma is None:
            iono_sigma = delays.klobuchar_residual_sigma(float(self.nominal.lat[0]), float(self.nominal.lon[0]))
        self.iono_sigma = iono_sigma
        var0 = {"atm": atm_var0, "code": code_var0, "sat_x": sat_var0, "sat_y": sat_var0,
                "sat_z": sat_var0, "bias": sv_bias_var0, "drift": sv_drift_var0}
        markov = {"atm": (atm_tau, atm_q), "code": (code_tau, code_q)}
        if atmosphere == "iono-tropo":
            for s, sig, tau in (("iono", iono_sigma, iono_tau), ("tropo", tropo_sigma, tropo_tau)):
                var0[s] = sig**2
                markov[s] = (tau, 2.0 * sig**2 / tau)
        if multipath:
            sig = float(delays.multipath_sigma(np.pi / 2))
            var0["mp"] = sig**2
            markov["mp"] = (multipath_tau, 2.0 * sig**2 / multipath_tau)
        if selective_availability:
            # x'' + 2 zeta w0 x' + w0^2 x = w, q = 4 zeta w0^3 sigma^2: var(x) = sigma^2, var(x') = w0^2 sigma^2
            var0["sa"], var0["sa_rate"] = sa_sigma**2, (sa_omega * sa_sigma) ** 2
        for k in range(self.n_channels):
            base = self.channel_offset(k)
            for j, s in enumerate(per):
                i = base + j
                if s in markov:
                    tau, qs = markov[s]
                    F[i, i] = -1.0 / tau
                    q[i] = qs
                p0[i] = var0[s]
            if bias_drift:
                i = base + per.index("bias")
                F[i, i + 1] = 1.0
            if selective_availability:
                i = base + per.index("sa")
                F[i, i + 1] = 1.0
                F[i + 1, i] = -(sa_omega**2)
                F[i + 1, i + 1] = -2.0 * sa_damping * sa_omega
                q[i + 1] = 4.0 * sa_damping * sa_omega**3 * sa_sigma**2
        self._F, self._Q, self._P0 = F, np.diag(q), np.diag(p0)
        self._sat_cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._los_cache: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._plan(selection_interval, reselect)

    # ----- layout ------------------------------------------------------------------------
    def channel_offset(self, k: int) -> int:
        """Index of channel k's first state (k = 0-based channel number)."""
        return self.n_global + self.per_channel * k

    def channel_state_index(self, k: int, name: str) -> int:
        """Index of channel k's (0-based) state ``name`` (e.g. "sa")."""
        return self.channel_offset(k) + self.per_channel_states.index(name)

    @property
    def mapped_states(self) -> tuple[str, ...]:
        """The per-channel states seen through an elevation mapping g(E) (iono, tropo, mp)."""
        return tuple(s for s in self.per_channel_states if s in MAPPED_STATES)

    def mapping(self, name: str, el: np.ndarray, t: float) -> np.ndarray:
        """g(E) of the mapped state ``name`` at elevations ``el`` [rad] and time t (delays module)."""
        if name == "iono":
            return delays.iono_obliquity(el, self.iono_shell_height)
        if name == "tropo":
            if self.tropo_mapping == "black-eisner":
                return delays.black_eisner(el)
            from navsofe.gnss.atmosphere import niell_mapping
            from navsofe.gpstime import day_of_year

            row = self.nominal.at(t)
            return niell_mapping(el, float(row[0]), float(row[2]), day_of_year(self.epoch + t))[1]
        if name == "mp":
            return delays.multipath_mapping(el)
        raise KeyError(f"{name!r} is not a mapped state")

    def clock_white_fm_variance(self, interval: float) -> float:
        """c^2 (h0/2) T [m^2]: the white-FM phase change over a count interval T (zero for the seed's clock)."""
        return self.clock.white_fm_psd() * interval if self.clock is not None else 0.0

    def channel_indices(self, k: int) -> list[int]:
        base = self.channel_offset(k)
        return list(range(base, base + self.per_channel))

    # ----- Dynamics interface ------------------------------------------------------------
    def matrices(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self._F, self._Q

    def initial_covariance(self) -> np.ndarray:
        return self._P0.copy()

    def reset_times(self) -> list[float]:
        return list(self._reset_times)

    def error_sources(self) -> tuple[list[str], list[str]]:
        """Error-budget groups (:data:`BUDGET_GROUPS`): the user clock, and over all channels
        the atmosphere, code loop, satellite position and the optional error models."""
        p = f"{self.states.prefix}." if self.states.prefix else ""
        groups = [p + "clock"] * self.n_global
        for _k in range(self.n_channels):
            groups += [p + BUDGET_GROUPS[s] for s in self.per_channel_states]
        return groups, list(groups)

    def reset(self, t: float) -> list[tuple[list[int], np.ndarray]]:
        """Channels that start tracking a new satellite at t: their states get P0 again."""
        k = self._grid_index(t, exact=True)
        if k is None or k == 0:
            return []
        out = []
        for c in np.nonzero(self.changed[k])[0]:
            idx = self.channel_indices(int(c))
            out.append((idx, self._P0[np.ix_(idx, idx)].copy()))
        return out

    # ----- channel plan ------------------------------------------------------------------
    def _plan(self, interval: float, reselect: str) -> None:
        t0, t1 = self.nominal.start, self.nominal.end
        if not interval > 0:
            raise ValueError("selection_interval must be positive")
        k = int(np.floor((t1 - t0) / interval + 1e-9))
        grid = np.round(t0 + interval * np.arange(k + 1), 9)
        self.grid = grid
        self.grid_t0, self.grid_dt = t0, float(interval)
        r_rx = self.nominal.ecef_grid(grid)
        pos = self.constellation.positions(self.epoch + (np.full_like(grid, t0) if self.frozen_satellites else grid))
        sel = select_channels(pos, r_rx, grid, self.constellation.prns, n_channels=self.n_channels,
                              n_nav=self.nav_channels, mask_angle=self.mask_angle, reselect=reselect)
        prn_to_idx = {int(p): i for i, p in enumerate(self.constellation.prns)}
        prn = sel["prn"].values
        self.selection = sel
        self.sat_index = np.vectorize(lambda p: prn_to_idx.get(int(p), -1))(prn).astype(int)
        self.changed = sel["changed"].values.astype(bool)
        self.changed[self.sat_index < 0] = False
        self._reset_times = [float(grid[i]) for i in range(1, len(grid)) if self.changed[i].any()]

    def _grid_index(self, t: float, exact: bool = False) -> int | None:
        x = (float(t) - self.grid_t0) / self.grid_dt
        k = int(np.floor(x + 1e-6))
        if exact and abs(x - k) > 1e-6:
            return None
        return int(np.clip(k, 0, len(self.grid) - 1))

    def channel_satellites(self, t: float) -> np.ndarray:
        """Constellation index of the satellite on each channel at t (-1: idle)."""
        return self.sat_index[self._grid_index(t)]

    def channel_satellites_many(self, times) -> np.ndarray:
        """:meth:`channel_satellites` at many times at once (k, n_channels), the same grid rule.

        Parameters
        ----------
        times : array_like
            Times [s].

        Returns
        -------
        numpy.ndarray
            Constellation index per time and channel (-1: idle).
        """
        x = (np.asarray(times, dtype=float).reshape(-1) - self.grid_t0) / self.grid_dt
        k = np.clip(np.floor(x + 1e-6).astype(int), 0, len(self.grid) - 1)
        return self.sat_index[k]

    def channel_prns(self, t: float) -> np.ndarray:
        return self.selection["prn"].values[self._grid_index(t)]

    def satellites(self, t: float, sats: Sequence[int], r_rx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True positions and velocities (m, 3) of satellites ``sats`` for a signal received at t.

        The almanac orbit evaluated at the transmission time t − τ (τ = range/c by fixed-point
        iteration, see :meth:`satellites_many`), expressed in the ECEF frame of reception (Sagnac rotation by
        ω_e τ, IS-GPS-200 §20.3.3.4.3.4) -- position and velocity alike. Frozen satellites keep
        their epoch positions with zero ECEF velocity (the seed's static simulation, §4.4.3).
        """
        idx = np.asarray(sats, dtype=int)
        key = (float(t), idx.tobytes(), np.asarray(r_rx, dtype=float).tobytes())
        hit = self._los_cache.get(key)
        if hit is not None:
            return hit
        p, v = self.satellites_many(np.array([float(t)]), idx[None, :], np.asarray(r_rx, dtype=float)[None, :])
        out = (p[0], v[0])
        if len(self._los_cache) > 4096:
            self._los_cache.clear()
        self._los_cache[key] = out
        return out

    def satellites_many(self, times: np.ndarray, sats: np.ndarray, r_rx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`satellites` for many epochs at once: ``times`` (nt,), ``sats`` (nt, m)
        constellation indices (-1: none, NaN out), ``r_rx`` (nt, 3). Returns (nt, m, 3) twice;
        the same light-time iteration, vectorised over epochs and satellites."""
        sats = np.asarray(sats, dtype=int)
        use = np.clip(sats, 0, None)
        r = np.asarray(r_rx, dtype=float)[:, None, :]
        if self.frozen_satellites:
            pos, _ = self._constellation_state(self.epoch + self.nominal.start)
            p = pos[use]
            tau = np.linalg.norm(p - r, axis=-1) / C_LIGHT
            p, v = sagnac_rotate(p, tau), np.zeros_like(p)
        else:
            tg = self.epoch + np.asarray(times, dtype=float)[:, None]
            # fixed point tau = |s(t - tau) - r| / c from tau = 0.075 s (GPS ranges: 67-86 ms):
            # each iteration shrinks the error by |ds/dt|/c ~ 1e-5, so four reach < 1e-15 s
            tau = np.full(sats.shape, 0.075)
            for _ in range(4):
                p, v = self.constellation.state_of(tg - tau, use)
                tau = np.linalg.norm(p - r, axis=-1) / C_LIGHT
            p, v = sagnac_rotate(p, tau), sagnac_rotate(v, tau)
        bad = sats < 0
        p[bad] = np.nan
        v[bad] = np.nan
        return p, v

    def _constellation_state(self, tg: float) -> tuple[np.ndarray, np.ndarray]:
        hit = self._sat_cache.get(tg)
        if hit is None:
            pos, vel = self.constellation.state(np.array([tg]))
            hit = (pos[0], vel[0])
            if len(self._sat_cache) > 2048:
                self._sat_cache.clear()
            self._sat_cache[tg] = hit
        return hit

    def table(self) -> xr.Dataset:
        """The channel selection along the trajectory (:func:`select_channels` output)."""
        return self.selection

