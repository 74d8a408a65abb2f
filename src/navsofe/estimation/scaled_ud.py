"""Scaled U-D factors for single-precision filters: the factors of P' = S^-1 P S^-1.

With S = diag(s), P = U D U^T gives P' = U' D' U'^T with U' = S^-1 U S (still unit upper
triangular) and D' = S^-2 D. Taking s_j a power of two near sigma_j (so that the scaling itself
is exact in binary floating point), the carried factors are those of a matrix of order-one
variances: U'_ij is a regression coefficient between *normalised* states, bounded by their
correlation and conditioning, instead of one between states whose units differ by 10^10 (rad
beside m) that grows as a decaying Markov state's variance vanishes. The filter equations are
unchanged in the scaled states x' = S^-1 x: Phi' = S^-1 Phi S, Qd' = S^-1 Qd S^-1, h' = h S,
the same r; sigma_j = s_j sigma'_j, and innovation variances (h P h^T + r) are invariant.
This is how a float32 U-D filter keeps its factors in range over the 10-hour ln93-static-nav
(seed §4.4.3: U-D factors chosen because they survive single precision).
"""

from __future__ import annotations

import numpy as np

__all__ = ["power_of_two_scale", "scale_ud_tables"]

#: the scale factors stay within 2^-EXP_LIMIT .. 2^EXP_LIMIT
EXP_LIMIT = 100


def power_of_two_scale(variances: np.ndarray) -> np.ndarray:
    """s_j = 2^round(log2 sqrt(P_jj)) (1 where the variance is zero or not finite), float64.

    Parameters
    ----------
    variances : ndarray, shape (n,)
        The diagonal of P.

    Returns
    -------
    ndarray, shape (n,)
        Powers of two, clipped to 2^±EXP_LIMIT.
    """
    v = np.asarray(variances, dtype=float)
    ok = np.isfinite(v) & (v > 0)
    e = np.zeros(v.shape)
    e[ok] = np.clip(np.round(0.5 * np.log2(v[ok])), -EXP_LIMIT, EXP_LIMIT)
    return np.ldexp(1.0, e.astype(int))


def scale_ud_tables(tables: tuple, s: np.ndarray, nc: int, dtype) -> tuple:
    """The compiled U-D kernel's transition tables for the scaled states x' = S^-1 x.

    Parameters
    ----------
    tables : tuple
        ``(phi_cc, phi_drv, drv, lam, ilam, S, G, g, nS)`` in kernel order (see
        :mod:`navsofe.estimation.compiled_covariance`).
    s : ndarray, shape (n,)
        Scale factors in kernel order (C states first).
    nc : int
        Number of coupled states.
    dtype : type
        The filter's precision.

    Returns
    -------
    tuple
        The same tables for Phi' = S^-1 Phi S and Qd' = S^-1 Qd S^-1 (diagonal transitions
        ``lam`` are unchanged; the noise factors become G' = S^-1 G S, g' = g / s^2 on their
        support).
    """
    phi_cc, phi_drv, drv, lam, ilam, S, G, g, nS = tables
    sc, sd = s[:nc], s[nc:]
    phi_cc = (phi_cc.astype(float) * (sc[None, None, :] / sc[None, :, None])).astype(dtype)
    if phi_drv.size:
        sdrv = sd[drv] if sd.size else np.ones(drv.shape)
        phi_drv = (phi_drv.astype(float) * sdrv[:, None, :] / sc[None, :, None]).astype(dtype)
    ss = s[S]  # (K, ns); padding entries carry G = g = 0
    G = (G.astype(float) * ss[:, None, :] / ss[:, :, None]).astype(dtype)
    g = (g.astype(float) / ss**2).astype(dtype)
    return phi_cc, phi_drv, drv, lam, ilam, S, G, g, nS
