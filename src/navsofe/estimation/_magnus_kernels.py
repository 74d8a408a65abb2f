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


def _lin_py(W, dst, w1, i1, w2, i2, w3, i3):  # pragma: no cover - compiled
    """Element dst = w1 x_i1 + w2 x_i2 (+ w3 x_i3 when i3 >= 0), summed in that order (the
    elements are the rows of W, flat: :func:`_layout`)."""
    for j in range(W.shape[1]):
        v = w1 * W[i1, j] + w2 * W[i2, j]
        if i3 >= 0:
            v += w3 * W[i3, j]
        W[dst, j] = v


def _bracket_py(W, dst, x, y, c, nd, noisy, acc):  # pragma: no cover - compiled
    """Element dst = [N_x, N_y] (module docstring) of the flat rows of W (:func:`_layout`);
    ``acc`` (c, c) is scratch. The products run over the rows of A_x and A_y skipping their
    zeros (A = F_cc is sparse)."""
    nn = noisy.shape[0]
    oB = c * c
    ol = oB + c * nd
    oQ = ol + nd
    oC = oQ + c * c
    oq = oC + c * nn
    Ax, Ay, Ad = W[x, 0:oB].reshape((c, c)), W[y, 0:oB].reshape((c, c)), W[dst, 0:oB].reshape((c, c))
    Bx, By, Bd = W[x, oB:ol].reshape((c, nd)), W[y, oB:ol].reshape((c, nd)), W[dst, oB:ol].reshape((c, nd))
    lx, ly, ld = W[x, ol:oQ], W[y, ol:oQ], W[dst, ol:oQ]
    Qx, Qy, Qd = W[x, oQ:oC].reshape((c, c)), W[y, oQ:oC].reshape((c, c)), W[dst, oQ:oC].reshape((c, c))
    Cx, Cy, Cd = W[x, oC:oq].reshape((c, nn)), W[y, oC:oq].reshape((c, nn)), W[dst, oC:oq].reshape((c, nn))
    qx, qy, qd = W[x, oq:oq + nn], W[y, oq:oq + nn], W[dst, oq:oq + nn]
    for i in range(c):
        for j in range(c):
            Ad[i, j] = 0.0
            acc[i, j] = 0.0
        for j in range(nd):
            Bd[i, j] = Bx[i, j] * ly[j] - By[i, j] * lx[j]
        for a in range(nn):
            g = noisy[a]
            Cd[i, a] = Bx[i, g] * qy[a] + Cy[i, a] * lx[g] - By[i, g] * qx[a] - Cx[i, a] * ly[g]
        # A_x (A_y, B_y, Q_y, C_y) - A_y (A_x, B_x, Q_x, C_x), row i
        for p in range(c):
            u = Ax[i, p]
            v = Ay[i, p]
            if u != 0.0:
                for j in range(c):
                    Ad[i, j] += u * Ay[p, j]
                    acc[i, j] += u * Qy[p, j]
                for j in range(nd):
                    Bd[i, j] += u * By[p, j]
                for a in range(nn):
                    Cd[i, a] += u * Cy[p, a]
            if v != 0.0:
                for j in range(c):
                    Ad[i, j] -= v * Ax[p, j]
                    acc[i, j] -= v * Qx[p, j]
                for j in range(nd):
                    Bd[i, j] -= v * Bx[p, j]
                for a in range(nn):
                    Cd[i, a] -= v * Cx[p, a]
        # + B_x C_y^T - B_y C_x^T (noisy columns of B)
        for a in range(nn):
            u = Bx[i, noisy[a]]
            v = By[i, noisy[a]]
            if u != 0.0 or v != 0.0:
                for j in range(c):
                    acc[i, j] += u * Cy[j, a] - v * Cx[j, a]
    for i in range(c):
        for j in range(c):
            Qd[i, j] = acc[i, j] + acc[j, i]
    for j in range(nd):
        ld[j] = 0.0
    for a in range(nn):
        g = noisy[a]
        qd[a] = 2.0 * (lx[g] * qy[a] - ly[g] * qx[a])


def _layout_py(c, nd, nn):  # pragma: no cover - compiled
    """Offsets (7,) of A (c, c), B (c, nd), l (nd), Q (c, c), C (c, nn), q (nn) in a flat work
    element; the last is its length."""
    o = np.zeros(7, dtype=np.int64)
    sizes = (c * c, c * nd, nd, c * c, c * nn, nn)
    for i in range(6):
        o[i + 1] = o[i] + sizes[i]
    return o


_lin = jit(_lin_py)
_bracket = jit(_bracket_py)
_layout = jit(_layout_py)


