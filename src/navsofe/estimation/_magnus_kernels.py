"""The sixth-order Magnus step's effective model, compiled: many steps at once.

The same formulas as :func:`navsofe.estimation.batch_discretize.magnus6_blocks` (Blanes,
Casas & Ros 2000; docs/engine.md, "The rule in time"), one step at a time in plain loops
instead of NumPy products on stacks of small matrices. The elements of the algebra
N = [[F, Q], [0, -F^T]] are held in internal-order blocks (A = F_cc, B = F_cd, l = diag F_dd,
Q = Qc_cc, C = Qc_cd on the noisy drivers' columns, q = diag Qc_dd on them), and their
commutator is

    [N_x, N_y] = (A_x A_y - A_y A_x,  A_x B_y + B_x diag(l_y) - A_y B_x - B_y diag(l_x),  0,
                  a + a^T,  A_x C_y + B_x diag(q_y) + C_y diag(l_x) - (x <-> y),
                  2 (l_x q_y - l_y q_x)),
    a = A_x Q_y + B_x C_y^T - A_y Q_x - B_y C_x^T      (noisy columns of B and l in a, C, q).

With a_i = h N(t + c_i h) at the three Gauss points: alpha1 = a2, alpha2 = sqrt(15)/3 (a3 - a1),
alpha3 = 10/3 (a3 - 2 a2 + a1), C1 = [alpha1, alpha2], C2 = -1/60 [alpha1, 2 alpha3 + C1],
Omega = alpha1 + alpha3/12 + 1/240 [-20 alpha1 - alpha3 + C1, alpha2 + C2], and the effective
model is Omega / h. The linear combinations are summed in the NumPy form's order, so the two
agree to rounding (tests/estimation/test_magnus_kernels.py: 1e-13 relative).
"""

from __future__ import annotations

import numpy as np

from navsofe._numba import jit
from navsofe.estimation.kernel_threads import run_split

__all__ = ["magnus6_effective"]

# indices of the work elements
_A1, _A2, _A3, _AL2, _AL3, _C1, _T, _C2, _X, _Y, _OM = range(11)


def _lin_py(WA, WB, Wl, WQ, WC, Wq, dst, w1, i1, w2, i2, w3, i3):  # pragma: no cover - compiled
    """Element dst = w1 x_i1 + w2 x_i2 (+ w3 x_i3 when i3 >= 0), summed in that order."""
    c, nd = WB.shape[1], WB.shape[2]
    nn = WC.shape[2]
    for i in range(c):
        for j in range(c):
            v = w1 * WA[i1, i, j] + w2 * WA[i2, i, j]
            u = w1 * WQ[i1, i, j] + w2 * WQ[i2, i, j]
            if i3 >= 0:
                v += w3 * WA[i3, i, j]
                u += w3 * WQ[i3, i, j]
            WA[dst, i, j] = v
            WQ[dst, i, j] = u
        for j in range(nd):
            v = w1 * WB[i1, i, j] + w2 * WB[i2, i, j]
            if i3 >= 0:
                v += w3 * WB[i3, i, j]
            WB[dst, i, j] = v
        for j in range(nn):
            v = w1 * WC[i1, i, j] + w2 * WC[i2, i, j]
            if i3 >= 0:
                v += w3 * WC[i3, i, j]
            WC[dst, i, j] = v
    for j in range(nd):
        v = w1 * Wl[i1, j] + w2 * Wl[i2, j]
        if i3 >= 0:
            v += w3 * Wl[i3, j]
        Wl[dst, j] = v
    for j in range(nn):
        v = w1 * Wq[i1, j] + w2 * Wq[i2, j]
        if i3 >= 0:
            v += w3 * Wq[i3, j]
        Wq[dst, j] = v


