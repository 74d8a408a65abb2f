"""Satellite-position error along the line of sight: one filter state per channel instead of
three (seed §6.1's recommendation), as combination states of the 22-state GPS truth.

For channel k tracking satellite s_k from the receiver at r, u_k(t) = (s_k − r)/|s_k − r| (GPS
ECEF, the true geometry: the direction of the pseudorange's satellite sensitivity −u_kᵀ C_l^g,
:mod:`navsofe.models.gps.measurements`). The filter states (:mod:`navsofe.models.combination`):

* ``los``: ``chk.sat_los`` = u_kᵀ C_l^g δs_k [m], the satellite-position error projected on
  the line of sight (δs_k = (sat_x, sat_y, sat_z) in the Litton frame): the only part the
  pseudorange sees; the delta-range sees δs_k through (I − u uᵀ)(ṡ − v)/ρ only, at about
  1e-4 of it;
* ``los+atm``: ``chk.atm_sat`` = a_k − u_kᵀ C_l^g δs_k [m], the channel's atmospheric delay and
  satellite error in one range-bias state (its pseudorange coefficient is 1).

M(t) moves as the satellite moves and jumps when the channel changes satellite (the left limit
is the old satellite's direction at the change); the channel's truth states are reset then,
and so is its combination state.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from navsofe.estimation.system import State, StateSpace
from navsofe.frames import DCM_GPS_FROM_LITTON

from .model import GPSErrorDynamics

__all__ = ["LOS_KINDS", "los_unit_vectors", "LosTable", "los_combinations"]

#: The combination-state designs: name -> (state suffix, description)
LOS_KINDS = {
    "los": ("sat_los", "satellite position error along the line of sight (seed §6.1)"),
    "los+atm": ("atm_sat", "atmospheric delay minus the satellite error along the line of sight (range bias)"),
}


def los_unit_vectors(gps: GPSErrorDynamics, t: float, before: bool = False) -> np.ndarray:
    """Unit line-of-sight vectors u_k(t) (n_channels, 3), GPS ECEF, receiver to satellite.

    Parameters
    ----------
    gps : GPSErrorDynamics
        The GPS error model (its channel plan and satellites).
    t : float
        Time [s].
    before : bool
        The satellites tracked just before t (the old ones at a channel change), seen at t.

    Returns
    -------
    ndarray, shape (n_channels, 3)
        u_k = (s_k − r)/|s_k − r| [1]; zero rows for idle channels.
    """
    ts = t - 0.5 * gps.grid_dt if before else t
    sats = np.asarray(gps.channel_satellites(ts))
    r, _ = gps.nominal.ecef(t)
    u = np.zeros((gps.n_channels, 3))
    act = np.flatnonzero(sats >= 0)
    if act.size:
        s, _ = gps.satellites(t, sats[act], r)
        d = s - r
        u[act] = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return u


class LosTable:
    """u_k(t) of :func:`los_unit_vectors` on the channel plan's time grid, computed at once
    (one vectorised satellite evaluation for the whole run, before and after each grid time);
    a time off the grid is evaluated directly.

    Parameters
    ----------
    gps : GPSErrorDynamics
        The GPS error model.
    """

    def __init__(self, gps: GPSErrorDynamics) -> None:
        self.gps = gps
        grid = np.asarray(gps.grid, dtype=float)
        sats = np.asarray(gps.sat_index, dtype=int)
        prev = np.vstack([sats[:1], sats[:-1]])
        r = gps.nominal.ecef_grid(grid)
        self.tables = []
        for s in (sats, prev):
            p, _ = gps.satellites_many(grid, s, r)
            d = p - r[:, None, :]
            u = d / np.linalg.norm(d, axis=-1, keepdims=True)
            u[s < 0] = 0.0
            self.tables.append(u)
        self._cache: dict[tuple[float, bool], np.ndarray] = {}

    def unit(self, t: float, before: bool = False) -> np.ndarray:
        """u_k(t) (n_channels, 3) [1]; ``before``: the satellites tracked just before t."""
        gps = self.gps
        x = (float(t) - gps.grid_t0) / gps.grid_dt
        k = int(round(x))
        if abs(x - k) <= 1e-6 and 0 <= k < len(gps.grid):
            return self.tables[1 if before else 0][k]
        key = (round(float(t), 9), bool(before))
        hit = self._cache.get(key)
        if hit is None:
            if len(self._cache) > 256:
                self._cache.clear()
            hit = self._cache[key] = los_unit_vectors(gps, t, before)
        return hit

    def unit_many(self, times: np.ndarray, before: np.ndarray) -> np.ndarray:
        """u_k at K times at once (K, n_channels, 3) [1], as :meth:`unit` time by time (the
        grid times from the tables in one indexing, the others evaluated); the last call is
        kept, so that the channels of one chunk share it."""
        times = np.asarray(times, dtype=float)
        before = np.asarray(before, dtype=bool)
        key = (times.tobytes(), before.tobytes())
        last = self.__dict__.get("_last_many")
        if last is not None and last[0] == key:
            return last[1]
        gps = self.gps
        x = (times - gps.grid_t0) / gps.grid_dt
        k = np.rint(x).astype(np.int64)
        on = (np.abs(x - k) <= 1e-6) & (k >= 0) & (k < len(gps.grid))
        u = np.empty((len(times), gps.n_channels, 3))
        for b in (False, True):
            sel = on & (before == b)
            u[sel] = self.tables[1 if b else 0][k[sel]]
        for i in np.flatnonzero(~on):
            u[i] = self.unit(float(times[i]), bool(before[i]))
        self._last_many = (key, u)
        return u


def los_combinations(truth_states: StateSpace, gps: GPSErrorDynamics, kind: str = "los",
                     prefix: str = "gps", q: float = 0.0, tau: float | None = None,
                     channels: Sequence[int] | None = None) -> list:
    """The combination states of ``kind`` (:data:`LOS_KINDS`) for each channel.

    Parameters
    ----------
    truth_states : StateSpace
        The truth's states (holding ``<prefix>.chk.sat_x`` ... and ``<prefix>.chk.atm``).
    gps : GPSErrorDynamics
        The truth's GPS model (line-of-sight vectors, channel plan).
    kind : {"los", "los+atm"}
        The state per channel.
    prefix : str
        The GPS states' prefix.
    q : float
        The filter's random-walk spectral density of each state [m²/s].
    tau : float, optional
        First-order Markov time constant [s] (None: random walk).
    channels : sequence of int, optional
        0-based channels (default all).

    Returns
    -------
    list of CombinationState
        One per channel, named ``<prefix>.chk.<suffix>``.
    """
    from navsofe.models.combination import CombinationState

    if kind not in LOS_KINDS:
        raise ValueError(f"line-of-sight kind must be one of {sorted(LOS_KINDS)}, got {kind!r}")
    suffix, desc = LOS_KINDS[kind]
    n_t = len(truth_states)
    table = LosTable(gps)
    unit = table.unit

    out = []
    for k in (range(gps.n_channels) if channels is None else channels):
        p = f"{prefix}.ch{k + 1}."
        sat = np.array([truth_states.index(p + f"sat_{a}") for a in "xyz"])
        atm = truth_states.index(p + "atm") if kind == "los+atm" else None

        def row(t: float, before: bool = False, k=k, sat=sat, atm=atm) -> np.ndarray:
            m = np.zeros(n_t)
            m[sat] = unit(t, before)[k] @ DCM_GPS_FROM_LITTON  # u^T C_l^g
            if atm is not None:
                m[sat] = -m[sat]
                m[atm] = 1.0
            return m

        def rows_many(times: np.ndarray, before: np.ndarray, k=k, atm=atm) -> np.ndarray:
            v = table.unit_many(times, before)[:, k, :] @ DCM_GPS_FROM_LITTON  # (K, 3)
            if atm is None:
                return v
            return np.concatenate([-v, np.ones((len(v), 1))], axis=1)

        support = list(sat) + ([atm] if atm is not None else [])
        st = State(p + suffix, "m", f"ch{k + 1}", f"channel {k + 1}: {desc}")
        out.append(CombinationState(st, row, support, q=q, tau=tau, rows_many=rows_many))
    return out
