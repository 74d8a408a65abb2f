"""Two consecutive steps as one: Phi and Qd of a step made of sub-steps, in block form.

For x_(k+1) = Phi_1 x_k + w_1 followed by x_(k+2) = Phi_2 x_(k+1) + w_2 (independent noises),

    Phi = Phi_2 Phi_1,   Qd = Phi_2 Qd_1 Phi_2^T + Qd_2          (seed eq 2.25 twice).

In the engine's internal order [C, D] (:class:`~navsofe.estimation.discretize.Structure`),
Phi_i = [[P_i, C_i], [0, diag(l_i)]] and Qd_i = [[Q_i, S_i], [S_i^T, diag(d_i)]], so

    P = P_2 P_1,  C = P_2 C_1 + C_2 diag(l_1),  l = l_2 l_1,
    W_cc = P_2 Q_1 + C_2 S_1^T,  W_cd = P_2 S_1 + C_2 diag(d_1),
    Q = W_cc P_2^T + W_cd C_2^T + Q_2,  S = W_cd diag(l_2) + S_2,  d = l_2^2 d_1 + d_2,

every array stacked over K steps (numpy matmul on the stacks). Used by the sub-stepped Magnus
rule (:class:`~navsofe.estimation.batch_discretize.PlannedDiscretizer`, ``"magnus6x3"``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["compose_blocks"]


def compose_blocks(first: tuple, second: tuple) -> tuple:
    """The block transition of ``first`` then ``second`` (see the module docstring).

    Parameters
    ----------
    first, second : tuple
        (phi_cc (K, c, c), phi_cd (K, c, nd), lam (K, nd), qd_cc (K, c, c), qd_cd (K, c, nd),
        qd_dd (K, nd)) of K steps each, internal order (states' units).

    Returns
    -------
    tuple
        The same six arrays for the K combined steps.
    """
    P1, C1, l1, Q1, S1, d1 = first
    P2, C2, l2, Q2, S2, d2 = second
    P = P2 @ P1
    C = P2 @ C1 + C2 * l1[:, None, :]
    Wcc = P2 @ Q1 + C2 @ np.swapaxes(S1, 1, 2)
    Wcd = P2 @ S1 + C2 * d1[:, None, :]
    Q = Wcc @ np.swapaxes(P2, 1, 2) + Wcd @ np.swapaxes(C2, 1, 2) + Q2
    Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
    S = Wcd * l2[:, None, :] + S2
    return P, C, l2 * l1, Q, S, l2 * l2 * d1 + d2
