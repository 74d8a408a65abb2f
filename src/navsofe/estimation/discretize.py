"""Discretisation of dx/dt = F x + w, E[w w^T] = Qc delta: the transition Phi and noise Qd.

Reference (dense): Van Loan (1978). With M = [[-F, Qc], [0, F^T]] dt and E = expm(M),
Phi = E22^T and Qd = Phi E12.

Navigation error models are mostly biases and first-order Markov processes that drive a
small coupled core. The states are split into

* the *coupled* set C: every state whose row of F or Qc has an off-diagonal entry;
* the *diagonal* set D: the rest. A D state obeys dx_i/dt = lambda_i x_i + w_i
  (a bias when lambda_i = 0) and may drive C through F[C, D].

In the internal order (C first, then D) Phi = [[Phi_cc, Phi_cd], [0, diag(exp(lambda dt))]].
Exact formulas:

* Phi_cc = expm(F_cc dt);
* Phi_cd[:, j] = Psi(lambda_j) F_cd[:, j], with
  Psi(lambda) = int_0^dt expm(F_cc (dt - s)) exp(lambda s) ds, the top-right block of
  expm([[F_cc, I], [0, lambda I]] dt), computed once for each distinct lambda;
* Qd on S = C + {noisy D states that drive C} by Van Loan on that subsystem only;
* Qd_ii = q_i (exp(2 lambda_i dt) - 1) / (2 lambda_i) (q_i dt for a random walk) for the
  other noisy D states.

The results equal the dense Van Loan reference to rounding; the tests check 1e-9 relative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class Structure:
    """Partition of the states into the coupled set C and the diagonal set D.

    Parameters
    ----------
    order : ndarray of int, shape (n,)
        Internal position -> model state index: the C states first, then D.
    nc : int
        Number of coupled states (the first ``nc`` of ``order``).
    """

    order: np.ndarray  # internal position -> model state index
    nc: int

    @property
    def n(self) -> int:
        """Number of states."""
        return len(self.order)

    @property
    def inverse(self) -> np.ndarray:
        """Model state index -> internal position."""
        inv = np.empty_like(self.order)
        inv[self.order] = np.arange(len(self.order))
        return inv

    @staticmethod
    def detect(F: np.ndarray, Qc: np.ndarray, force_coupled: np.ndarray | None = None) -> Structure:
        """The partition of (F, Qc): a state is coupled when its row of F or Qc (or its column
        of Qc) has an off-diagonal entry, or ``force_coupled`` (n,) marks it."""
        n = F.shape[0]
        off = ~np.eye(n, dtype=bool)
        coupled = np.any((F != 0) & off, axis=1) | np.any((Qc != 0) & off, axis=1)
        coupled |= np.any((Qc != 0) & off, axis=0)
        if force_coupled is not None:
            coupled |= force_coupled
        c = np.flatnonzero(coupled)
        d = np.flatnonzero(~coupled)
        return Structure(np.concatenate([c, d]).astype(int), int(len(c)))

    @staticmethod
    def dense(n: int) -> Structure:
        """Every state coupled, model order (the dense reference)."""
        return Structure(np.arange(n), n)

    def permute(self, A: np.ndarray) -> np.ndarray:
        """A model-ordered matrix (n, n) in internal order."""
        n = len(self.order)
        flat = self.__dict__.get("_flat")
        if flat is None:
            flat = (self.order[:, None] * n + self.order[None, :]).ravel()
            object.__setattr__(self, "_flat", flat)
        return np.asarray(A).reshape(-1).take(flat).reshape(n, n)

    def check(self, F: np.ndarray, Qc: np.ndarray) -> bool:
        """True when F and Qc (model order) still fit this structure."""
        Fi = self.permute(F)
        Qi = self.permute(Qc)
        dd = Fi[self.nc :, :]
        off = dd.copy()
        off[:, self.nc :] -= np.diag(np.diagonal(Fi[self.nc :, self.nc :]))
        if np.any(off != 0):
            return False
        qd = Qi[self.nc :, :].copy()
        qd[:, self.nc :] -= np.diag(np.diagonal(Qi[self.nc :, self.nc :]))
        return not np.any(qd != 0)


class Transition:
    """Phi and Qd of one step in internal order, in block form, with fast products.

    Parameters
    ----------
    nc : int
        Number of coupled states.
    phi_cc : ndarray, shape (nc, nc)
        Phi on the coupled states.
    phi_cd : ndarray, shape (nc, nd)
        How the diagonal states drive the coupled ones over the step.
    lam : ndarray, shape (nd,)
        Diagonal of Phi_dd, exp(lambda dt).
    qd_cc, qd_cd : ndarray, shapes (nc, nc), (nc, nd)
        Blocks of Qd (states' units squared).
    qd_dd : ndarray, shape (nd,)
        Diagonal of Qd_dd.
    has_qcd : bool, optional
        Whether qd_cd has a nonzero entry (computed when omitted).
    has_cd : bool, optional
        Whether phi_cd has a nonzero entry (computed when omitted).

    References
    ----------
    Seed eq 2.25 in discrete form: P+ = Phi P Phi^T + Qd (:meth:`propagate_cov`).
    """

    def __init__(self, nc, phi_cc, phi_cd, lam, qd_cc, qd_cd, qd_dd, has_qcd: bool | None = None,
                 has_cd: bool | None = None):
        self.nc = nc
        self.phi_cc = phi_cc
        self.phi_cd = phi_cd
        self.lam = lam
        self.qd_cc = qd_cc
        self.qd_cd = qd_cd
        self.qd_dd = qd_dd
        self.has_cd = bool(np.any(phi_cd)) if has_cd is None else has_cd
        self.has_qcd = bool(np.any(qd_cd)) if has_qcd is None else has_qcd
        self._sqrt = None
        self._sqrt_source = None
        self._phi_c = None
        self._basis = None

    @property
    def n(self) -> int:
        """Number of states."""
        return self.nc + len(self.lam)

    def phi(self) -> np.ndarray:
        """Dense Phi (internal order)."""
        n, c = self.n, self.nc
        P = np.zeros((n, n))
        P[:c, :c] = self.phi_cc
        P[:c, c:] = self.phi_cd
        P[c:, c:] = np.diag(self.lam)
        return P

    def qd(self) -> np.ndarray:
        """Dense Qd (internal order)."""
        n, c = self.n, self.nc
        Q = np.zeros((n, n))
        Q[:c, :c] = self.qd_cc
        Q[:c, c:] = self.qd_cd
        Q[c:, :c] = self.qd_cd.T
        Q[c:, c:] = np.diag(self.qd_dd)
        return Q

    def left(self, X: np.ndarray) -> np.ndarray:
        """Phi @ X for X (n, k)."""
        c = self.nc
        out = np.empty_like(X)
        out[:c] = self.phi_cc @ X[:c]
        if self.has_cd:
            out[:c] += self.phi_cd @ X[c:]
        out[c:] = self.lam[:, None] * X[c:]
        return out

    def right_t(self, X: np.ndarray) -> np.ndarray:
        """X @ Phi^T for X (k, n)."""
        c = self.nc
        out = np.empty_like(X)
        out[:, :c] = X[:, :c] @ self.phi_cc.T
        if self.has_cd:
            out[:, :c] += X[:, c:] @ self.phi_cd.T
        out[:, c:] = X[:, c:] * self.lam[None, :]
        return out

    def _prepare(self) -> None:
        if self._phi_c is None:
            self._phi_c = np.hstack([self.phi_cc, self.phi_cd])
            self._lamlam = np.outer(self.lam, self.lam)

    def sandwich(self, P: np.ndarray) -> np.ndarray:
        """Phi P Phi^T for symmetric P (n, n) or a batch (..., n, n), block by block.

        With Phi_c = [Phi_cc, Phi_cd] (the coupled rows) and R = Phi_c P:
        P'_cc = R Phi_c^T, P'_cd = R_d diag(lam), P'_dd = P_dd * (lam lam^T).
        """
        self._prepare()
        c = self.nc
        out = np.empty_like(P)
        R = self._phi_c @ P
        pcc = R @ self._phi_c.T
        out[..., :c, :c] = 0.5 * (pcc + np.swapaxes(pcc, -1, -2))
        pcd = R[..., c:] * self.lam
        out[..., :c, c:] = pcd
        out[..., c:, :c] = np.swapaxes(pcd, -1, -2)
        np.multiply(P[..., c:, c:], self._lamlam, out=out[..., c:, c:])
        return out

    def propagate_cov(self, P: np.ndarray) -> np.ndarray:
        """Phi P Phi^T + Qd (P symmetric, (n, n) or a batch (..., n, n))."""
        out = self.sandwich(P)
        c = self.nc  # + Qd block by block (the same sums as the dense Qd, without forming it)
        out[..., :c, :c] += self.qd_cc
        if self.has_qcd:
            out[..., :c, c:] += self.qd_cd
            out[..., c:, :c] += self.qd_cd.T
        d = np.arange(c, self.n)
        out[..., d, d] += self.qd_dd
        return out

    def astype(self, dtype) -> Transition:
        """A copy with every array cast to ``dtype`` (single-precision filters)."""
        return Transition(
            self.nc, *(np.asarray(a, dtype=dtype) for a in (
                self.phi_cc, self.phi_cd, self.lam, self.qd_cc, self.qd_cd, self.qd_dd))
        )

    def propagate_states(self, X: np.ndarray) -> np.ndarray:
        """Batch of state vectors X (runs, n) -> X Phi^T."""
        return self.right_t(X)

    def noise_sqrt(self) -> tuple[np.ndarray, np.ndarray]:
        """(L_cc, sqrt_dd): a square root of Qd for drawing exact process noise.

        Qd_S (S = C and the noisy drivers, which is where qd_cd is nonzero) is factored as a
        whole; the other diagonal states use sqrt(qd_dd). Returns L (nS, nS), the internal
        indices S, and the remaining diagonal states with their standard deviations.
        """
        if self._sqrt is None and self._sqrt_source is not None:
            self._sqrt_source()  # a window of steps computes all of theirs at once
        if self._sqrt is None:
            c = self.nc
            nz_cd = np.flatnonzero(np.any(self.qd_cd != 0, axis=0))
            S = np.concatenate([np.arange(c), c + nz_cd]).astype(int)
            Q = self.qd()
            QS = Q[np.ix_(S, S)]
            L = _psd_sqrt(QS)
            rest = np.setdiff1d(np.arange(c, self.n), S)
            sd = np.sqrt(np.maximum(self.qd_dd[rest - c], 0.0))
            self._sqrt = (L, S, rest, sd)
        return self._sqrt

    def draw_noise(self, xi: np.ndarray) -> np.ndarray:
        """Process noise samples (runs, n) from standard normals xi (runs, n)."""
        L, S, rest, sd = self.noise_sqrt()
        w = np.zeros_like(xi)
        w[:, S] = xi[:, S] @ L.T
        w[:, rest] = xi[:, rest] * sd
        return w


def _psd_sqrt(Q: np.ndarray) -> np.ndarray:
    """A matrix L with L L^T = Q for symmetric positive semi-definite Q."""
    if Q.size == 0:
        return Q.copy()
    active = np.diagonal(Q) > 0
    L = np.zeros_like(Q)
    if not np.any(active):
        return L
    idx = np.flatnonzero(active)
    Qa = Q[np.ix_(idx, idx)]
    try:
        La = np.linalg.cholesky(Qa)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(0.5 * (Qa + Qa.T))
        La = V * np.sqrt(np.clip(w, 0.0, None))
    L[np.ix_(idx, idx)] = La
    return L


def van_loan(F: np.ndarray, Qc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Dense Van Loan discretisation, the reference the block form is tested against.

    Parameters
    ----------
    F : ndarray, shape (n, n)
        Dynamics matrix [1/s] (seed eq 2.21).
    Qc : ndarray, shape (n, n)
        Noise spectral density G Q G^T (states' units squared per second).
    dt : float
        Step [s].

    Returns
    -------
    Phi : ndarray, shape (n, n)
        Transition matrix expm(F dt).
    Qd : ndarray, shape (n, n)
        Discrete noise covariance int_0^dt Phi(s) Qc Phi(s)^T ds (states' units squared).

    References
    ----------
    Van Loan (1978): with M = [[-F, Qc], [0, F^T]] dt and E = expm(M), Phi = E22^T and
    Qd = Phi E12; the discrete form of the seed's eq 2.25.
    """
    n = F.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = Qc
    M[n:, n:] = F.T
    E = expm(M * dt)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


def discretize(F: np.ndarray, Qc: np.ndarray, dt: float, structure: Structure) -> Transition:
    """Exact block discretisation of (F, Qc) over one step (see the module docstring).

    Parameters
    ----------
    F : ndarray, shape (n, n)
        Dynamics matrix [1/s], model order.
    Qc : ndarray, shape (n, n)
        Noise spectral density (states' units squared per second), model order.
    dt : float
        Step [s].
    structure : Structure
        The coupled/diagonal partition (internal order).

    Returns
    -------
    Transition
        Phi and Qd in internal order and block form; equal to :func:`van_loan` to rounding.

    References
    ----------
    Van Loan (1978) on the coupled set; closed forms for the diagonal (bias and first-order
    Markov) states; seed eqs 2.21–2.25.
    """
    Fi = structure.permute(np.asarray(F, dtype=float))
    Qi = structure.permute(np.asarray(Qc, dtype=float))
    c = structure.nc
    n = structure.n
    A = Fi[:c, :c]
    B = Fi[:c, c:]
    lam_c = np.diagonal(Fi[c:, c:]).copy()
    q_d = np.diagonal(Qi[c:, c:]).copy()
    lam = np.exp(lam_c * dt)

    # Diagonal-state noise, closed form.
    with np.errstate(divide="ignore", invalid="ignore"):
        x = 2.0 * lam_c * dt
        factor = np.where(np.abs(x) > 1e-8, np.expm1(x) / np.where(lam_c != 0, 2.0 * lam_c, 1.0),
                          dt * (1.0 + x / 2.0 + x * x / 6.0))
    qd_dd = q_d * factor

    drives = np.any(B != 0, axis=0)
    noisy_drivers = np.flatnonzero(drives & (q_d != 0))
    phi_cd = np.zeros((c, n - c))
    qd_cd = np.zeros((c, n - c))

    if c == 0:
        return Transition(0, np.zeros((0, 0)), phi_cd, lam, np.zeros((0, 0)), qd_cd, qd_dd)

    # Van Loan on S = C + noisy drivers gives Phi_SS and Qd_SS exactly; the entries that
    # are zero by structure are set to zero (expm leaves ~1e-13 relative round-off there,
    # which would give an exactly-zero state a fake coupling).
    S = np.concatenate([np.arange(c), c + noisy_drivers]).astype(int)
    F_S, Q_S = Fi[np.ix_(S, S)], Qi[np.ix_(S, S)]
    Phi_S, Qd_S = van_loan(F_S, Q_S, dt)
    reach_S = reachability(F_S)
    Phi_S = np.where(reach_S, Phi_S, 0.0)
    Qd_S = np.where(_noise_pattern(reach_S, Q_S), Qd_S, 0.0)
    reach = reach_S[:c, :c]
    phi_cc = Phi_S[:c, :c]
    qd_cc = Qd_S[:c, :c]
    if len(noisy_drivers):
        phi_cd[:, noisy_drivers] = Phi_S[:c, c:]
        qd_cd[:, noisy_drivers] = Qd_S[:c, c:]
        qd_dd[noisy_drivers] = np.diagonal(Qd_S)[c:]

    # Noise-free drivers: group by lambda, Psi(lambda) from one (2c x 2c) exponential each.
    quiet = np.flatnonzero(q_d == 0)
    psis: dict[float, np.ndarray] = {}
    if len(quiet):
        keys = np.round(lam_c[quiet] * dt, 14)
        for key in np.unique(keys):
            cols = quiet[keys == key]
            if not np.any(B[:, cols]):
                continue
            psis[float(key)] = np.where(reach, _psi(A, lam_c[cols[0]], dt), 0.0)
            phi_cd[:, cols] = psis[float(key)] @ B[:, cols]
    tr = Transition(c, phi_cc, phi_cd, lam, 0.5 * (qd_cc + qd_cc.T), qd_cd, qd_dd)
    tr._basis = (dt, A.copy(), lam_c, Qi, noisy_drivers, B[:, noisy_drivers].copy(), quiet, psis)
    return tr


def reachability(F: np.ndarray) -> np.ndarray:
    """Which entries of expm(F dt) can be nonzero.

    Parameters
    ----------
    F : ndarray, shape (n, n)
        Dynamics matrix.

    Returns
    -------
    ndarray of bool, shape (n, n)
        R[i, j] true when state j can influence state i through F (a path j -> ... -> i along
        nonzero entries, or i = j): the transitive closure, by repeated squaring.
    """
    n = F.shape[0]
    R = (F != 0) | np.eye(n, dtype=bool)
    while True:
        R2 = (R.astype(np.int64) @ R.astype(np.int64)) > 0
        if np.array_equal(R2, R):
            return R
        R = R2


def _noise_pattern(reach: np.ndarray, Qc: np.ndarray) -> np.ndarray:
    """Entries of Qd = int Phi Qc Phi^T that can be nonzero: R Qpat R^T."""
    R = reach.astype(np.int64)
    return (R @ (Qc != 0).astype(np.int64) @ R.T) > 0


def _psi(A: np.ndarray, lam: float, dt: float) -> np.ndarray:
    """Psi(lambda) = int_0^dt expm(A (dt - s)) exp(lambda s) ds (top-right block of an expm)."""
    c = A.shape[0]
    M = np.zeros((2 * c, 2 * c))
    M[:c, :c] = A
    M[:c, c:] = np.eye(c)
    M[c:, c:] = lam * np.eye(c)
    return expm(M * dt)[:c, c:]


class Discretizer:
    """Discretises a model step by step, reusing the last result when F, Qc and dt repeat.

    Parameters
    ----------
    structure : Structure
        The model's coupled/diagonal partition.
    time_invariant : bool
        F and Qc never change: one :class:`Transition` per step length is kept.

    Call it as ``discretizer(F, Qc, dt) -> Transition`` (F, Qc model-ordered, dt [s]). A
    time-varying F that changes only where noise-free diagonal states drive the coupled core
    (the LN-93 trend terms, seed Table C.2) reuses Phi_cc, Qd and Psi(lambda).
    """

    def __init__(self, structure: Structure, time_invariant: bool = False) -> None:
        self.structure = structure
        self.time_invariant = time_invariant
        self._cache: dict[float, Transition] = {}
        self._last_key: tuple | None = None
        self._last: Transition | None = None
        self._last_qc: np.ndarray | None = None
        self._groups: dict[bytes, list] = {}
        self._allowed: np.ndarray | None = None

    def __call__(self, F: np.ndarray, Qc: np.ndarray, dt: float) -> Transition:
        dt = float(round(dt, 12))
        if self.time_invariant:
            tr = self._cache.get(dt)
            if tr is None:
                tr = discretize(F, Qc, dt, self.structure)
                self._cache[dt] = tr
            return tr
        if self._last is not None and self._last_key[0] == dt and (
                Qc is self._last_qc or np.array_equal(self._last_key[2], Qc)):
            changed = F != self._last_key[1]
            if not changed.any():
                return self._last
            fast = self._update_driver_columns(F, changed)
            if fast is not None:
                self._last_key = (dt, np.array(F, copy=True), self._last_key[2])
                self._last = fast
                return fast
        if not self.structure.check(F, Qc):
            raise RuntimeError(
                "the model's F/Qc gained couplings outside the structure detected at the start; "
                "declare them with a coupled_states() method on the Dynamics"
            )
        tr = discretize(F, Qc, dt, self.structure)
        self._groups = {}  # their Psi(lambda) belong to the previous basis (dt, F_cc)
        self._last_key = (dt, np.array(F, copy=True), np.array(Qc, copy=True))
        # a read-only Qc cannot change in place: the next call may compare it by identity
        self._last_qc = Qc if not Qc.flags.writeable else None
        self._last = tr
        return tr

    def _update_driver_columns(self, F: np.ndarray, changed: np.ndarray) -> Transition | None:
        """Fast path for a model whose F changed only where noise-free diagonal states drive
        the coupled core (the LN-93 trend terms C_ij t, seed Table C.2), with Qc and dt as before.

        Phi_cc, Qd and Psi(lambda) are reused and only the changed columns of Phi_cd are
        recomputed, Phi_cd[:, j] = Psi(lambda_j) F_cd[:, j] (exact: Phi_cd is linear in F_cd
        for these columns). Returns None when the fast path does not apply.
        """
        prev = self._last
        basis = getattr(prev, "_basis", None)
        if basis is None:
            return None
        st = self.structure
        c = st.nc
        if self._allowed is None:
            dt0, A0, lam0, Q0, noisy, Bn0, quiet, psis = basis
            allowed = np.zeros(F.shape, dtype=bool)
            allowed[np.ix_(st.order[:c], st.order[c + quiet])] = True
            self._allowed = allowed
        if (changed & ~self._allowed).any():
            return None
        cols_model = np.flatnonzero(changed.any(axis=0))
        groups = self._groups.get(cols_model.tobytes())
        if groups is None:
            groups = self._groups[cols_model.tobytes()] = self._driver_groups(cols_model, basis)
        phi_cd = prev.phi_cd.copy()
        for psi, cols, block in groups:
            phi_cd[:, cols] = psi @ F.take(block)
        tr = Transition(c, prev.phi_cc, phi_cd, prev.lam, prev.qd_cc, prev.qd_cd, prev.qd_dd, has_qcd=prev.has_qcd)
        tr._basis = basis
        return tr

    def _driver_groups(self, cols_model: np.ndarray, basis) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """For changed model columns: (Psi(lambda), internal D positions, flat indices of the
        F_cd block) per distinct lambda."""
        st = self.structure
        c = st.nc
        dt0, A0, lam0, _Q0, _noisy, _Bn0, _quiet, psis = basis
        cols = st.inverse[cols_model] - c  # positions within D
        keys = np.round(lam0[cols] * dt0, 14)
        rows = st.order[:c]
        n = st.n
        out = []
        for key in np.unique(keys):
            psi = psis.get(float(key))
            if psi is None:
                psi = psis[float(key)] = np.where(reachability(A0), _psi(A0, lam0[cols[keys == key][0]], dt0), 0.0)
            sel = keys == key
            block = rows[:, None] * n + cols_model[sel][None, :]
            out.append((psi, cols[sel], block))
        return out
