"""Channel selection of the seed's multi-channel receiver (seed §2.4.1, §4.1).

The Phase III five-channel receiver (seed §2.4.1): four channels track the four satellites of
the navigation solution; the fifth may track a fifth satellite (it may also search or receive
L2, which navsofe does not model). navsofe makes the numbers configurable (``n_channels`` >=
``n_nav`` >= 4). The seed gives no rule for choosing the satellites (no GDOP criterion, no
elevation mask, no rule for how long a set is kept): the rules below are navsofe's choice.

Rules (:func:`select_channels`):

* at the first epoch the ``n_nav`` visible satellites of minimum GDOP are chosen (exhaustive
  search over the combinations of visible satellites), and each extra channel gets the
  remaining visible satellite that lowers the GDOP of the tracked set most;
* the selection is kept while all its satellites stay above the mask; when one sets (or, for
  an extra channel, its satellite sets) the navigation set is chosen again by minimum GDOP
  (``reselect="full"``) or only the lost satellite is replaced by the one that gives the
  minimum GDOP with the others (``reselect="replace"``);
* a satellite that stays selected keeps its channel; a channel whose satellite changes is
  flagged in ``changed`` -- the GPS error model resets that channel's states then (issue 5).

Output: ``xarray.Dataset`` over (``time``, ``channel``) with ``prn`` (0 = idle), ``changed``
(1 when the channel starts tracking a new satellite, including the first epoch), ``elevation``
[rad], and per epoch ``gdop`` of the navigation channels and ``n_visible``.
"""

from __future__ import annotations

import itertools

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from navsofe.gnss.geometry import dops, line_of_sight

__all__ = ["select_channels", "min_gdop_set"]


def _gdop(r_rx: np.ndarray, sat_pos: np.ndarray) -> float:
    los, _ = line_of_sight(r_rx, sat_pos)
    return dops(los)["gdop"]


def _gdop_batch(u: np.ndarray) -> np.ndarray:
    """GDOP of many sets of receiver-to-satellite unit vectors ``u`` (c, k, 3), k >= 4: the
    quantity of :func:`navsofe.gnss.geometry.dops` (sqrt tr (G^T G)^-1, G = [-u, 1]) batched;
    inf where a set is singular."""
    g = np.concatenate([-u, np.ones(u.shape[:-1] + (1,))], axis=-1)
    a = np.einsum("cki,ckj->cij", g, g)
    ok = np.abs(np.linalg.det(a)) > 1e-12
    q = np.linalg.inv(np.where(ok[:, None, None], a, np.eye(4)))
    d = np.diagonal(q, axis1=-2, axis2=-1)
    good = ok & np.all(d >= 0, axis=-1) & np.all(np.isfinite(q), axis=(-2, -1))
    return np.where(good, np.sqrt(np.clip(d.sum(axis=-1), 0.0, None)), np.inf)


def _gdop_sets(r_rx: np.ndarray, sat_pos: np.ndarray, sets: np.ndarray) -> np.ndarray:
    """GDOP of many satellite sets at one epoch: ``sets`` (ncombo, k) indices into ``sat_pos``;
    inf where a set is singular or has fewer than 4 satellites."""
    sets = np.asarray(sets, dtype=int)
    if sets.size == 0 or sets.shape[1] < 4:
        return np.full(sets.shape[0], np.inf)
    los, _ = line_of_sight(r_rx, sat_pos)  # (nsat, 3)
    return _gdop_batch(los[sets])


def _fill_gdop(gd: np.ndarray, r: np.ndarray, pos: np.ndarray, nav: np.ndarray) -> None:
    """GDOP of the navigation channels ``nav`` (nt, n_nav; -1 idle) at every epoch, batched
    over the epochs where all of them track (NaN where singular or fewer than 4 track)."""
    full = np.all(nav >= 0, axis=1)
    if nav.shape[1] >= 4 and np.any(full):
        k = np.flatnonzero(full)
        d = np.take_along_axis(pos[k], nav[k][..., None], axis=1) - r[k][:, None, :]
        g = _gdop_batch(d / np.linalg.norm(d, axis=-1, keepdims=True))
        gd[k] = np.where(np.isfinite(g), g, np.nan)
    for k in np.flatnonzero(~full):
        sel = [s for s in nav[k] if s >= 0]
        if len(sel) >= 4:
            gd[k] = _gdop(r[k], pos[k][sel])


def min_gdop_set(r_rx: np.ndarray, sat_pos: np.ndarray, candidates: list[int], k: int,
                 fixed: list[int] | None = None) -> tuple[list[int], float]:
    """The ``k`` satellites (indices into ``sat_pos``) from ``candidates`` of minimum GDOP.

    ``fixed`` satellites are always included (and count towards ``k``).
    Returns (indices, gdop); (partial list, inf) if there are too few candidates.
    """
    fixed = list(fixed or [])
    pool = [c for c in candidates if c not in fixed]
    need = k - len(fixed)
    if need < 0 or len(pool) < need:
        return fixed + pool, np.inf
    if len(fixed) + need >= 4:
        combos = np.array(list(itertools.combinations(pool, need)), dtype=int).reshape(-1, need)
        sets = np.hstack([np.broadcast_to(np.array(fixed, dtype=int), (len(combos), len(fixed))), combos])
        g = _gdop_sets(r_rx, sat_pos, sets)
        if np.any(np.isfinite(g)):
            i = int(np.argmin(g))  # the first of equal minima, as a sequential search keeps
            return [int(x) for x in sets[i]], float(g[i])
    return (fixed + pool)[:k], np.inf