def _bracket_py(WA, WB, Wl, WQ, WC, Wq, dst, x, y, noisy, acc):  # pragma: no cover - compiled
    """Element dst = [N_x, N_y] (module docstring); ``acc`` (c, c) is scratch. The products
    run over the rows of A_x and A_y skipping their zeros (A = F_cc is sparse)."""
    c, nd = WB.shape[1], WB.shape[2]
    nn = WC.shape[2]
    for i in range(c):
        for j in range(c):
            WA[dst, i, j] = 0.0
            acc[i, j] = 0.0
        for j in range(nd):
            WB[dst, i, j] = WB[x, i, j] * Wl[y, j] - WB[y, i, j] * Wl[x, j]
        for a in range(nn):
            g = noisy[a]
            WC[dst, i, a] = (WB[x, i, g] * Wq[y, a] + WC[y, i, a] * Wl[x, g]
                             - WB[y, i, g] * Wq[x, a] - WC[x, i, a] * Wl[y, g])
        # A_x (A_y, B_y, Q_y, C_y) - A_y (A_x, B_x, Q_x, C_x), row i
        for p in range(c):
            u = WA[x, i, p]
            v = WA[y, i, p]
            if u != 0.0:
                for j in range(c):
                    WA[dst, i, j] += u * WA[y, p, j]
                    acc[i, j] += u * WQ[y, p, j]
                for j in range(nd):
                    WB[dst, i, j] += u * WB[y, p, j]
                for a in range(nn):
                    WC[dst, i, a] += u * WC[y, p, a]
            if v != 0.0:
                for j in range(c):
                    WA[dst, i, j] -= v * WA[x, p, j]
                    acc[i, j] -= v * WQ[x, p, j]
                for j in range(nd):
                    WB[dst, i, j] -= v * WB[x, p, j]
                for a in range(nn):
                    WC[dst, i, a] -= v * WC[x, p, a]
        # + B_x C_y^T - B_y C_x^T (noisy columns of B)
        for a in range(nn):
            g = noisy[a]
            u = WB[x, i, g]
            v = WB[y, i, g]
            if u != 0.0 or v != 0.0:
                for j in range(c):
                    acc[i, j] += u * WC[y, j, a] - v * WC[x, j, a]
    for i in range(c):
        for j in range(c):
            WQ[dst, i, j] = acc[i, j] + acc[j, i]
    for j in range(nd):
        Wl[dst, j] = 0.0
    for a in range(nn):
        g = noisy[a]
        Wq[dst, a] = 2.0 * (Wl[x, g] * Wq[y, a] - Wl[y, g] * Wq[x, a])


_lin = jit(_lin_py)
_bracket = jit(_bracket_py)


