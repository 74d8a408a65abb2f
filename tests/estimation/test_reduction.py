"""Issue 13 item 9: the fixed-order reduction of ensemble moments (estimation/reduction.py)."""

import numpy as np
import pytest

from navsofe.estimation.reduction import combine_pieces, dyadic_pieces, piece_means, piece_moments


def _split(n, rng):
    cuts = np.sort(rng.choice(np.arange(1, n), size=rng.integers(0, min(n - 1, 9) + 1), replace=False))
    return list(zip([0, *cuts], [*cuts, n], strict=True))


def _reduce(values, blocks, order):
    pieces = []
    for a, b in [blocks[i] for i in order]:
        pcs = dyadic_pieces(a, b)
        lay = [(s - a, n) for s, n in pcs]
        m, m2 = piece_moments(values[a:b], lay)
        mm = piece_means(values[a:b] ** 2, lay)
        pieces += [(s, n, [(m[i], m2[i]), (mm[i], None)]) for i, (s, n) in enumerate(pcs)]
    return combine_pieces(pieces)


def test_item9_dyadic_pieces_tile_and_are_aligned():
    for a, b in [(0, 1), (0, 50), (50, 100), (3, 17), (7, 8)]:
        pcs = dyadic_pieces(a, b)
        assert pcs[0][0] == a and sum(n for _, n in pcs) == b - a
        assert all(s % n == 0 and n & (n - 1) == 0 for s, n in pcs)
    assert dyadic_pieces(0, 100) == [(0, 64), (64, 32), (96, 4)]


@pytest.mark.parametrize("n", [1, 2, 7, 64, 101])
def test_item9_moments_bit_identical_for_any_grouping_and_order(n):
    rng = np.random.default_rng(n)
    values = rng.standard_normal((n, 3, 4)) * 10.0 ** rng.integers(-8, 8, size=(1, 3, 4)) + 3.0
    ref_n, ref = _reduce(values, [(0, n)], [0])
    assert ref_n == n
    assert np.allclose(ref[0][0], values.mean(axis=0), rtol=1e-14, atol=0)
    m2 = ((values - values.mean(axis=0)) ** 2).sum(axis=0)  # two-pass: cancellation near 3 + 1e-8 noise
    assert np.all(np.abs(ref[0][1] - m2) <= 1e-12 * m2 + 1e-14 * n * (values**2).max(axis=0))
    assert np.allclose(ref[1][0], (values**2).mean(axis=0), rtol=1e-14, atol=0)
    for _ in range(6):
        blocks = _split(n, rng) if n > 1 else [(0, 1)]
        got_n, got = _reduce(values, blocks, rng.permutation(len(blocks)))
        assert got_n == n
        for (a, a2), (b, b2) in zip(got, ref, strict=True):
            assert np.array_equal(a, b)
            assert (a2 is None and b2 is None) or np.array_equal(a2, b2)


def test_item9_missing_runs_are_an_error():
    v = np.ones((4, 2))
    m, m2 = piece_moments(v, [(0, 4)])
    with pytest.raises(ValueError, match="missing"):
        combine_pieces([(4, 4, [(m[0], m2[0])])])