def select_channels(sat_pos: ArrayLike, r_rx: ArrayLike, times: ArrayLike, prns: ArrayLike, *,
                    elevation: ArrayLike | None = None, n_channels: int = 5, n_nav: int = 4,
                    mask_angle: float = np.deg2rad(5.0), reselect: str = "full") -> xr.Dataset:
    """Assign satellites to receiver channels over time (the rules of the module docstring).

    Parameters
    ----------
    sat_pos : array_like
        (nt, nsat, 3) satellite ECEF positions [m] (e.g. :meth:`Constellation.state`).
    r_rx : array_like
        Receiver ECEF position (3,) or (nt, 3) [m].
    times : array_like
        (nt,) GPS s or datetime64, stored as the ``time`` coordinate.
    prns : array_like
        (nsat,) satellite numbers.
    elevation : array_like, optional
        (nt, nsat) elevations [rad], to save recomputing them.
    n_channels : int
        Receiver channels.
    n_nav : int
        Channels of the navigation set (>= 4, <= n_channels).
    mask_angle : float
        Elevation mask [rad].
    reselect : {"full", "replace"}
        What happens when a satellite sets.

    Returns
    -------
    xarray.Dataset
        Over (``time``, ``channel``): ``prn`` (0 = idle), ``changed``, ``elevation`` [rad]; per
        epoch ``gdop`` and ``n_visible``.
    """
    if n_nav < 4 or n_channels < n_nav:
        raise ValueError(f"need n_channels >= n_nav >= 4, got n_channels={n_channels}, n_nav={n_nav}")
    if reselect not in ("full", "replace"):
        raise ValueError(f"reselect must be 'full' or 'replace', got {reselect!r}")
    pos = np.asarray(sat_pos, dtype=float)
    nt, ns, _ = pos.shape
    prns = np.asarray(prns, dtype=int)
    r = np.asarray(r_rx, dtype=float)
    r = np.broadcast_to(r if r.ndim == 2 else r[None, :], (nt, 3))
    if elevation is None:
        from navsofe.gnss.geometry import elevation_azimuth

        elevation, _ = elevation_azimuth(r[:, None, :], pos)
    el = np.nan_to_num(np.asarray(elevation, dtype=float), nan=-np.pi)
    vis = el > mask_angle
    chan = np.full((nt, n_channels), -1, dtype=int)  # satellite index per channel
    changed = np.zeros((nt, n_channels), dtype=bool)
    gd = np.full(nt, np.nan)
    current = [-1] * n_channels
    for k in range(nt):
        v = list(np.nonzero(vis[k])[0])
        nav_now = [s for s in current[:n_nav] if s >= 0]
        extra_now = [s for s in current[n_nav:] if s >= 0]
        lost_nav = [s for s in nav_now if s not in v]
        if k == 0 or lost_nav or len(nav_now) < n_nav:
            if reselect == "replace" and k > 0 and nav_now:
                keep = [s for s in nav_now if s in v]
                nav_set, _ = min_gdop_set(r[k], pos[k], v, n_nav, fixed=keep)
            else:
                nav_set, _ = min_gdop_set(r[k], pos[k], v, n_nav)
        else:
            nav_set = nav_now
        # extra channels: keep visible ones not in the nav set, then fill greedily by GDOP
        extra = [s for s in extra_now if s in v and s not in nav_set]
        while len(extra) < n_channels - n_nav:
            pool = [s for s in v if s not in nav_set and s not in extra]
            if not pool:
                break
            base = nav_set + extra
            if len(base) + 1 >= 4:
                sets = np.array([base + [s] for s in pool], dtype=int)
                scores = _gdop_sets(r[k], pos[k], sets)
            else:
                scores = -el[k, pool]
            extra.append(pool[int(np.argmin(scores))])
        # channel assignment: satellites keep their channel
        new = [-1] * n_channels
        wanted_nav, wanted_extra = list(nav_set), list(extra)
        for c in range(n_channels):
            s = current[c]
            if s >= 0 and s in wanted_nav and c < n_nav:
                new[c] = s
                wanted_nav.remove(s)
            elif s >= 0 and s in wanted_extra and c >= n_nav:
                new[c] = s
                wanted_extra.remove(s)
        # a satellite that moves between the nav and extra groups keeps tracking on its channel
        # only if the groups allow; otherwise it is re-acquired on a free channel of its group
        for c in range(n_nav):
            if new[c] < 0 and wanted_nav:
                new[c] = wanted_nav.pop(0)
        for c in range(n_nav, n_channels):
            if new[c] < 0 and wanted_extra:
                new[c] = wanted_extra.pop(0)
        for c in range(n_channels):
            changed[k, c] = new[c] != current[c] and new[c] >= 0
        current = new
        chan[k] = new
    _fill_gdop(gd, r, pos, chan[:, :n_nav])
    prn_out = np.where(chan >= 0, prns[np.clip(chan, 0, None)], 0)
    el_out = np.where(chan >= 0, np.take_along_axis(el, np.clip(chan, 0, None), axis=1), np.nan)
    ds = xr.Dataset(coords={"time": np.asarray(times), "channel": np.arange(1, n_channels + 1)})
    ds["prn"] = (("time", "channel"), prn_out, {"units": "1", "long_name": "PRN tracked (0 = idle)"})
    ds["changed"] = (("time", "channel"), changed.astype(np.int8),
                     {"units": "1", "long_name": "1 when the channel starts tracking a new satellite"})
    ds["elevation"] = (("time", "channel"), el_out, {"units": "rad"})
    ds["gdop"] = ("time", gd, {"units": "1", "long_name": f"GDOP of channels 1-{n_nav}"})
    ds["n_visible"] = ("time", vis.sum(axis=1), {"units": "1"})
    ds.attrs.update(n_channels=n_channels, n_nav=n_nav, mask_angle_deg=float(np.rad2deg(mask_angle)),
                    reselect=reselect)
    return ds
