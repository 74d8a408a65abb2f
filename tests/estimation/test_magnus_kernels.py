"""The compiled sixth-order Magnus effective model (:mod:`navsofe.estimation._magnus_kernels`)
against the NumPy form (:func:`navsofe.estimation.batch_discretize.magnus6_blocks`)."""

import numpy as np

from navsofe.estimation._magnus_kernels import magnus6_effective
from navsofe.estimation.batch_discretize import magnus6_blocks


def test_compiled_magnus6_equals_the_numpy_form(rng):
    """Random structured nodes (some drivers noisy, one noisy driver driving nothing, others
    quiet): every block of the effective model to 1e-13 of its size."""
    K, c, nd = 4, 5, 6
    h = np.array([1.0, 0.5, 1.0 / 3.0, 2.0])
    nodes = []
    for _ in range(3):
        A = rng.standard_normal((K, c, c))
        B = rng.standard_normal((K, c, nd))
        B[:, :, 5] = 0.0
        l = -np.abs(rng.standard_normal((K, nd)))
        Y = rng.standard_normal((K, c, c))
        Q = Y @ np.swapaxes(Y, 1, 2)
        q = np.abs(rng.standard_normal((K, nd)))
        q[:, [1, 3]] = 0.0
        nodes.append((A, B, l, Q, q))
    noisy = np.flatnonzero(np.any([np.any(n[4] != 0, axis=0) for n in nodes], axis=0))
    ref = magnus6_blocks([(A, B, l, Q, np.zeros((K, c, nd)), q) for A, B, l, Q, q in nodes], h, compiled=False)
    got = magnus6_effective(nodes, h, noisy)
    for x, y in zip(got, ref, strict=True):
        assert x.shape == y.shape
        assert np.allclose(x, y, rtol=0, atol=1e-13 * max(np.abs(y).max(), 1.0))
    assert np.all(got[4][:, :, [1, 3]] == 0) and np.all(got[5][:, [1, 3]] == 0)
