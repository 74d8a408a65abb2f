"""Ensemble moments over Monte Carlo runs in one fixed order, whatever the grouping of the runs.

A study's runs 0..N-1 are reduced along one canonical binary tree over the run numbers: the
mean and centred second moment of an aligned dyadic interval of runs [s, s + 2^k) (s a
multiple of 2^k) are those of its two halves merged (Chan, Golub & LeVeque 1979,

    delta = mean_b - mean_a,  mean = mean_a + delta n_b / n,  M2 = M2_a + M2_b + delta^2 n_a n_b / n),

and a single run is a leaf (mean = its value, M2 = 0). A block of runs [a, b) returns the
moments of the maximal aligned intervals it covers (:func:`dyadic_pieces`, at most about
2 log2(b - a) of them); :func:`combine_pieces` merges sibling intervals from all blocks until
[0, N) is the intervals of N's binary digits, and folds those left to right. Every number is
then the same function of the per-run values, so the statistics are bit-identical whatever the
batch size, the number of workers, the order in which blocks finish or where a study resumed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["dyadic_pieces", "piece_moments", "piece_means", "merge_moments", "combine_pieces"]

Moments = tuple[np.ndarray, np.ndarray | None]  # (mean, M2) or (mean, None) for a plain mean


def dyadic_pieces(start: int, stop: int) -> list[tuple[int, int]]:
    """The maximal aligned dyadic intervals (start, size) that tile the runs [start, stop),
    left to right: each size a power of two dividing its start."""
    out = []
    s = start
    while s < stop:
        size = 1
        while (s % (2 * size) == 0) and s + 2 * size <= stop:
            size *= 2
        out.append((s, size))
        s += size
    return out


def merge_moments(na: int, a: Moments, nb: int, b: Moments) -> Moments:
    """Runs a then runs b: the merged mean and centred second moment (Chan et al. 1979)."""
    tot = na + nb
    delta = b[0] - a[0]
    mean = a[0] + delta * (nb / tot)
    if a[1] is None:
        return mean, None
    return mean, a[1] + b[1] + delta**2 * (na * nb / tot)


def _tree(values: np.ndarray, with_m2: bool) -> Moments:
    """The canonical tree over 2^k runs (axis 0), level by level: adjacent pairs merged."""
    mean = values
    m2 = np.zeros_like(values) if with_m2 else None
    n = 1
    while mean.shape[0] > 1:
        a, b = (mean[0::2], m2[0::2] if with_m2 else None), (mean[1::2], m2[1::2] if with_m2 else None)
        mean, m2 = merge_moments(n, a, n, b)
        n *= 2
    return mean[0], (m2[0] if with_m2 else None)


def piece_moments(values: np.ndarray, layout: Sequence[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Per-run ``values`` (runs, ...) of a block whose pieces are ``layout`` (offset in the block,
    size): the mean and M2 of each piece, stacked (pieces, ...)."""
    parts = [_tree(values[o:o + n], True) for o, n in layout]
    return np.stack([p[0] for p in parts]), np.stack([p[1] for p in parts])


def piece_means(values: np.ndarray, layout: Sequence[tuple[int, int]]) -> np.ndarray:
    """As :func:`piece_moments`, the means only (pieces, ...)."""
    return np.stack([_tree(values[o:o + n], False)[0] for o, n in layout])


def combine_pieces(pieces: list[tuple[int, int, list[Moments]]]) -> tuple[int, list[Moments]]:
    """Pieces (start, size, moments of each quantity) that tile the runs [0, N) -> (N, moments):
    siblings merged until none is left, then the remaining intervals folded left to right."""
    cur = {s: (n, q) for s, n, q in pieces}
    if len(cur) != len(pieces):
        raise ValueError("two pieces start at the same run")
    changed = True
    while changed:
        changed = False
        for s in sorted(cur):
            if s not in cur:
                continue
            n, q = cur[s]
            sib = s + n
            if s % (2 * n) == 0 and sib in cur and cur[sib][0] == n:
                _, q2 = cur.pop(sib)
                cur[s] = (2 * n, [merge_moments(n, x, n, y) for x, y in zip(q, q2, strict=True)])
                changed = True
    total, acc = 0, None
    for s in sorted(cur):
        n, q = cur[s]
        if s != total:
            raise ValueError(f"runs {total}..{s - 1} are missing")
        acc = q if acc is None else [merge_moments(total, x, n, y) for x, y in zip(acc, q, strict=True)]
        total += n
    return total, acc or []