def _magnus6_kernel_py(A, B, l, Q, q, kidx, h, noisy, ops, wts, oA, oB, ol, oQ, oC, oq):  # pragma: no cover
    """Omega / h of the steps ``kidx`` (module docstring) from the nodes A (3, K, c, c), B (3, K,
    c, nd), l (3, K, nd), Q (3, K, c, c), q (3, K, nd) (node-major, as the model was evaluated);
    the outputs' row kk is step kidx[kk], with C and q on every driver (zero off the noisy
    ones). The work elements are flat rows of W (:func:`_layout`)."""
    c, nd = B.shape[2], B.shape[3]
    nn = noisy.shape[0]
    o = _layout(c, nd, nn)
    W = np.zeros((11, o[6]))
    acc = np.zeros((c, c))
    for kk in range(kidx.shape[0]):
        k = kidx[kk]
        hk = h[kk]
        for n in range(3):  # a_n = h N(t + c_n h); the nodes' C-D noise block is zero
            for i in range(c):
                for j in range(c):
                    W[n, o[0] + i * c + j] = hk * A[n, k, i, j]
                    W[n, o[3] + i * c + j] = hk * Q[n, k, i, j]
                for j in range(nd):
                    W[n, o[1] + i * nd + j] = hk * B[n, k, i, j]
                for a in range(nn):
                    W[n, o[4] + i * nn + a] = 0.0
            for j in range(nd):
                W[n, o[2] + j] = hk * l[n, k, j]
            for a in range(nn):
                W[n, o[5] + a] = hk * q[n, k, noisy[a]]
        for p in range(ops.shape[0]):  # the program (_PROGRAM): one call site of each helper
            if ops[p, 0] == 0:
                _lin(W, ops[p, 1], wts[p, 0], ops[p, 2], wts[p, 1], ops[p, 3], wts[p, 2], ops[p, 4])
            else:
                _bracket(W, ops[p, 1], ops[p, 2], ops[p, 3], c, nd, noisy, acc)
        w = 1.0 / hk
        for i in range(c):
            for j in range(c):
                oA[kk, i, j] = w * W[_OM, o[0] + i * c + j]
                oQ[kk, i, j] = w * W[_OM, o[3] + i * c + j]
            for j in range(nd):
                oB[kk, i, j] = w * W[_OM, o[1] + i * nd + j]
                oC[kk, i, j] = 0.0
            for a in range(nn):
                oC[kk, i, noisy[a]] = w * W[_OM, o[4] + i * nn + a]
        for j in range(nd):
            ol[kk, j] = w * W[_OM, o[2] + j]
            oq[kk, j] = 0.0
        for a in range(nn):
            oq[kk, noisy[a]] = w * W[_OM, o[5] + a]


_magnus6_kernel = jit(_magnus6_kernel_py)

_R15 = np.sqrt(15.0) / 3.0
#: Omega from a1, a2, a3 as a list of operations (kind, dst, i1, i2, i3; weights): kind 0 the
#: combination w1 x_i1 + w2 x_i2 (+ w3 x_i3 when i3 >= 0), kind 1 the commutator [x_i1, x_i2]
#: (module docstring; one call site of each helper keeps the compiled kernel small)
_PROGRAM = (
    (0, _AL2, _A3, _A1, -1, _R15, -_R15, 0.0),  # alpha2 = sqrt(15)/3 (a3 - a1)
    (0, _AL3, _A3, _A2, _A1, 10.0 / 3.0, -20.0 / 3.0, 10.0 / 3.0),  # alpha3 = 10/3 (a3 - 2 a2 + a1)
    (1, _C1, _A2, _AL2, -1, 0.0, 0.0, 0.0),  # C1 = [alpha1, alpha2], alpha1 = a2
    (0, _T, _AL3, _C1, -1, 2.0, 1.0, 0.0),  # 2 alpha3 + C1
    (1, _C2, _A2, _T, -1, 0.0, 0.0, 0.0),
    (0, _C2, _C2, _C2, -1, -1.0 / 60.0, 0.0, 0.0),  # C2 = -1/60 [alpha1, 2 alpha3 + C1]
    (0, _X, _A2, _AL3, _C1, -20.0, -1.0, 1.0),  # X = -20 alpha1 - alpha3 + C1
    (0, _Y, _AL2, _C2, -1, 1.0, 1.0, 0.0),  # Y = alpha2 + C2
    (1, _T, _X, _Y, -1, 0.0, 0.0, 0.0),
    (0, _OM, _A2, _AL3, _T, 1.0, 1.0 / 12.0, 1.0 / 240.0),  # Omega = alpha1 + alpha3/12 + [X, Y]/240
)
_OPS = np.array([p[:5] for p in _PROGRAM], dtype=np.int64)
_WTS = np.array([p[5:] for p in _PROGRAM], dtype=float)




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
    noisy = np.asarray(noisy, dtype=np.int64)
    K, c, nd = nodes[0][1].shape
    A, B, l, Q, q = (_node_major([n[i] for n in nodes]) for i in range(5))
    out = (np.empty((K, c, c)), np.empty((K, c, nd)), np.empty((K, nd)), np.empty((K, c, c)),
           np.empty((K, c, nd)), np.empty((K, nd)))
    run_split(_magnus6_kernel, K, (np.arange(K, dtype=np.int64), np.ascontiguousarray(h, dtype=float)),
              (A, B, l, Q, q, noisy, _OPS, _WTS), out,
              lambda st, sh, ou: (*sh[:5], *st, *sh[5:], *ou))  # the steps are independent: chunks in threads
    return out


def _node_major(parts: list) -> np.ndarray:
    """The three nodes' arrays (K, ...) as one (3, K, ...) array: a view where they are
    consecutive slices of one C-contiguous evaluation (as :meth:`PlannedDiscretizer._effective_batch`
    makes them), else stacked."""
    base = parts[0].base
    K = parts[0].shape[0]
    if (base is not None and base.flags.c_contiguous and all(p.base is base for p in parts)
            and base.shape[0] == 3 * K and base.shape[1:] == parts[0].shape[1:]
            and all(p.__array_interface__["data"][0] == base[j * K:].__array_interface__["data"][0]
                    for j, p in enumerate(parts))):
        return base.reshape((3,) + parts[0].shape)
    return np.ascontiguousarray(np.stack(parts))
