"""The extended Kalman filter's dynamics: Phi and Qd of each run on its own trajectory.

MSOFE's EKF (seed §2.6.1, §4.4.1) evaluates F at the filter's estimate after each update: the
filter propagates along the reference trajectory corrected by its estimation error e, not
along the true one. A model states how its F depends on that trajectory through
:meth:`~navsofe.estimation.system.Dynamics.trajectory_sensitivity`: G_k = dF/de_k for the few
states k whose errors move the trajectory (LN-93: position angles, velocity, altitude). For a
run with error e the filter's F is F0 + sum_k e_k G_k, and its transition over a step is

    Phi(e) = Phi0 + sum_k e_k dPhi_k,   Qd(e) = Qd0 + sum_k e_k dQd_k,

the first-order terms being Frechet derivatives of the engine's block discretisation
(:mod:`navsofe.estimation.discretize`) in the directions G_k. By default they are central
differences of the compiled series discretisation of :mod:`navsofe.estimation.batch_discretize`
(all 2m perturbed models in one call; 1e-10 to 2e-8 of the reference on Phi, 1e-5 on Qd,
30x faster on the LN-93); the reference (``DERIVATIVES = "frechet"``) is exact: with Van Loan's
M = [[-F, Qc], [0, F^T]] dt on S = C + noisy drivers and its derivative
dM_k = [[-G_k, 0], [0, G_k^T]] dt, (E, dE_k) = (expm(M), L_expm(M, dM_k)) give
dPhi_S = dE22^T and dQd_S = dPhi_S E12 + Phi_S dE12; the noise-free drivers' columns
Phi_cd = Psi(lambda) F_cd give dPhi_cd = dPsi F_cd + Psi G_cd with dPsi the Frechet
derivative of expm([[F_cc, I], [0, lambda I]] dt) (Al-Mohy & Higham 2009, scipy's
``expm_frechet``). The remainder is second order in e: for the LN-93 at 1 nmi, a 1 deg
wander-angle error, 0.5 m/s and 30 m it is 9e-8 on entries of Phi of order 1 (10% of the
9e-7 first-order correction; Qd 19%), a quarter of that at half the errors;
``tests/estimation/test_ekf.py`` checks it against the exact Van Loan of F(e), run by run.

Only the entries of G on the reference's nonzero entries of F are used: a coupling the
model does not have on the reference trajectory (the transport rate rho of a vehicle at rest)
is not created. Creating it would drive the wander angle error dtheta_z (zero P0, no noise, so
a filter variance of 1e-32 rad^2 at rest) by rho_hat x_hat with rho_hat ~ e_V / R, and the
1e-14 rad of estimate it gives would dominate the ensemble NEES by ten orders of magnitude.

The runs' covariances propagate with the Jacobian of the estimate's step, not with Phi(e):
the filter's trajectory is indicated - x_hat, so x_hat+ = Phi(e + s x_hat) x_hat depends on
x_hat through the trajectory too, and e+ = (Phi(e + s x_hat) - (1 - s) J(x_hat)) e, J's column
k = dPhi_k x_hat (:meth:`RunTransitions.covariance_transition`; s = 0 against the linear truth,
1/2 by the nonlinear truth's midpoint rule). On ln93-fighter without it the NEES reached 9e6
at take-off (docs/engine.md).

The derivatives are computed once per distinct (F0, Qc, G, dt) and shared by every run (a
static trajectory computes them once); each run then costs a few multiply-adds on the coupled
rows. The default truth propagates on the true trajectory; a nonlinear truth on each run's
own (:mod:`navsofe.estimation.nonlinear_truth`, which also corrects the EKF's estimates).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm_frechet

from navsofe.errors import UserError
from navsofe.estimation.discretize import Structure, Transition, _noise_pattern, reachability

#: How the derivative tables are computed: "series" (central differences of the compiled
#: series discretisation of batch_discretize, one call for all directions) or "frechet" (scipy's
#: expm_frechet on Van Loan's matrix and on Psi's, the reference).
DERIVATIVES = "series"

#: Relative change of the reference F (coupled rows) and of dF/de within which a moving
#: trajectory's step reuses the last derivative tables (:func:`transition_derivative`).
REUSE_TOLERANCE = 1e-3


@dataclass
class TransitionDerivative:
    """dPhi/de_k and dQd/de_k of a block transition for the m trajectory states, internal order.

    Attributes
    ----------
    states : ndarray of int, shape (m,)
        Internal indices of the states whose errors move the trajectory.
    phi_cc, phi_cd : ndarray, shapes (m, nc, nc), (m, nc, nd)
        Derivatives of the coupled rows of Phi.
    qd_cc, qd_cd : ndarray, shapes (m, nc, nc), (m, nc, nd)
        Derivatives of the coupled rows of Qd (the diagonal states' Qd does not depend on F_cc).
    """

    states: np.ndarray
    phi_cc: np.ndarray
    phi_cd: np.ndarray
    qd_cc: np.ndarray
    qd_cd: np.ndarray


def _van_loan_frechet(F: np.ndarray, Qc: np.ndarray, G: np.ndarray, dt: float):
    """(Phi, Qd, dPhi, dQd) of Van Loan's discretisation and its derivative along F + eps G."""
    n = F.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = Qc
    M[n:, n:] = F.T
    dM = np.zeros_like(M)
    dM[:n, :n] = -G
    dM[n:, n:] = G.T
    E, dE = expm_frechet(M * dt, dM * dt)
    Phi = E[n:, n:].T
    dPhi = dE[n:, n:].T
    Qd = Phi @ E[:n, n:]
    dQd = dPhi @ E[:n, n:] + Phi @ dE[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T), dPhi, 0.5 * (dQd + dQd.T)


def _psi_frechet(A: np.ndarray, Gcc: np.ndarray, lam: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Psi(lambda) and its derivative along A + eps Gcc (top-right blocks of expm and L_expm)."""
    c = A.shape[0]
    M = np.zeros((2 * c, 2 * c))
    M[:c, :c] = A
    M[:c, c:] = np.eye(c)
    M[c:, c:] = lam * np.eye(c)
    dM = np.zeros_like(M)
    dM[:c, :c] = Gcc
    E, dE = expm_frechet(M * dt, dM * dt)
    return E[:c, c:], dE[:c, c:]


def transition_derivative(F: np.ndarray, Qc: np.ndarray, dt: float, structure: Structure,
                          states: np.ndarray, G: np.ndarray, cache: dict | None = None,
                          reuse_tol: float = 0.0) -> TransitionDerivative:
    """Frechet derivatives of :func:`~navsofe.estimation.discretize.discretize` along G_k.

    Parameters
    ----------
    F, Qc : ndarray, shape (n, n)
        The reference dynamics (model order) [1/s], (units^2/s).
    dt : float
        Step [s].
    structure : Structure
        The filter's partition; G_k must vanish on the diagonal states' rows (their Phi is
        diag(exp(lambda dt)), shared by the runs).
    states : ndarray of int, shape (m,)
        Model indices k of the trajectory states.
    G : ndarray, shape (m, n, n)
        dF/de_k (model order).
    cache : dict, optional
        Keeps the exponentials between calls, keyed by (dt, F and Qc on S, G): a step whose F
        changed only in the noise-free drivers' columns (the LN-93 trends, Table C.2) then
        costs the products dPsi F_cd only.
    reuse_tol : float
        With a cache: reuse the last derivatives while the coupled rows of F (noise-free
        drivers' columns aside) moved by at most this much in the exponent (max |dF| dt) and
        G by this fraction of its largest entry since they were computed (0: exact match
        only). The derivatives move smoothly with F dt and G, so the first-order correction
        is then right to about this fraction of itself.

    Returns
    -------
    TransitionDerivative
        In internal order.
    """
    st = structure
    c = st.nc
    rows = st.order[:c]
    Fc = np.asarray(F, dtype=float)[rows][:, st.order]  # coupled rows, internal columns
    cache = {} if cache is None else cache
    lam_c = np.diagonal(np.asarray(F, dtype=float))[st.order[c:]]
    q_d = np.diagonal(np.asarray(Qc))[st.order[c:]]
    drives = np.any(Fc[:, c:] != 0, axis=0)
    core = np.concatenate([Fc[:, :c], Fc[:, c:][:, drives & (q_d != 0)]], axis=1)
    key = (round(dt, 12), core.tobytes(), drives.tobytes(), q_d.tobytes(), lam_c.tobytes(), id(G))
    basis = cache.get(key)
    if basis is None or basis[0] is not G:
        last = cache.get("last")
        if reuse_tol > 0 and last is not None and last[0] == key[0] and last[1] == key[2:5] and \
                last[2].shape == core.shape and np.abs(core - last[2]).max() * dt <= reuse_tol and \
                np.abs(G - last[3]).max() <= reuse_tol * np.abs(last[3]).max():
            return last[4].at(Fc[:, c:])
        if len(cache) > 64:
            cache.clear()
        basis = cache[key] = (G, _new_basis(F, Qc, dt, st, states, G))
        cache["last"] = (key[0], key[2:5], core, np.array(G), basis[1])
    return basis[1].at(Fc[:, c:])




def _new_basis(F, Qc, dt, st, states, G) -> _DerivativeBasis:
    """Derivative tables by :data:`DERIVATIVES`: the compiled series kernel's central
    differences (``"series"``, numba) or scipy's Frechet derivatives (``"frechet"``)."""
    from navsofe.estimation._kernels import HAVE_NUMBA

    if DERIVATIVES == "series" and HAVE_NUMBA and st.nc > 0:
        return _DerivativeBasis.by_series(F, Qc, dt, st, states, G)
    return _DerivativeBasis(F, Qc, dt, st, states, G)


class _DerivativeBasis:
    """The F_cd-independent part of :func:`transition_derivative` for one (dt, F_S, Qc, G)."""

    def __init__(self, F, Qc, dt: float, st: Structure, states, G) -> None:
        c, n = st.nc, st.n
        Fi = st.permute(np.asarray(F, dtype=float))
        Qi = st.permute(np.asarray(Qc, dtype=float))
        Gi = np.stack([st.permute(g) for g in G]) if len(G) else np.zeros((0, n, n))
        if np.any(Gi[:, c:, :]):
            raise UserError("a trajectory-dependent F changes rows of diagonal (bias/Markov) states; the "
                            "extended Kalman filter supports trajectory terms in the coupled rows only")
        lam_c = np.diagonal(Fi[c:, c:]).copy()
        q_d = np.diagonal(Qi[c:, c:]).copy()
        Gany = np.any(Gi != 0, axis=0)
        drives = np.any(Fi[:c, c:] != 0, axis=0) | np.any(Gany[:c, c:], axis=0)
        noisy = np.flatnonzero(drives & (q_d != 0))
        S = np.concatenate([np.arange(c), c + noisy]).astype(int)
        reach = reachability(((Fi != 0) | Gany)[np.ix_(S, S)].astype(float))
        qpat = _noise_pattern(reach, Qi[np.ix_(S, S)])
        m = len(Gi)
        self.states = st.inverse[np.asarray(states, dtype=int)]
        self.phi_cc = np.zeros((m, c, c))
        self.phi_cd = np.zeros((m, c, n - c))
        self.qd_cc = np.zeros((m, c, c))
        self.qd_cd = np.zeros((m, c, n - c))
        F_S, Q_S = Fi[np.ix_(S, S)], Qi[np.ix_(S, S)]
        A = Fi[:c, :c]
        for k in range(m):
            _, _, dPhi, dQd = _van_loan_frechet(F_S, Q_S, Gi[k][np.ix_(S, S)], dt)
            dPhi = np.where(reach, dPhi, 0.0)
            dQd = np.where(qpat, dQd, 0.0)
            self.phi_cc[k] = dPhi[:c, :c]
            self.qd_cc[k] = dQd[:c, :c]
            self.phi_cd[k][:, noisy] = dPhi[:c, c:]
            self.qd_cd[k][:, noisy] = dQd[:c, c:]
        # noise-free drivers: Phi_cd = Psi(lambda) F_cd per distinct lambda
        quiet = np.flatnonzero(q_d == 0)
        keys = np.round(lam_c[quiet] * dt, 14)
        r = reach[:c, :c]
        self.groups = []  # (columns, Psi, dPsi (m, c, c), G_cd (m, c, cols))
        for key in np.unique(keys):
            cols = quiet[keys == key]
            if not np.any(Gi[:, :c, c:][:, :, cols]) and not np.any(Fi[:c, c + cols]) and not np.any(Gi[:, :c, :c]):
                continue
            psi = dpsis = None
            dpsis = np.zeros((m, c, c))
            for k in range(m):
                psi, dpsi = _psi_frechet(A, Gi[k][:c, :c], lam_c[cols[0]], dt)
                dpsis[k] = np.where(r, dpsi, 0.0)
            psi = np.where(r, psi, 0.0) if psi is not None else np.zeros((c, c))
            self.groups.append((cols, psi, dpsis, Gi[:, :c, c:][:, :, cols].copy()))

    @classmethod
    def by_series(cls, F, Qc, dt: float, st: Structure, states, G) -> _DerivativeBasis:
        """The same tables by central differences of the compiled series discretisation
        (:func:`~navsofe.estimation.batch_discretize.discretize_blocks`, p-tv's kernel, exact
        to 1e-14 relative): steps h_k = 1e-5 / (max|G_k| dt), so that the truncation
        (h |G| dt)^2 ~ 1e-10 and the round-off 1e-14 / (h |G| dt) ~ 1e-9 of the derivative.
        Psi(lambda) comes from a companion model whose noise-free drivers are unit columns, one
        set per distinct lambda. One compiled call for all 2m perturbed models."""
        from navsofe.estimation.batch_discretize import blocks_from_dense, discretize_blocks

        c, n = st.nc, st.n
        m = len(G)
        out = cls.__new__(cls)
        out.states = st.inverse[np.asarray(states, dtype=int)]
        Gi = np.stack([st.permute(g) for g in G])
        if np.any(Gi[:, c:, :]):
            raise UserError("a trajectory-dependent F changes rows of diagonal (bias/Markov) states; the "
                            "extended Kalman filter supports trajectory terms in the coupled rows only")
        scale = np.array([max(np.abs(g).max(), 1e-300) for g in Gi]) * dt
        hk = 1e-5 / scale
        signs = np.concatenate([hk, -hk])
        Fp = np.concatenate([F + hk[:, None, None] * G, F - hk[:, None, None] * G])
        A, B, l, Qcc, q = blocks_from_dense(Fp, np.broadcast_to(Qc, Fp.shape), st)
        tb = discretize_blocks(A, B, l, Qcc, q, np.full(2 * m, float(dt)))
        d = lambda a: (a[:m] - a[m:]) / (2.0 * hk[:, None, None])  # noqa: E731
        lam_c = l[0]
        q_d = q[0]
        drives0 = np.any(B[0] != 0, axis=0) | np.any(Gi[:, :c, c:] != 0, axis=(0, 1))
        noisy = np.flatnonzero(drives0 & (q_d != 0))
        out.phi_cc = d(tb.phi_cc)
        out.qd_cc = d(tb.qd_cc)
        out.qd_cc = 0.5 * (out.qd_cc + np.swapaxes(out.qd_cc, 1, 2))
        out.phi_cd = np.zeros((m, c, n - c))
        out.qd_cd = np.zeros((m, c, n - c))
        out.phi_cd[:, :, noisy] = d(tb.phi_cd)[:, :, noisy]
        out.qd_cd[:, :, noisy] = d(tb.qd_cd)[:, :, noisy]
        # Psi(lambda) and dPsi: the coupled block with c unit driver columns per lambda
        quiet = np.flatnonzero(q_d == 0)
        keys = np.round(lam_c[quiet] * dt, 14)
        groups = []
        for key in np.unique(keys):
            cols = quiet[keys == key]
            if np.any(B[0][:, cols]) or np.any(Gi[:, :c, c:][:, :, cols]) or np.any(Gi[:, :c, :c]):
                groups.append(cols)
        out.groups = []
        if groups:
            g = len(groups)
            A0 = st.permute(F)[:c, :c]
            Ag = np.concatenate([A0 + hk[:, None, None] * Gi[:, :c, :c], A0 - hk[:, None, None] * Gi[:, :c, :c],
                                 A0[None]])
            Bu = np.broadcast_to(np.tile(np.eye(c), (1, g)), (2 * m + 1, c, c * g)).copy()
            lu = np.broadcast_to(np.repeat([lam_c[cols[0]] for cols in groups], c), (2 * m + 1, c * g)).copy()
            tp = discretize_blocks(Ag, Bu, lu, np.zeros((2 * m + 1, c, c)), np.zeros((2 * m + 1, c * g)),
                                   np.full(2 * m + 1, float(dt)))
            for j, cols in enumerate(groups):
                psis = tp.phi_cd[:, :, j * c:(j + 1) * c]
                dpsi = (psis[:m] - psis[m:2 * m]) / (2.0 * hk[:, None, None])
                out.groups.append((cols, psis[2 * m], dpsi, Gi[:, :c, c:][:, :, cols].copy()))
        del signs
        return out

    def at(self, Fcd: np.ndarray) -> TransitionDerivative:
        """The derivatives with the noise-free drivers' columns of the current F_cd (c, nd)
        (the last result is kept: a static trajectory gets the same object at every step)."""
        last = self.__dict__.get("_last")
        if last is not None and np.array_equal(last[0], Fcd):
            return last[1]
        phi_cd = self.phi_cd
        if self.groups:
            phi_cd = phi_cd.copy()
            for cols, psi, dpsis, gcd in self.groups:
                phi_cd[:, :, cols] = dpsis @ Fcd[:, cols] + psi @ gcd
        out = TransitionDerivative(self.states, self.phi_cc, phi_cd, self.qd_cc, self.qd_cd)
        self._last = (np.array(Fcd), out)
        return out


class RunTransitions:
    """Phi and Qd of each run, Phi0 + sum_k e_k dPhi_k (coupled rows per run, diagonal states
    shared), with the products the Monte Carlo filter needs.

    Parameters
    ----------
    base : Transition
        The reference transition (internal order).
    deriv : TransitionDerivative
        Its derivatives along the trajectory states.
    E : ndarray, shape (B, n)
        The runs' estimation errors e = T x - x_hat (internal order) at the step's start.
    """

    #: Weight w of the trajectory term -w J(x_hat) in the covariance's transition
    #: (:meth:`covariance_transition`): 1 for estimates propagated as Phi(e) x_hat (the linear
    #: truth), 1/2 for Phi(e + x_hat/2) x_hat (the nonlinear truth's midpoint rule).
    jacobian_weight = 1.0

    def __init__(self, base: Transition, deriv: TransitionDerivative | None, E: np.ndarray | None,
                 _arrays: tuple | None = None, jacobian_weight: float = 1.0) -> None:
        self.jacobian_weight = jacobian_weight
        self.nc = base.nc
        self.lam = base.lam
        self.qd_dd = base.qd_dd
        self.base, self.deriv = base, deriv
        if _arrays is not None:
            self.phi_cc, self.phi_cd, self.qd_cc, self.qd_cd = _arrays
            return
        #: the runs' errors in the trajectory states (B, m); the per-run arrays are formed
        #: when first used (a filter on carried U-D factors forms them run by run instead)
        self.ek = np.ascontiguousarray(np.asarray(E, dtype=float)[:, deriv.states])

    def __getattr__(self, name: str):
        if name not in ("phi_cc", "phi_cd", "qd_cc", "qd_cd") or "ek" not in self.__dict__:
            raise AttributeError(name)
        ek, base, deriv = self.ek, self.base, self.deriv
        for b in ("phi_cc", "phi_cd", "qd_cc", "qd_cd"):
            setattr(self, b, getattr(base, b) + np.einsum("bk,kij->bij", ek, getattr(deriv, b)))
        return self.__dict__[name]

    @property
    def n(self) -> int:
        """Number of states."""
        return self.nc + len(self.lam)

    def astype(self, dtype) -> RunTransitions:
        """A copy in ``dtype`` (single-precision filters)."""
        out = RunTransitions.__new__(RunTransitions)
        out.base, out.deriv = self.base, self.deriv
        out.nc = self.nc
        out.jacobian_weight = self.jacobian_weight
        out.lam = np.asarray(self.lam, dtype=dtype)
        out.qd_dd = np.asarray(self.qd_dd, dtype=dtype)
        out.phi_cc, out.phi_cd, out.qd_cc, out.qd_cd = (
            np.asarray(a, dtype=dtype) for a in (self.phi_cc, self.phi_cd, self.qd_cc, self.qd_cd))
        return out

    def propagate_states(self, X: np.ndarray) -> np.ndarray:
        """x+ = Phi_r x for each run r, X (B, n)."""
        c = self.nc
        out = np.empty_like(X)
        out[:, :c] = np.einsum("bij,bj->bi", self.phi_cc, X[:, :c]) + np.einsum("bij,bj->bi", self.phi_cd, X[:, c:])
        out[:, c:] = X[:, c:] * self.lam
        return out

    def trajectory_columns(self, Xh: np.ndarray) -> np.ndarray:
        """J(x_hat) (B, m, nc): J[r, k] = dPhi_k x_hat_r on the coupled rows, the column of
        trajectory state k in d(Phi(e) x_hat)/de at fixed x_hat."""
        d, c = self.deriv, self.nc
        xh = np.asarray(Xh, dtype=float)
        return np.einsum("kij,bj->bki", d.phi_cc, xh[:, :c]) + np.einsum("kij,bj->bki", d.phi_cd, xh[:, c:])

    def covariance_transition(self, Xh: np.ndarray) -> RunTransitions:
        """The transition of the runs' covariances: the Jacobian of the estimate's propagation.

        The truth is x+ = Phi(true) x and the filter's trajectory is indicated - x_hat with the
        indicated true + x, so the estimate x_hat+ = Phi(e + s x_hat) x_hat (e = x - x_hat; s = 0,
        or 1/2 for the nonlinear truth's midpoint rule) is a function of x_hat through the
        trajectory too, and the error obeys e+ = (Phi(e + s x_hat) - (1 - s) J(x_hat)) e to first
        order in e, J(x_hat)'s column k being dPhi_k x_hat. Without the -J term the covariance
        misses a coupling of the size of the estimate: on a moving LN-93 (ln93-fighter) the
        transport rate's dependence on the velocity error drives the wander-angle error
        dtheta_z by dPhi_V x_hat_theta, which the covariance, carrying dtheta_z with almost
        zero variance, does not hold (docs/engine.md)."""
        w = self.jacobian_weight
        if self.deriv is None or w == 0.0 or len(self.deriv.states) == 0:
            return self
        J = np.swapaxes(w * self.trajectory_columns(Xh), 1, 2)  # (B, nc, m)
        states, c = self.deriv.states, self.nc
        inc, ind = states < c, states >= c
        phi_cc, phi_cd = self.phi_cc, self.phi_cd
        if np.any(inc):
            phi_cc = np.array(phi_cc, copy=True)
            phi_cc[:, :, states[inc]] -= J[:, :, inc].astype(phi_cc.dtype)
        if np.any(ind):  # a trajectory state among the diagonal ones: its column of Phi_cd
            phi_cd = np.array(phi_cd, copy=True)
            phi_cd[:, :, states[ind] - c] -= J[:, :, ind].astype(phi_cd.dtype)
        out = RunTransitions(self.base, self.deriv, None, (phi_cc, phi_cd, self.qd_cc, self.qd_cd), w)
        out.nc, out.lam, out.qd_dd = self.nc, self.lam, self.qd_dd
        return out

    def propagate_cov(self, P: np.ndarray) -> np.ndarray:
        """Phi_r P_r Phi_r^T + Qd_r for each run, P (B, n, n), by blocks (seed eq 2.25)."""
        c = self.nc
        out = np.empty_like(P)
        phi_c = np.concatenate([self.phi_cc, self.phi_cd], axis=2)  # (B, c, n)
        R = phi_c @ P
        pcc = R @ np.swapaxes(phi_c, 1, 2)
        out[:, :c, :c] = 0.5 * (pcc + np.swapaxes(pcc, 1, 2)) + self.qd_cc
        pcd = R[:, :, c:] * self.lam + self.qd_cd
        out[:, :c, c:] = pcd
        out[:, c:, :c] = np.swapaxes(pcd, 1, 2)
        out[:, c:, c:] = P[:, c:, c:] * np.outer(self.lam, self.lam)
        d = np.arange(c, self.n)
        out[:, d, d] += self.qd_dd
        return out


class DynamicsRelinearization:
    """The Monte Carlo EKF's filter transitions, per run on its own trajectory (seed §4.4.1).

    Built by :func:`relinearization` for a problem whose filter dynamics depend on the
    trajectory; call it with (step start [s], length [s], the reference filter transition,
    truth X (B, n_t) and estimates X_hat (B, n_f), internal orders).
    """

    def __init__(self, prep, dynamics=None, structure: Structure | None = None) -> None:
        self.prep = prep
        #: the model whose F is relinearised (default the filter's; the nonlinear truth of
        #: :mod:`navsofe.estimation.nonlinear_truth` passes the truth's) and its partition
        self.dyn = prep.problem.filter.system.dynamics if dynamics is None else dynamics
        self.structure = prep.sf if structure is None else structure
        self._cache: dict = {}
        self._masked: tuple | None = None
        #: the estimates propagate by the nonlinear truth's midpoint rule, Phi(e + x_hat/2) x_hat
        #: (set by the Monte Carlo when the truth is nonlinear), else Phi(e) x_hat
        self.midpoint = False

    def derivative(self, t: float, dt: float) -> TransitionDerivative | None:
        """dPhi/de and dQd/de over [t, t + dt] (model evaluated at the midpoint), cached."""
        tm = t + 0.5 * dt
        sens = self.dyn.trajectory_sensitivity(tm)
        if sens is None:
            return None
        idx, G = sens
        F, Qc = self.dyn.matrices(tm)
        return transition_derivative(F, Qc, dt, self.structure, idx, self._active(F, G, idx), self._cache,
                                     REUSE_TOLERANCE)

    def _active(self, F: np.ndarray, G: np.ndarray, idx=None) -> np.ndarray:
        """G on the entries of F that are nonzero on the reference trajectory (cached by the
        pattern): a coupling the model does not have there (the transport rate of a vehicle
        at rest) is not created by the relinearisation. Directions the model lists in
        ``unmasked_sensitivity`` (model indices; the LN-93's attitude terms, whose second-order
        couplings lie where the reference F is zero) are kept whole."""
        pat = F != 0
        hit = self._masked
        if hit is not None and hit[0] is G and np.array_equal(hit[1], pat):
            return hit[2]
        Gm = np.where(pat, G, 0.0)
        whole = getattr(self.dyn, "unmasked_sensitivity", ())
        if len(whole) and idx is not None:
            keep = np.isin(np.asarray(idx), np.asarray(whole))
            Gm[keep] = G[keep]
        Gm.setflags(write=False)
        self._masked = (G, pat, Gm)
        return Gm

    def __call__(self, t: float, dt: float, tr_f: Transition, X: np.ndarray, Xh: np.ndarray):
        deriv = self.derivative(t, dt)
        if deriv is None:
            return tr_f
        xh = Xh.astype(float)
        E = X @ self.prep.mapping_at(t).T - xh
        if self.midpoint:  # x_hat+ = Phi(e + x_hat/2) x_hat; the covariance's Jacobian weight 1/2
            return RunTransitions(tr_f, deriv, E + 0.5 * xh, jacobian_weight=0.5)
        return RunTransitions(tr_f, deriv, E)


def relinearization(prep) -> DynamicsRelinearization | None:
    """The EKF relinearisation of ``prep``'s filter dynamics, or None when its F does not
    depend on the trajectory (``trajectory_sensitivity`` returns None at t0)."""
    dyn = prep.problem.filter.system.dynamics
    if dyn.trajectory_sensitivity(prep.problem.t0) is None:
        return None
    return DynamicsRelinearization(prep)
