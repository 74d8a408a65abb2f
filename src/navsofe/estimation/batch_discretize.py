"""Discretisation of many steps at once: Phi and Qd of a time-varying model, compiled.

The same quantities as :func:`navsofe.estimation.discretize.discretize` (the Van Loan
reference, one ``scipy.linalg.expm`` per step), for a stack of K steps (a trajectory's steps,
or one step of K Monte Carlo runs each with its own F) in one compiled call. The states are in
the engine's internal order [C, D] (:class:`~navsofe.estimation.discretize.Structure`):

    F = [[A, B], [0, diag(l)]],   Qc = [[Qcc, 0], [0, diag(q)]].

Method (docs/engine.md, "Time-varying models"), per step of length h:

1. Balance A by a diagonal similarity D of powers of two (A' = D^-1 A D, exact in floating
   point; Parlett & Reinsch): the INS error states mix m, m/s and rad, so that
   ||A||_1 ~ g = 9.8 /s while the dynamics are Schuler-slow (1e-3 /s) except the vertical
   channel (~1 /s). The noisy drivers (their rows of F are diagonal) are scaled so that
   their columns of F_S are no larger than ||A'||_1.
2. On the subsystem S = C + the noisy drivers (F_S, Q_S), scale the step, h0 = h / 2^s with
   theta = h0 ||F'_S||_1 <= 1/2, and sum the Taylor series
       Phi_S(h0) = sum_k (F_S h0)^k / k!,
       Qd_S(h0) = sum_{k>=1} h0^k / k! Q_k,  Q_1 = Qc_S,  Q_{k+1} = F_S Q_k + Q_k F_S^T
   (Qd' = F Qd + Qd F^T + Qc, Qd(0) = 0), and for each distinct lambda of the noise-free
   drivers Psi(lambda)(h0) = int_0^h0 e^{A (h0 - s)} e^{lambda s} ds
   = h0 sum_k e_k(lambda h0) (A h0)^k, e_k(z) = sum_j z^j / (k + j + 1)! (scalar weights on the
   same powers of A as Phi_cc).
   The sums stop at the first m with (2 theta)^m / (m + 1)! <= 2^-56 (below the unit round-off),
   or earlier when the rest is bounded below 2^-56 relative to the sum a posteriori:
   ||X_(m+j)||_1 <= ||X_m||_1 rho^j with rho = theta / (m + 1) for Phi, and for Qd with
   rho = h0 (||F_S||_1 + ||F_S||_inf) / (m + 1) (||F Y + Y F^T||_1 <= (||F||_1 + ||F||_inf) ||Y||_1
   for a symmetric Y). Every product is taken in blocks: the noisy drivers' rows of F_S are
   diagonal, so Phi_S = [[P_cc, P_cn], [0, diag(p_n)]] and Qd_S has a diagonal driver block.
3. Double s times: Qd(2h) = Phi(h) Qd(h) Phi(h)^T + Qd(h), Psi(2h) = (Phi_cc(h) + e^{lambda h} I)
   Psi(h), Phi(2h) = Phi(h)^2.
4. Undo the balancing, and Phi_cd[:, j] = Psi(l_j) B[:, j] for the noise-free drivers.

Taylor sums and products only add products of entries of F, so an entry that is zero by
structure (no path in F, ``discretize.reachability``) comes out exactly zero, as the reference
enforces with a mask. The truncation error of step 2 is below the round-off for the norm-wise
bounds ||Q_k|| <= (2 ||F||)^(k-1) ||Qc||, ||F^k|| <= ||F||^k; the doubling adds the round-off
of s products. The tests compare with :func:`~navsofe.estimation.discretize.van_loan` (1e-12
relative) on random structured models and on the LN-93 F along a flight.

Without numba (``NAVSOFE_NO_NUMBA=1``) :func:`discretize_batch` runs the reference per step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navsofe._numba import HAVE_NUMBA, jit
from navsofe.estimation.compose import compose_blocks
from navsofe.estimation.discretize import Structure, Transition, discretize
from navsofe.estimation.kernel_threads import prefetch_pool, run_split

#: Taylor truncation target (relative, norm-wise): 2^-56, below the double round-off 2^-53
_TOL = 2.0**-56
#: largest scaled norm ||F_S h0||_1 the Taylor sums are taken at
_THETA = 0.5


@dataclass
class TransitionBatch:
    """Phi and Qd of K steps in internal order and block form (stacked
    :class:`~navsofe.estimation.discretize.Transition` arrays).

    Parameters
    ----------
    nc : int
        Number of coupled states.
    phi_cc : ndarray, shape (K, nc, nc)
    phi_cd : ndarray, shape (K, nc, nd)
    lam : ndarray, shape (K, nd)
        exp(lambda h) of the diagonal states.
    qd_cc, qd_cd : ndarray, shapes (K, nc, nc), (K, nc, nd)
        Blocks of Qd (states' units squared).
    qd_dd : ndarray, shape (K, nd)
        Diagonal of Qd_dd.
    """

    nc: int
    phi_cc: np.ndarray
    phi_cd: np.ndarray
    lam: np.ndarray
    qd_cc: np.ndarray
    qd_cd: np.ndarray
    qd_dd: np.ndarray

    def __len__(self) -> int:
        return self.lam.shape[0] if self.lam.ndim == 2 else self.phi_cc.shape[0]

    def transition(self, i: int) -> Transition:
        """Step i as a :class:`~navsofe.estimation.discretize.Transition`."""
        return Transition(self.nc, self.phi_cc[i], self.phi_cd[i], self.lam[i], self.qd_cc[i],
                          self.qd_cd[i], self.qd_dd[i])

    def transitions(self) -> list[Transition]:
        """Every step as a :class:`~navsofe.estimation.discretize.Transition` (the same as
        :meth:`transition` of each, their nonzero flags found for the stack at once)."""
        K = len(self)
        has_cd = np.any(self.phi_cd.reshape(K, -1) != 0, axis=1).tolist()
        has_qcd = np.any(self.qd_cd.reshape(K, -1) != 0, axis=1).tolist()
        out = [Transition(self.nc, self.phi_cc[i], self.phi_cd[i], self.lam[i], self.qd_cc[i], self.qd_cd[i],
                          self.qd_dd[i], has_qcd=has_qcd[i], has_cd=has_cd[i]) for i in range(K)]
        for i, tr in enumerate(out):
            tr._row = (self, i)  # where its arrays sit: stack_transitions slices instead of copying
        return out


def stack_transitions(transitions, name: str) -> np.ndarray:
    """``np.array([getattr(tr, name) for tr in transitions])``, the same values, with the runs of
    consecutive steps of one :class:`TransitionBatch` (:meth:`TransitionBatch.transitions`)
    taken as slices of its stacked array rather than gathered one step at a time."""
    parts: list[np.ndarray] = []
    batch, lo, hi = None, 0, 0
    for tr in transitions:
        row = getattr(tr, "_row", None)
        if row is not None and row[0] is batch and row[1] == hi:
            hi += 1
            continue
        if batch is not None:
            parts.append(getattr(batch, name)[lo:hi])
        if row is None:
            batch = None
            parts.append(np.asarray(getattr(tr, name), dtype=float)[None])
        else:
            batch, lo, hi = row[0], row[1], row[1] + 1
    if batch is not None:
        parts.append(getattr(batch, name)[lo:hi])
    if not parts:
        return np.zeros((0,))
    return np.concatenate(parts) if len(parts) > 1 else np.array(parts[0], dtype=float)


def blocks_from_dense(F: np.ndarray, Qc: np.ndarray, structure: Structure):
    """(A, B, l, Qcc, q) of stacked model-ordered F, Qc (K, n, n) in internal order.

    Raises ValueError when a step's F or Qc leaves the structure (an off-diagonal entry in a
    diagonal state's row, or noise correlating a diagonal state).
    """
    o = structure.order
    c = structure.nc
    F = np.asarray(F, dtype=float)
    Qc = np.asarray(Qc, dtype=float)
    oc, od = o[:c], o[c:]
    A = F[:, oc[:, None], oc[None, :]]
    B = F[:, oc[:, None], od[None, :]]
    Fdd = F[:, od[:, None], od[None, :]]
    l = np.ascontiguousarray(np.diagonal(Fdd, axis1=1, axis2=2))
    Qdd = Qc[:, od[:, None], od[None, :]]
    q = np.ascontiguousarray(np.diagonal(Qdd, axis1=1, axis2=2))
    nd = len(od)
    off = ~np.eye(nd, dtype=bool)
    if (np.any(F[:, od[:, None], oc[None, :]] != 0) or np.any(Fdd[:, off] != 0)
            or np.any(Qc[:, od[:, None], oc[None, :]] != 0) or np.any(Qdd[:, off] != 0)):
        raise ValueError("F/Qc couple a diagonal state outside the structure detected at the start; "
                         "declare it with a coupled_states() method on the Dynamics")
    Qcc = Qc[:, oc[:, None], oc[None, :]]
    return (np.ascontiguousarray(A), np.ascontiguousarray(B), l, np.ascontiguousarray(Qcc), q)


def discretize_batch(F: np.ndarray, Qc: np.ndarray, dt, structure: Structure,
                     method: str = "series") -> TransitionBatch:
    """Phi and Qd of K steps (see the module docstring).

    Parameters
    ----------
    F : ndarray, shape (K, n, n)
        Dynamics matrices [1/s], model order (one per step or per run).
    Qc : ndarray, shape (K, n, n) or (n, n)
        Noise spectral densities (states' units squared per second), model order.
    dt : float or ndarray, shape (K,)
        Step lengths [s].
    structure : Structure
        The coupled/diagonal partition every step fits.
    method : {"series", "expm"}
        ``"series"``: the compiled balanced Taylor / doubling kernel; ``"expm"``: the
        reference :func:`~navsofe.estimation.discretize.discretize` per step (also used without
        numba).

    Returns
    -------
    TransitionBatch
        Internal order, block form; equal to the Van Loan reference to rounding.

    References
    ----------
    Van Loan (1978); Moler & Van Loan (2003), "Nineteen dubious ways", method 3 (Taylor series
    with scaling and squaring); seed eqs 2.21–2.25.
    """
    F = np.asarray(F, dtype=float)
    K = F.shape[0]
    Qc = np.asarray(Qc, dtype=float)
    if Qc.ndim == 2:
        Qc = np.broadcast_to(Qc, F.shape)
    h = np.broadcast_to(np.asarray(dt, dtype=float), (K,))
    A, B, l, Qcc, q = blocks_from_dense(F, Qc, structure)
    return discretize_blocks(A, B, l, Qcc, q, h, method=method, F=F, Qc=Qc, structure=structure)


def discretize_blocks(A, B, l, Qcc, q, h, method: str = "series", F=None, Qc=None,
                      structure: Structure | None = None, Qcd=None) -> TransitionBatch:
    """Phi and Qd of K steps from the blocks of F and Qc in internal order.

    Parameters
    ----------
    A : ndarray, shape (K, nc, nc)
        F_cc [1/s].
    B : ndarray, shape (K, nc, nd)
        F_cd [1/s].
    l : ndarray, shape (K, nd)
        Diagonal of F_dd, lambda [1/s].
    Qcc : ndarray, shape (K, nc, nc)
        Qc on the coupled states.
    q : ndarray, shape (K, nd)
        Diagonal of Qc on the diagonal states.
    h : ndarray, shape (K,)
        Step lengths [s].
    method : {"series", "expm"}
        As in :func:`discretize_batch` (``"expm"`` needs ``F``, ``Qc``, ``structure``).
    Qcd : ndarray, shape (K, nc, nd), optional
        Qc between the coupled states and the noisy drivers (the effective noise of a Magnus
        step, :func:`magnus_blocks`, has it; a model's own Qc does not). Zero when omitted.
    """
    K, c = A.shape[0], A.shape[1]
    nd = l.shape[1]
    if method not in ("series", "expm"):
        raise ValueError(f"method must be 'series' or 'expm', got {method!r}")
    # without numba: one exponential per step when the dense model is at hand, else the series
    # kernel as plain Python (its NumPy fallback; slow, but the same numbers)
    if method == "expm" or (not HAVE_NUMBA and F is not None) or c == 0:
        if F is None:
            raise ValueError("the reference method needs the model-ordered F, Qc and structure")
        trs = [discretize(F[i], Qc[i], float(h[i]), structure) for i in range(K)]
        return TransitionBatch(c, np.array([t.phi_cc for t in trs]).reshape(K, c, c),
                               np.array([t.phi_cd for t in trs]).reshape(K, c, nd),
                               np.array([t.lam for t in trs]).reshape(K, nd),
                               np.array([t.qd_cc for t in trs]).reshape(K, c, c),
                               np.array([t.qd_cd for t in trs]).reshape(K, c, nd),
                               np.array([t.qd_dd for t in trs]).reshape(K, nd))
    drives = np.any(B != 0, axis=(0, 1))
    noisy = np.flatnonzero(drives & np.any(q != 0, axis=0)).astype(np.int64)
    quiet = np.flatnonzero(drives & ~np.any(q != 0, axis=0)).astype(np.int64)
    if Qcd is None:
        Qcd = np.zeros((K, c, 0))
        qcd_cols = np.zeros(len(noisy), dtype=np.int64) - 1
    else:
        Qcd = np.asarray(Qcd, dtype=float)
        if np.any(Qcd[:, :, ~np.isin(np.arange(nd), noisy)] != 0):
            raise ValueError("Qcd correlates the coupled states with a diagonal state that drives none "
                             "of them or has no noise of its own")
        qcd_cols = noisy.copy()
    out = TransitionBatch(c, np.empty((K, c, c)), np.zeros((K, c, nd)), np.empty((K, nd)),
                          np.empty((K, c, c)), np.zeros((K, c, nd)), np.empty((K, nd)))
    stacked = (np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(B, dtype=float),
               np.ascontiguousarray(l, dtype=float), np.ascontiguousarray(Qcc, dtype=float),
               np.ascontiguousarray(q, dtype=float), np.array(h, dtype=float), np.ascontiguousarray(Qcd))
    outputs = (out.phi_cc, out.phi_cd, out.lam, out.qd_cc, out.qd_cd, out.qd_dd)
    # the steps are independent: contiguous chunks of them in threads (the same numbers)
    run_split(_series_kernel, K, stacked, (noisy, quiet, qcd_cols), outputs, _series_args)
    return out


def _series_args(stacked, shared, outputs) -> tuple:
    """:func:`_series_kernel_py`'s argument list from the step-stacked inputs, the shared
    driver indices and the outputs (:func:`~navsofe.estimation.kernel_threads.run_split`)."""
    A, B, l, Qcc, q, h, Qcd = stacked
    noisy, quiet, qcd_cols = shared
    return (A, B, l, Qcc, q, h, noisy, quiet, *outputs, _TOL, _THETA, Qcd, qcd_cols)


def _psi_coefficient_py(k, z):  # pragma: no cover - compiled
    """k! e_k(z), e_k(z) = sum_j z^j / (k + j + 1)!: Psi(lambda)(h) = h sum_k e_k(lambda h) (A h)^k."""
    t = 1.0 / (k + 1)
    s = t
    for j in range(1, 80):
        t *= z / (k + j + 1)
        s += t
        if abs(t) <= 1e-18 * abs(s):
            break
    return s


_psi_coefficient = jit(_psi_coefficient_py)


def _norm1_py(Xc, Xn, xn):  # pragma: no cover - compiled
    """||[[Xc, Xn], [0, diag(xn)]]||_1 (largest column sum)."""
    c, nn = Xn.shape
    out = 0.0
    for j in range(Xc.shape[1]):
        s = 0.0
        for i in range(c):
            s += abs(Xc[i, j])
        out = max(out, s)
    for a in range(nn):
        s = abs(xn[a])
        for i in range(c):
            s += abs(Xn[i, a])
        out = max(out, s)
    return out


def _norm1_sym_py(Yc, Yn, yn):  # pragma: no cover - compiled
    """||[[Yc, Yn], [Yn^T, diag(yn)]]||_1 (largest column sum)."""
    c, nn = Yn.shape
    out = 0.0
    for j in range(c):
        s = 0.0
        for i in range(c):
            s += abs(Yc[i, j])
        for a in range(nn):
            s += abs(Yn[j, a])
        out = max(out, s)
    for a in range(nn):
        s = abs(yn[a])
        for i in range(c):
            s += abs(Yn[i, a])
        out = max(out, s)
    return out


_norm1 = jit(_norm1_py)
_norm1_sym = jit(_norm1_sym_py)


def _series_kernel_py(A, B, l, Qcc, q, h, noisy, quiet, phi_cc, phi_cd, lam, qd_cc, qd_cd, qd_dd,
                      tol, theta_max, Qcd, qcd_cols):  # pragma: no cover - compiled
    """Steps 1-4 of the module docstring for each of the K steps (outputs filled in place)."""
    K, c = A.shape[0], A.shape[1]
    nd = l.shape[1]
    nn = noisy.shape[0]
    nq = quiet.shape[0]
    # the blocks of S = C + the noisy drivers: coupled (c x c), coupled-driver (c x nn) and the
    # drivers' diagonal (nn), of F_S, Q_S, the Taylor terms and sums of Phi_S and Qd_S
    cc = np.zeros((8, c, c))
    Ab, Qb, Xc, Pcc, Yc, Dcc, Wc, Zc = cc[0], cc[1], cc[2], cc[3], cc[4], cc[5], cc[6], cc[7]
    cn = np.zeros((7, c, nn))
    Bn, Qn, Xn, Pcn, Yn, Dcn, Wn = cn[0], cn[1], cn[2], cn[3], cn[4], cn[5], cn[6]
    nv = np.zeros((6, nn))
    ln, qn, xn, pn, yn, dn = nv[0], nv[1], nv[2], nv[3], nv[4], nv[5]
    sc = np.ones(c)
    sn = np.ones(max(nn, 1))
    lq = np.zeros(nq)
    grp = np.zeros(nq, dtype=np.int64)
    glam = np.zeros(nq)
    Psi = np.zeros((max(nq, 1), c, c))
    T = np.zeros((c, c))
    col = np.zeros(c)
    isc = np.ones(c)
    for k in range(K):
        hk = h[k]
        # --- 1. balance A by powers of two (Parlett & Reinsch) ---
        for i in range(c):
            sc[i] = 1.0
            isc[i] = 1.0
        for _sweep in range(20):
            done = True
            for i in range(c):
                r = 0.0
                s = 0.0
                for j in range(c):
                    if j != i:
                        r += abs(A[k, i, j]) * sc[j]
                        s += abs(A[k, j, i]) * isc[j]
                # sc are powers of two: scaling the sums is exact, the same as scaling each term
                r *= isc[i]
                s *= sc[i]
                if r == 0.0 or s == 0.0:
                    continue
                f = 1.0
                while s < r / 4.0:
                    f *= 2.0
                    s *= 4.0
                while s >= r * 4.0:
                    f /= 2.0
                    s /= 4.0
                if f != 1.0:
                    sc[i] *= f
                    isc[i] = 1.0 / sc[i]
                    done = False
            if done:
                break
        # a noisy driver's row of F is diagonal: scale it so that its column of B' is no
        # larger than ||A'||_1 (any power of two is an exact similarity)
        na = 0.0
        for j in range(c):
            s = 0.0
            for i in range(c):
                s += abs(A[k, i, j]) * isc[i]
            na = max(na, s * sc[j])
        if na == 0.0:
            na = 1.0
        for a in range(nn):
            s = 0.0
            for i in range(c):
                s += abs(B[k, i, noisy[a]]) * isc[i]
            f = 1.0
            if s > 0.0:
                while s * f > 2.0 * na:
                    f *= 0.5
                while s * f < 0.5 * na:
                    f *= 2.0
            sn[a] = f
        # --- the blocks of F_S, Q_S in balanced coordinates (x' = D^-1 x, D = diag(sc, sn)):
        # F_S = [[Ab, Bn], [0, diag(ln)]], Q_S = [[Qb, Qn], [Qn^T, diag(qn)]] ---
        for i in range(c):
            for j in range(c):
                Ab[i, j] = A[k, i, j] * sc[j] / sc[i]
                Qb[i, j] = Qcc[k, i, j] / (sc[i] * sc[j])
            for a in range(nn):
                Bn[i, a] = B[k, i, noisy[a]] * sn[a] / sc[i]
                Qn[i, a] = Qcd[k, i, qcd_cols[a]] / (sc[i] * sn[a]) if qcd_cols[a] >= 0 else 0.0
        for a in range(nn):
            ln[a] = l[k, noisy[a]]
            qn[a] = q[k, noisy[a]] / (sn[a] * sn[a])
        norm = _norm1(Ab, Bn, ln)  # ||F_S||_1
        for a in range(nq):
            lq[a] = l[k, quiet[a]]
            norm = max(norm, abs(lq[a]))
        ninf = 0.0  # ||F_S||_inf (the drivers' rows: |ln|; the quiet lambdas are in norm)
        for i in range(c):
            s = 0.0
            for j in range(c):
                s += abs(Ab[i, j])
            for a in range(nn):
                s += abs(Bn[i, a])
            ninf = max(ninf, s)
        for a in range(nn):
            ninf = max(ninf, abs(ln[a]))
        theta = norm * hk
        nsq = 0
        while theta > theta_max:
            theta *= 0.5
            nsq += 1
        h0 = hk / 2.0**nsq
        theta2 = h0 * (norm + ninf)
        m = 1
        bound = 2.0 * theta / 2.0
        while bound > tol and m < 40:
            m += 1
            bound *= 2.0 * theta / (m + 1)
        # --- 2. Taylor sums at h0 ---
        # the distinct lambdas of the noise-free drivers
        ng = 0
        for a in range(nq):
            g = -1
            for b in range(ng):
                if glam[b] == lq[a]:
                    g = b
                    break
            if g < 0:
                g = ng
                glam[ng] = lq[a]
                ng += 1
            grp[a] = g
        # Phi_S: X_0 = I, X_j = (h0/j) F_S X_j-1 in blocks [[Xc, Xn], [0, diag(xn)]];
        # Psi(lambda) = sum_j psi_j(lambda h0) Xc_j
        for i in range(c):
            for j in range(c):
                Xc[i, j] = 1.0 if i == j else 0.0
                Pcc[i, j] = Xc[i, j]
            for a in range(nn):
                Xn[i, a] = 0.0
                Pcn[i, a] = 0.0
        for a in range(nn):
            xn[a] = 1.0
            pn[a] = 1.0
        for g in range(ng):
            cf = _psi_coefficient(0, glam[g] * h0) * h0
            for i in range(c):
                for j in range(c):
                    Psi[g, i, j] = cf if i == j else 0.0
        for it in range(1, m + 1):
            fac = h0 / it
            for i in range(c):
                for j in range(c):
                    Wc[i, j] = 0.0
                for a in range(nn):
                    Wn[i, a] = Bn[i, a] * xn[a]
                for p in range(c):
                    aip = Ab[i, p]
                    if aip != 0.0:
                        for j in range(c):
                            Wc[i, j] += aip * Xc[p, j]
                        for a in range(nn):
                            Wn[i, a] += aip * Xn[p, a]
            for i in range(c):
                for j in range(c):
                    v = fac * Wc[i, j]
                    Xc[i, j] = v
                    Pcc[i, j] += v
                for a in range(nn):
                    v = fac * Wn[i, a]
                    Xn[i, a] = v
                    Pcn[i, a] += v
            for a in range(nn):
                xn[a] *= fac * ln[a]
                pn[a] += xn[a]
            for g in range(ng):
                cf = _psi_coefficient(it, glam[g] * h0) * h0
                for i in range(c):
                    for j in range(c):
                        Psi[g, i, j] += cf * Xc[i, j]
            # stop early when the rest of the series is below tol (a posteriori:
            # ||X_it+j||_1 <= ||X_it||_1 rho^j, rho = theta / (it + 1))
            rho = theta / (it + 1)
            if rho < 1.0 and _norm1(Xc, Xn, xn) * rho / (1.0 - rho) <= tol * _norm1(Pcc, Pcn, pn):
                break
        # Qd_S: Y_1 = h0 Q_S, Y_j = (h0/j) (F_S Y_j-1 + Y_j-1 F_S^T) in blocks
        # [[Yc, Yn], [Yn^T, diag(yn)]]: Yc' = M + M^T with M = Ab Yc + Bn Yn^T,
        # Yn' = Ab Yn + Bn diag(yn) + Yn diag(ln), yn' = 2 ln yn
        for i in range(c):
            for j in range(c):
                Yc[i, j] = h0 * Qb[i, j]
                Dcc[i, j] = Yc[i, j]
            for a in range(nn):
                Yn[i, a] = h0 * Qn[i, a]
                Dcn[i, a] = Yn[i, a]
        for a in range(nn):
            yn[a] = h0 * qn[a]
            dn[a] = yn[a]
        for it in range(2, m + 1):
            fac = h0 / it
            for i in range(c):
                for j in range(c):
                    Wc[i, j] = 0.0
                for a in range(nn):
                    Wn[i, a] = Bn[i, a] * yn[a] + Yn[i, a] * ln[a]
                for p in range(c):
                    aip = Ab[i, p]
                    if aip != 0.0:
                        for j in range(c):
                            Wc[i, j] += aip * Yc[p, j]
                        for a in range(nn):
                            Wn[i, a] += aip * Yn[p, a]
                for a in range(nn):
                    bia = Bn[i, a]
                    if bia != 0.0:
                        for j in range(c):
                            Wc[i, j] += bia * Yn[j, a]
            for i in range(c):
                for j in range(i, c):
                    v = fac * (Wc[i, j] + Wc[j, i])
                    Yc[i, j] = v
                    Yc[j, i] = v
                    Dcc[i, j] += v
                    if j != i:
                        Dcc[j, i] += v
                for a in range(nn):
                    v = fac * Wn[i, a]
                    Yn[i, a] = v
                    Dcn[i, a] += v
            for a in range(nn):
                yn[a] *= 2.0 * fac * ln[a]
                dn[a] += yn[a]
            # a posteriori stop as for Phi: ||F Y + Y F^T||_1 <= (||F||_1 + ||F||_inf) ||Y||_1
            # for a symmetric Y, so rho = h0 (||F_S||_1 + ||F_S||_inf) / (it + 1)
            rho = theta2 / (it + 1)
            if rho < 1.0 and _norm1_sym(Yc, Yn, yn) * rho / (1.0 - rho) <= tol * _norm1_sym(Dcc, Dcn, dn):
                break
        # --- 3. doubling: Qd <- Ph Qd Ph^T + Qd, Psi_g <- (Phi_cc + e^{lg hh} I) Psi_g, Ph <- Ph^2 ---
        hh = h0
        for _ in range(nsq):
            # W1 = Pcc Dcc + Pcn Dcn^T, W2 = Pcc Dcn + Pcn diag(dn)
            for i in range(c):
                for j in range(c):
                    acc = 0.0
                    for p in range(c):
                        acc += Pcc[i, p] * Dcc[p, j]
                    for a in range(nn):
                        acc += Pcn[i, a] * Dcn[j, a]
                    Wc[i, j] = acc
                for a in range(nn):
                    acc = Pcn[i, a] * dn[a]
                    for p in range(c):
                        acc += Pcc[i, p] * Dcn[p, a]
                    Wn[i, a] = acc
            # Dcc += W1 Pcc^T + W2 Pcn^T (symmetric), Dcn += W2 diag(pn), dn += pn^2 dn
            for i in range(c):
                for j in range(c):
                    acc = 0.0
                    for p in range(c):
                        acc += Wc[i, p] * Pcc[j, p]
                    for a in range(nn):
                        acc += Wn[i, a] * Pcn[j, a]
                    Zc[i, j] = acc
            for i in range(c):
                for j in range(i, c):
                    v = Dcc[i, j] + 0.5 * (Zc[i, j] + Zc[j, i])
                    Dcc[i, j] = v
                    Dcc[j, i] = v
                for a in range(nn):
                    Dcn[i, a] += Wn[i, a] * pn[a]
            for a in range(nn):
                dn[a] += pn[a] * pn[a] * dn[a]
            for g in range(ng):
                e = np.exp(glam[g] * hh)
                for i in range(c):
                    for j in range(c):
                        acc = e * Psi[g, i, j]
                        for p in range(c):
                            acc += Pcc[i, p] * Psi[g, p, j]
                        T[i, j] = acc
                for i in range(c):
                    for j in range(c):
                        Psi[g, i, j] = T[i, j]
            # Pcn <- Pcc Pcn + Pcn diag(pn), Pcc <- Pcc^2, pn <- pn^2
            for i in range(c):
                for a in range(nn):
                    acc = Pcn[i, a] * pn[a]
                    for p in range(c):
                        acc += Pcc[i, p] * Pcn[p, a]
                    Wn[i, a] = acc
                for j in range(c):
                    acc = 0.0
                    for p in range(c):
                        acc += Pcc[i, p] * Pcc[p, j]
                    Wc[i, j] = acc
            for i in range(c):
                for j in range(c):
                    Pcc[i, j] = Wc[i, j]
                for a in range(nn):
                    Pcn[i, a] = Wn[i, a]
            for a in range(nn):
                pn[a] *= pn[a]
            hh *= 2.0
        # --- 4. undo the balancing; outputs ---
        for j in range(nd):
            lam[k, j] = np.exp(l[k, j] * hk)
            x = 2.0 * l[k, j] * hk
            if abs(x) > 1e-8:
                qd_dd[k, j] = q[k, j] * np.expm1(x) / (2.0 * l[k, j])
            else:
                qd_dd[k, j] = q[k, j] * hk * (1.0 + x / 2.0 + x * x / 6.0)
        for i in range(c):
            for j in range(c):
                phi_cc[k, i, j] = Pcc[i, j] * sc[i] / sc[j]
                qd_cc[k, i, j] = Dcc[i, j] * sc[i] * sc[j]
            for a in range(nn):  # phi_cd, qd_cd come zeroed: only the drivers' columns are set
                phi_cd[k, i, noisy[a]] = Pcn[i, a] * sc[i] / sn[a]
                qd_cd[k, i, noisy[a]] = Dcn[i, a] * sc[i] * sn[a]
        for a in range(nn):
            qd_dd[k, noisy[a]] = dn[a] * sn[a] * sn[a]
        for a in range(nq):
            jj = quiet[a]
            g = grp[a]
            for i in range(c):
                col[i] = 0.0
            for p in range(c):
                b = B[k, p, jj]
                if b != 0.0:
                    b /= sc[p]
                    for i in range(c):
                        col[i] += Psi[g, i, p] * b
            for i in range(c):
                phi_cd[k, i, jj] = col[i] * sc[i]


_series_kernel = jit(_series_kernel_py)


def midpoint_times(steps: np.ndarray) -> np.ndarray:
    """The midpoints t + h/2 of the steps (K, 2) (start, length) [s], as the midpoint rule
    evaluates the model."""
    return steps[:, 0] + 0.5 * np.ascontiguousarray(steps[:, 1])


def blocks_from_entries(entries, structure: Structure):
    """(A, B, l, Qcc, q) (see :func:`discretize_blocks`) of
    :class:`~navsofe.estimation.system.MatrixEntries` in internal order.

    Raises ValueError when an entry couples a diagonal state (outside the structure).
    """
    inv = structure.inverse
    c, n = structure.nc, structure.n
    nd = n - c
    k = len(entries.times)
    A = np.zeros((k, c, c))
    B = np.zeros((k, c, nd))
    l = np.zeros((k, nd))
    Qcc = np.zeros((k, c, c))
    q = np.zeros((k, nd))
    for rows, cols, vals, cc, cd, dd in (
            (entries.f_rows, entries.f_cols, entries.f_values, A, B, l),
            (entries.q_rows, entries.q_cols, entries.q_values, Qcc, None, q)):
        i, j = inv[rows], inv[cols]
        vals = np.asarray(vals, dtype=float)
        s_cc = (i < c) & (j < c)
        cc.reshape(k, -1)[:, i[s_cc] * c + j[s_cc]] = vals[:, s_cc]
        s_dd = (i >= c) & (i == j)
        dd[:, i[s_dd] - c] = vals[:, s_dd]
        s_cd = (i < c) & (j >= c)
        if cd is not None:
            cd.reshape(k, -1)[:, i[s_cd] * nd + (j[s_cd] - c)] = vals[:, s_cd]
            rest = ~(s_cc | s_dd | s_cd)
        else:
            rest = ~(s_cc | s_dd)
        if np.any(vals[:, rest] != 0):
            raise ValueError("F/Qc couple a diagonal state outside the structure detected at the start; "
                             "declare it with a coupled_states() method on the Dynamics")
    return A, B, l, Qcc, q


#: Gauss-Legendre nodes of the two-point rule on [0, 1] (Magnus step, :func:`magnus_blocks`)
GAUSS_NODES = (0.5 - np.sqrt(3.0) / 6.0, 0.5 + np.sqrt(3.0) / 6.0)
#: Rules in time for a step of a time-varying model (:attr:`Problem.time_rule`).
TIME_RULES = ("magnus4", "midpoint", "magnus6", "magnus6x3", "adaptive")
#: Rules that split each step into equal sub-steps of a base rule: name -> (base rule, count).
RULE_SUBSTEPS = {"magnus6x3": ("magnus6", 3)}
GAUSS3 = (0.5 - np.sqrt(15.0) / 10.0, 0.5, 0.5 + np.sqrt(15.0) / 10.0)


def magnus_blocks(first, second, h):
    """Effective constant model of a fourth-order Magnus step from the two Gauss points.

    For dY/dt = N(t) Y with N = [[F, Qc], [0, -F^T]] (Y(h) = [[Phi, Qd Phi^-T], [0, Phi^-T]],
    so that Qd = Y_12 Phi^T: Phi' = F Phi, Qd' = F Qd + Qd F^T + Qc), the two-point Gauss
    Magnus step Omega = h/2 (N_1 + N_2) + sqrt(3)/12 h^2 [N_2, N_1] is again of that form:
    Omega = h [[F_e, Q_e], [0, -F_e^T]] with

        F_e = (F_1 + F_2)/2 + s [F_2, F_1],
        Q_e = (Qc_1 + Qc_2)/2 + s (F_2 Qc_1 + Qc_1 F_2^T - F_1 Qc_2 - Qc_2 F_1^T),

    s = sqrt(3) h / 12, so Phi and Qd of the step are the Van Loan discretisation of the
    constant (F_e, Q_e) over h, both with a local error O(h^5) (global h^4) where the midpoint
    rule has O(h^3). In block form F_e keeps the structure ([F_2, F_1] has no D rows);
    Q_e gains the C-D block s (B_2 diag(q_1) - B_1 diag(q_2)) on the noisy drivers.

    Parameters
    ----------
    first, second : tuple
        (A, B, l, Qcc, q) at t + h (1/2 -+ sqrt(3)/6) (:func:`blocks_from_entries`).
    h : ndarray, shape (K,)
        Step lengths [s].

    Returns
    -------
    tuple
        (A, B, l, Qcc, Qcd, q) of the effective model (:func:`discretize_blocks`).

    References
    ----------
    Blanes, Casas, Oteo & Ros (2009), "The Magnus expansion and some of its applications",
    Phys. Rep. 470, eq. 253 (the fourth-order method with two Gauss points); Van Loan (1978).
    """
    A1, B1, l1, Q1, q1 = first
    A2, B2, l2, Q2, q2 = second
    s = (np.sqrt(3.0) / 12.0) * np.asarray(h, dtype=float)[:, None, None]
    A = 0.5 * (A1 + A2) + s * (A2 @ A1 - A1 @ A2)
    B = 0.5 * (B1 + B2) + s * (A2 @ B1 + B2 * l1[:, None, :] - A1 @ B2 - B1 * l2[:, None, :])
    a = A2 @ Q1 - A1 @ Q2
    Qcc = 0.5 * (Q1 + Q2) + s * (a + np.swapaxes(a, 1, 2))
    Qcd = s * (B2 * q1[:, None, :] - B1 * q2[:, None, :])
    q = 0.5 * (q1 + q2) + 2.0 * s[:, 0] * (l2 * q1 - l1 * q2)
    return A, B, 0.5 * (l1 + l2), Qcc, Qcd, q


def magnus_dense(F1, Q1, F2, Q2, h: float):
    """:func:`magnus_blocks` for one step of dense model-ordered matrices: (F_e, Q_e)."""
    s = np.sqrt(3.0) / 12.0 * h
    a = F2 @ Q1 - F1 @ Q2
    return 0.5 * (F1 + F2) + s * (F2 @ F1 - F1 @ F2), 0.5 * (Q1 + Q2) + s * (a + a.T)


def dense_from_blocks(A, B, l, Qcc, Qcd, q, structure: Structure):
    """Model-ordered F, Qc (K, n, n) from internal-order blocks (the inverse of
    :func:`blocks_from_dense`, with the C-D noise block ``Qcd``)."""
    K, c = A.shape[0], A.shape[1]
    n = structure.n
    Fi = np.zeros((K, n, n))
    Qi = np.zeros((K, n, n))
    Fi[:, :c, :c] = A
    Fi[:, :c, c:] = B
    Qi[:, :c, :c] = Qcc
    Qi[:, :c, c:] = Qcd
    Qi[:, c:, :c] = np.swapaxes(Qcd, 1, 2)
    d = np.arange(c, n)
    Fi[:, d, d] = l
    Qi[:, d, d] = q
    inv = structure.inverse
    return Fi[:, inv[:, None], inv[None, :]], Qi[:, inv[:, None], inv[None, :]]


class PlannedDiscretizer:
    """Transitions of a time-varying model along a known list of steps, a window at a time.

    Parameters
    ----------
    dynamics : Dynamics
        The model (its :meth:`~navsofe.estimation.system.Dynamics.entries_at` is called once
        per window with the steps' midpoints, or their two Gauss points).
    structure : Structure
        Its coupled/diagonal partition.
    fallback : callable
        ``fallback(F, Qc, h) -> Transition`` (the step-by-step
        :class:`~navsofe.estimation.discretize.Discretizer`), used for windows in which the
        coupled block, the diagonal lambdas and Qc stay constant (a static trajectory, whatever
        the step lengths: there the Discretizer reuses Phi_cc and Qd and recomputes only the
        driver columns, exactly, as before this module), with the model at the step's midpoint,
        and for steps not in the plan under the midpoint rule.
    plan : sequence of (float, float)
        (start, length) [s] of every step, in order.
    window : int
        Steps discretised per compiled call.
    rule : {"midpoint", "magnus4", "magnus6", "magnus6x3"}
        The model at each step's midpoint, or the fourth- / sixth-order Magnus step from its
        two / three Gauss points (:func:`magnus_blocks`, :func:`magnus6_blocks`), or three
        sixth-order sub-steps per step (:data:`RULE_SUBSTEPS`, composed by
        :func:`~navsofe.estimation.compose.compose_blocks`).
    method : {"series", "expm"}
        The compiled kernel, or the Van Loan reference per step
        (:func:`~navsofe.estimation.discretize.discretize`).

    Call it as ``pd(t, h) -> Transition`` for the step [t, t + h].
    """

    def __init__(self, dynamics, structure: Structure, fallback, plan, window: int = 128,
                 rule: str = "midpoint", method: str = "series") -> None:
        if rule not in TIME_RULES:
            raise ValueError(f"time rule must be one of {TIME_RULES}, got {rule!r}")
        self.dynamics = dynamics
        self.structure = structure
        self.fallback = fallback
        self.rule = rule
        self.method = method
        self.plan = np.asarray(plan, dtype=float).reshape(-1, 2)
        self.index: dict[tuple[float, float], int] = {}
        self._rows = [tuple(r) for r in self.plan.tolist()]
        for i, (t, h) in enumerate(self._rows):
            self.index.setdefault((round(t, 9), round(h, 12)), i)
        self._next = 0  # the step after the last one asked for (steps come in plan order)
        self.window = int(window)
        self._lo = 0
        self._items: list = []
        self._ahead: tuple | None = None  # (first step, future) of the window being prefetched

    def _single(self, t: float, h: float):
        F, Q = self.dynamics.matrices(t + 0.5 * h)
        return self.fallback(F, Q, h)

    def _single_magnus(self, t: float, h: float):
        tr = self._effective(np.array([[t, h]]), "expm")[0]
        return self._single(t, h) if tr is None else tr

    def __call__(self, t: float, h: float):
        i = self._next
        if not (i < len(self._rows) and self._rows[i] == (t, h)):  # else the lookup by rounded time
            i = self.index.get((round(t, 9), round(h, 12)))
        if i is None:
            return self._single(t, h) if self.rule == "midpoint" else self._single_magnus(t, h)
        self._next = i + 1
        if not (self._lo <= i < self._lo + len(self._items)):
            self._compute(i)
        tr = self._items[i - self._lo]
        return self._single(t, h) if tr is None else tr

    def _compute(self, i: int) -> None:
        """The window of steps from i; the next one is started in the background
        (:func:`~navsofe.estimation.kernel_threads.prefetch_pool`) for a model whose
        ``entries_at`` touches no state (``Dynamics.pure_entries``): the same numbers, the
        kernels and NumPy work of window i + 1 overlapping the engine's use of window i."""
        ahead, self._ahead = self._ahead, None
        if ahead is not None and ahead[0] == i:
            items = ahead[1].result()
        else:
            items = self._effective(self.plan[i:i + self.window], self.method)
        self._lo, self._items = i, items
        j = i + len(items)
        if j < len(self.plan) and getattr(self.dynamics, "pure_entries", False):
            pool = prefetch_pool()
            if pool is not None:
                self._ahead = (j, pool.submit(self._effective, self.plan[j:j + self.window], self.method))

    def _effective(self, steps: np.ndarray, method: str) -> list:
        """Transitions of the steps (K, 2) under the time rule (None: a constant window, left
        to the step-by-step fallback)."""
        K = len(steps)
        if self.rule == "adaptive":
            from navsofe.estimation.adaptive_rule import adaptive_items

            return adaptive_items(self, steps, method)
        batch = self._rule_batch(steps, method, self.rule)
        if batch is None:
            return [None] * K
        items = batch.transitions()
        attach_noise_roots(batch, items)
        return items

    def _rule_batch(self, steps: np.ndarray, method: str, rule: str,
                    blocks: tuple | None = None) -> TransitionBatch | None:
        """:class:`TransitionBatch` of the steps (K, 2) under ``rule``, sub-stepped ones
        (:data:`RULE_SUBSTEPS`) composed (None: the model is constant over them); ``blocks``
        as in :meth:`_effective_batch` (a rule without sub-steps)."""
        K = len(steps)
        rule, sub = RULE_SUBSTEPS.get(rule, (rule, 1))
        if sub == 1:
            return self._effective_batch(steps, method, rule, blocks)
        hs = steps[:, 1] / sub  # each step as ``sub`` equal sub-steps of the base rule, composed
        subs = np.stack([np.column_stack([steps[:, 0] + i * hs, hs]) for i in range(sub)], axis=1)
        parts = self._effective_batch(subs.reshape(-1, 2), method, rule)
        if parts is None:
            return None
        arrs = [a.reshape((K, sub) + a.shape[1:]) for a in _batch_arrays(parts)]
        acc = tuple(a[:, 0] for a in arrs)
        for i in range(1, sub):
            acc = compose_blocks(acc, tuple(a[:, i] for a in arrs))
        return TransitionBatch(parts.nc, *(np.ascontiguousarray(a) for a in acc))

    def _effective_batch(self, steps: np.ndarray, method: str, rule: str,
                         blocks: tuple | None = None) -> TransitionBatch | None:
        """:class:`TransitionBatch` of the steps (K, 2) under the un-sub-stepped ``rule`` (None:
        the model is constant over them); ``blocks``: the model's (A, B, l, Qcc, q) at the
        rule's nodes when the caller has them (:func:`midpoint_times` order)."""
        h = np.ascontiguousarray(steps[:, 1])
        K = len(steps)
        nodes = {"midpoint": (0.5,), "magnus4": GAUSS_NODES, "magnus6": GAUSS3}[rule]
        if blocks is None:
            tg = np.concatenate([steps[:, 0] + g * h for g in nodes])
            blocks = blocks_from_entries(self.dynamics.entries_at(tg), self.structure)
        A, B, l, Qcc, q = blocks
        if np.all(A == A[:1]) and np.all(l == l[:1]) and np.all(Qcc == Qcc[:1]) and np.all(q == q[:1]):
            return None
        at = [(A[j * K:(j + 1) * K], B[j * K:(j + 1) * K], l[j * K:(j + 1) * K], Qcc[j * K:(j + 1) * K],
               q[j * K:(j + 1) * K]) for j in range(len(nodes))]
        Qcd = None
        if rule == "magnus4":
            A, B, l, Qcc, Qcd, q = magnus_blocks(at[0], at[1], h)
        elif rule == "magnus6":
            Z = np.zeros((K,) + B.shape[1:])
            A, B, l, Qcc, Qcd, q = magnus6_blocks([(a, b, lj, qc, Z, qj) for a, b, lj, qc, qj in at], h)
        if method == "expm" or not HAVE_NUMBA:
            F, Qc = dense_from_blocks(A, B, l, Qcc, np.zeros(B.shape) if Qcd is None else Qcd, q,
                                      self.structure)
            return discretize_blocks(A, B, l, Qcc, q, h, method="expm", F=F, Qc=Qc, structure=self.structure)
        return discretize_blocks(A, B, l, Qcc, q, h, Qcd=Qcd)


def attach_noise_roots(batch: TransitionBatch, items) -> None:
    """Let the transitions ``items`` of ``batch`` find their noise roots together on first use
    (:func:`noise_sqrt_batch`)."""

    def noise_roots() -> None:
        noise_sqrt_batch(batch, items)

    for tr in items:
        tr._sqrt_source = noise_roots


def _batch_arrays(b: TransitionBatch) -> tuple:
    """(phi_cc, phi_cd, lam, qd_cc, qd_cd, qd_dd) of a batch (:func:`compose_blocks` order)."""
    return b.phi_cc, b.phi_cd, b.lam, b.qd_cc, b.qd_cd, b.qd_dd


def noise_sqrt_batch(batch: TransitionBatch, transitions) -> None:
    """Fill :meth:`Transition.noise_sqrt` of a window's transitions at once (stacked Cholesky
    factors of Qd on S = C + the diagonal states with noise correlated to C; the same values as
    one step at a time). Steps whose Qd_S is not positive definite on its nonzero diagonal are
    left to :meth:`Transition.noise_sqrt`."""
    c = batch.nc
    nd = batch.lam.shape[1]
    nz = np.any(batch.qd_cd != 0, axis=1)  # (K, nd)
    for key in np.unique(nz, axis=0):
        idx = np.flatnonzero(np.all(nz == key, axis=1))
        cols = np.flatnonzero(key)
        S = np.concatenate([np.arange(c), c + cols]).astype(int)
        m = len(S)
        Q = np.zeros((len(idx), m, m))
        Q[:, :c, :c] = batch.qd_cc[idx]
        x = batch.qd_cd[idx][:, :, cols]
        Q[:, :c, c:] = x
        Q[:, c:, :c] = np.swapaxes(x, 1, 2)
        Q[:, np.arange(c, m), np.arange(c, m)] = batch.qd_dd[idx][:, cols]
        rest = np.setdiff1d(np.arange(c, c + nd), S)
        active = np.diagonal(Q, axis1=1, axis2=2) > 0
        for act in np.unique(active, axis=0):
            sel = idx[np.all(active == act, axis=1)]
            a = np.flatnonzero(act)
            L = np.zeros((len(sel), m, m))
            if len(a):
                Qa = Q[np.searchsorted(idx, sel)][:, a[:, None], a[None, :]]
                try:
                    L[:, a[:, None], a[None, :]] = np.linalg.cholesky(Qa)
                except np.linalg.LinAlgError:
                    continue
            for j, k in enumerate(sel):
                sd = np.sqrt(np.maximum(batch.qd_dd[k][rest - c], 0.0))
                transitions[k]._sqrt = (L[j], S, rest, sd)


def _bracket(x, y, noisy=None):
    """[N_x, N_y] of two elements (A, B, l, Qcc, Qcd, q) of the algebra N = [[F, Q], [0, -F^T]].

    With ``noisy`` (driver indices), Qcd and q hold only those drivers' columns (the others'
    noise blocks are zero and stay zero under the bracket); B and l hold every driver."""
    A1, B1, l1, Q1, C1, q1 = x
    A2, B2, l2, Q2, C2, q2 = y
    A = A1 @ A2 - A2 @ A1
    B = A1 @ B2 + B1 * l2[:, None, :] - A2 @ B1 - B2 * l1[:, None, :]
    if noisy is not None:
        B1, B2, l1, l2 = B1[:, :, noisy], B2[:, :, noisy], l1[:, noisy], l2[:, noisy]
    # F_x Q_y + Q_y F_x^T - F_y Q_x - Q_x F_y^T, blocks (Q_dc = Q_cd^T, Q_dd = diag(q))
    a = A1 @ Q2 + B1 @ np.swapaxes(C2, 1, 2) - A2 @ Q1 - B2 @ np.swapaxes(C1, 1, 2)
    Qcc = a + np.swapaxes(a, 1, 2)
    Qcd = (A1 @ C2 + B1 * q2[:, None, :] + C2 * l1[:, None, :]
           - A2 @ C1 - B2 * q1[:, None, :] - C1 * l2[:, None, :])
    q = 2.0 * (l1 * q2 - l2 * q1)
    return A, B, np.zeros_like(x[2]), Qcc, Qcd, q


def _comb(*terms):
    """sum of w * x over (w, x) pairs (w scalar or (K,) array)."""
    out = None
    for w, x in terms:
        w = np.asarray(w, dtype=float)
        parts = []
        for arr in x:
            ww = w.reshape(w.shape + (1,) * (arr.ndim - w.ndim)) if w.ndim else w
            parts.append(ww * arr)
        out = parts if out is None else [o + p for o, p in zip(out, parts, strict=True)]
    return tuple(out)


def magnus6_blocks(nodes, h, compiled: bool = True):
    """Sixth-order Magnus step from three Gauss points (Blanes, Casas & Ros 2000):
    a_i = h N(t + c_i h), c = 1/2 - sqrt(15)/10, 1/2, 1/2 + sqrt(15)/10;
    alpha1 = a2, alpha2 = sqrt(15)/3 (a3 - a1), alpha3 = 10/3 (a3 - 2 a2 + a1),
    C1 = [alpha1, alpha2], C2 = -1/60 [alpha1, 2 alpha3 + C1],
    Omega = alpha1 + alpha3/12 + 1/240 [-20 alpha1 - alpha3 + C1, alpha2 + C2].
    ``nodes``: three (A, B, l, Qcc, Qcd, q); returns the effective model Omega / h. The noise
    blocks are carried on the noisy drivers' columns only (:func:`_bracket`), the same numbers.
    With numba and nodes without a C-D noise block (a model's own), ``compiled`` takes the
    compiled form (:mod:`._magnus_kernels`, the same formulas, to rounding)."""
    h = np.asarray(h, dtype=float)
    noisy = np.flatnonzero(np.any([np.any(x[5] != 0, axis=0) | np.any(x[4] != 0, axis=(0, 1)) for x in nodes],
                                  axis=0))
    if compiled and HAVE_NUMBA and not any(np.any(x[4]) for x in nodes):
        from navsofe.estimation._magnus_kernels import magnus6_effective

        return magnus6_effective([(A, B, l, Q, q) for A, B, l, Q, _C, q in nodes], h, noisy)
    nodes = [(A, B, l, Q, C[:, :, noisy], q[:, noisy]) for A, B, l, Q, C, q in nodes]
    a1, a2, a3 = (_comb((h, x)) for x in nodes)
    al1 = a2
    al2 = _comb((np.sqrt(15.0) / 3.0, a3), (-np.sqrt(15.0) / 3.0, a1))
    al3 = _comb((10.0 / 3.0, a3), (-20.0 / 3.0, a2), (10.0 / 3.0, a1))
    C1 = _bracket(al1, al2, noisy)
    C2 = _comb((-1.0 / 60.0, _bracket(al1, _comb((2.0, al3), (1.0, C1)), noisy)))
    X = _comb((-20.0, al1), (-1.0, al3), (1.0, C1))
    Om = _comb((1.0, al1), (1.0 / 12.0, al3), (1.0 / 240.0, _bracket(X, _comb((1.0, al2), (1.0, C2)), noisy)))
    A, B, l, Q, Cn, qn = _comb((1.0 / h, Om))
    C = np.zeros(B.shape)
    C[:, :, noisy] = Cn
    q = np.zeros(l.shape)
    q[:, noisy] = qn
    return A, B, l, Q, C, q