def _magnus6_kernel_py(A, B, l, Q, q, h, noisy, oA, oB, ol, oQ, oC, oq):  # pragma: no cover - compiled
    """Omega / h of each step (module docstring): nodes stacked on axis 1 of the inputs
    (A (K, 3, c, c), B (K, 3, c, nd), l (K, 3, nd), Q (K, 3, c, c), q (K, 3, nd)); outputs
    (K, ...) with C and q on every driver (zero off the noisy ones)."""
    K, c, nd = B.shape[0], B.shape[2], B.shape[3]
    nn = noisy.shape[0]
    ne = 11
    WA = np.zeros((ne, c, c))
    WB = np.zeros((ne, c, nd))
    Wl = np.zeros((ne, nd))
    WQ = np.zeros((ne, c, c))
    WC = np.zeros((ne, c, nn))
    Wq = np.zeros((ne, nn))
    acc = np.zeros((c, c))
    r15 = np.sqrt(15.0) / 3.0
    for k in range(K):
        hk = h[k]
        for n in range(3):  # a_n = h N(t + c_n h); the nodes' Qc_cd is zero
            for i in range(c):
                for j in range(c):
                    WA[n, i, j] = hk * A[k, n, i, j]
                    WQ[n, i, j] = hk * Q[k, n, i, j]
                for j in range(nd):
                    WB[n, i, j] = hk * B[k, n, i, j]
                for a in range(nn):
                    WC[n, i, a] = 0.0
            for j in range(nd):
                Wl[n, j] = hk * l[k, n, j]
            for a in range(nn):
                Wq[n, a] = hk * q[k, n, noisy[a]]
        # alpha1 = a2; alpha2, alpha3; C1 = [alpha1, alpha2]
        _lin(WA, WB, Wl, WQ, WC, Wq, _AL2, r15, _A3, -r15, _A1, 0.0, -1)
        _lin(WA, WB, Wl, WQ, WC, Wq, _AL3, 10.0 / 3.0, _A3, -20.0 / 3.0, _A2, 10.0 / 3.0, _A1)
        _bracket(WA, WB, Wl, WQ, WC, Wq, _C1, _A2, _AL2, noisy, acc)
        # C2 = -1/60 [alpha1, 2 alpha3 + C1]
        _lin(WA, WB, Wl, WQ, WC, Wq, _T, 2.0, _AL3, 1.0, _C1, 0.0, -1)
        _bracket(WA, WB, Wl, WQ, WC, Wq, _C2, _A2, _T, noisy, acc)
        _lin(WA, WB, Wl, WQ, WC, Wq, _C2, -1.0 / 60.0, _C2, 0.0, _C2, 0.0, -1)
        # X = -20 alpha1 - alpha3 + C1, Y = alpha2 + C2; Omega = alpha1 + alpha3/12 + [X, Y]/240
        _lin(WA, WB, Wl, WQ, WC, Wq, _X, -20.0, _A2, -1.0, _AL3, 1.0, _C1)
        _lin(WA, WB, Wl, WQ, WC, Wq, _Y, 1.0, _AL2, 1.0, _C2, 0.0, -1)
        _bracket(WA, WB, Wl, WQ, WC, Wq, _T, _X, _Y, noisy, acc)
        _lin(WA, WB, Wl, WQ, WC, Wq, _OM, 1.0, _A2, 1.0 / 12.0, _AL3, 1.0 / 240.0, _T)
        w = 1.0 / hk
        for i in range(c):
            for j in range(c):
                oA[k, i, j] = w * WA[_OM, i, j]
                oQ[k, i, j] = w * WQ[_OM, i, j]
            for j in range(nd):
                oB[k, i, j] = w * WB[_OM, i, j]
                oC[k, i, j] = 0.0
            for a in range(nn):
                oC[k, i, noisy[a]] = w * WC[_OM, i, a]
        for j in range(nd):
            ol[k, j] = w * Wl[_OM, j]
            oq[k, j] = 0.0
        for a in range(nn):
            oq[k, noisy[a]] = w * Wq[_OM, a]


_magnus6_kernel = jit(_magnus6_kernel_py)


def magnus6_effective(nodes, h: np.ndarray, noisy: np.ndarray) -> tuple:
    """The sixth-order Magnus step's effective model of K steps (module docstring).

    Parameters
    ----------
    nodes : sequence of three tuples
        (A (K, c, c), B (K, c, nd), l (K, nd), Qcc (K, c, c), q (K, nd)) at the three Gauss
        points (:func:`~navsofe.estimation.batch_discretize.blocks_from_entries`; the model's
        own Qc has no C-D block).
    h : ndarray, shape (K,)
        Step lengths [s].
    noisy : ndarray of int
        The drivers whose Qc is nonzero at some node (the others' noise blocks stay zero).

    Returns
    -------
    tuple
        (A, B, l, Qcc, Qcd, q) of the effective model, as
        :func:`~navsofe.estimation.batch_discretize.magnus6_blocks` gives them.
    """
    A, B, l, Q, q = (np.ascontiguousarray(np.stack(x, axis=1)) for x in zip(*nodes, strict=True))
    K, c, nd = B.shape[0], B.shape[2], B.shape[3]
    out = (np.empty((K, c, c)), np.empty((K, c, nd)), np.empty((K, nd)), np.empty((K, c, c)),
           np.empty((K, c, nd)), np.empty((K, nd)))
    stacked = (A, B, l, Q, q, np.ascontiguousarray(h, dtype=float))
    run_split(_magnus6_kernel, K, stacked, (np.asarray(noisy, dtype=np.int64),), out,
              lambda st, sh, o: (*st, *sh, *o))  # the steps are independent: chunks in threads
    return out
