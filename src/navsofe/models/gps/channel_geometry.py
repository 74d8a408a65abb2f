"""The true geometry of a GPS model's channels at its measurement epochs, kept as arrays over
epochs: the time line (which channels are active), the per-epoch rows and the rows of many
epochs at once read the same table.

At each epoch t of a measurement's schedule: the satellite on each channel (the channel plan,
:meth:`~navsofe.models.gps.model.GPSErrorDynamics.channel_satellites`), the nominal row
(lat, lon, alt, alpha, V^t), the true receiver ECEF position r and velocity v, and the true
satellite positions s and velocities ṡ at transmission (light-time iteration and Sagnac
rotation, :meth:`~navsofe.models.gps.model.GPSErrorDynamics.satellites_many`; NaN on idle
channels). A miss at t computes the schedule's next :attr:`ChannelGeometry.PREFETCH` epochs
from t together, vectorised over epochs and channels; the epochs are computed in the same
groups as the per-epoch cache before it (the Kepler solve stops when every element of its
batch has converged, so its last bits depend on the batch: the groups keep them).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ChannelGeometry"]


class ChannelGeometry:
    """The channel geometry of one GPS model at schedule epochs (module docstring).

    Parameters
    ----------
    gps : GPSErrorDynamics
        The GPS model (its channel plan, satellites and nominal trajectory).

    Attributes
    ----------
    index : dict
        Epoch [s] -> row of the tables (the epoch as given and rounded to 1 ns).
    """

    #: schedule epochs computed together on a miss
    PREFETCH = 256
    #: epochs kept (beyond, the tables start anew at the next miss outside a walk of
    #: :meth:`rows_of`, whose rows stay valid through it)
    CAPACITY = 16384

    def __init__(self, gps) -> None:
        self.gps = gps
        self.index: dict[float, int] = {}
        self._chunks: list[tuple] = []
        self._tables: tuple | None = None
        self._n = 0

    def clear(self) -> None:
        """Forget every epoch."""
        self.index.clear()
        self._chunks, self._tables, self._n = [], None, 0

    def find(self, t: float, schedule) -> int | None:
        """The table row of epoch t [s] of ``schedule``, computing the next epochs from t on a
        miss; None where t is not one of its periodic epochs (served elsewhere, epoch by epoch).

        Parameters
        ----------
        t : float
            Time [s].
        schedule : Schedule
            The measurement's schedule.

        Returns
        -------
        int or None
            The row.
        """
        k = self.index.get(t)
        if k is None:
            if len(self.index) > self.CAPACITY:
                self.clear()
            if self._compute(t, schedule):
                k = self.index.get(t)
        return k

    def rows_of(self, times, schedule) -> np.ndarray:
        """The table rows of many epochs (-1 where an epoch is not in the schedule), visited in
        order (a miss computes the next epochs from it, as :meth:`find`).

        Parameters
        ----------
        times : sequence of float
            Times [s].
        schedule : Schedule
            The measurement's schedule.

        Returns
        -------
        numpy.ndarray
            Rows (k,) int.
        """
        out = np.empty(len(times), dtype=np.int64)
        if len(self.index) > self.CAPACITY:  # before the walk: the rows it returns stay valid
            self.clear()
        get = self.index.get
        for j, t in enumerate(times):
            k = get(t)
            if k is None:
                k = get(t) if self._compute(float(t), schedule) else None
            out[j] = -1 if k is None else k
        return out

    def tables(self) -> tuple:
        """(sats (N, n_ch) int, nominal rows (N, 7), r (N, 3), v (N, 3), s (N, n_ch, 3),
        ṡ (N, n_ch, 3)) of every epoch kept, in table-row order.

        Returns
        -------
        tuple of numpy.ndarray
            The tables (read them only).
        """
        if self._tables is None or len(self._tables[0]) != self._n:
            if len(self._chunks) > 1:
                self._chunks = [tuple(np.concatenate(p) for p in zip(*self._chunks, strict=True))]
            self._tables = self._chunks[0]
        return self._tables

    def epoch(self, k: int) -> tuple:
        """(active channels, nominal row, r, v, s (m, 3), ṡ (m, 3)) of table row k, the tuple of
        :meth:`~navsofe.models.gps.measurements.ChannelMeasurement.geometry`.

        Parameters
        ----------
        k : int
            Table row.

        Returns
        -------
        tuple
            The geometry at that epoch.
        """
        sats, rows, r, v, s, sd = self.tables()
        ch = np.nonzero(sats[k] >= 0)[0]
        return ch, rows[k], r[k], v[k], s[k, ch], sd[k, ch]

    def _compute(self, t: float, schedule) -> bool:
        """The schedule's epochs in [t, t + (PREFETCH - 1) period] (within the trajectory)
        added to the tables; False where t is not the first of them."""
        gps = self.gps
        nom = gps.nominal
        period = schedule.period
        if schedule.times is not None or not period:
            return False
        times = schedule.times_in(t, min(nom.end, t + period * (self.PREFETCH - 1)))
        times = times[times >= t - 1e-9]
        if not len(times) or abs(times[0] - t) > 1e-9:
            return False
        times[0] = t
        sats = gps.channel_satellites_many(times)
        rows = nom.at_many(times)
        r, v = nom.ecef_of_rows(rows)
        s, sd = gps.satellites_many(times, sats, np.array(r))
        self._chunks.append((sats, rows, r, v, s, sd))
        lo = self._n
        self._n += len(times)
        for j, x in enumerate(times.tolist(), start=lo):
            self.index[x] = self.index[round(x, 9)] = j  # the engine's event times are rounded
        return True
