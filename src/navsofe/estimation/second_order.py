"""The EKF's second-order terms against the nonlinear truth (the Gaussian second-order filter).

Against the nonlinear truth (:mod:`navsofe.estimation.nonlinear_truth`) a run's truth obeys
x+ = Phi(x/2) x and its EKF x_hat+ = Phi(e + x_hat/2) x_hat (e = x - x_hat), so that, exactly
for the second-order model, with B(a, b) = sum_k a_k dPhi_k b (dPhi_k the derivative tables, k
over the trajectory states) and Phi_J = Phi(e + x_hat/2) - J(x_hat)/2 the filter's covariance
transition (:meth:`~navsofe.estimation.ekf.RunTransitions.covariance_transition`, the Jacobian
at the filter's own trajectory),

    e+ = Phi0 e + B(e, e)/2 + (B(x_hat, e) - B(e, x_hat))/2 = Phi_J e - B(e, e)/2.

Phi_J is what the filter knows (its trajectory); given its information e ~ N(0, P). The
first-order EKF keeps Phi_J e and drops the remainder -B(e, e)/2, whose mean and covariance
for Gaussian e (Isserlis' theorem) are, with D_k the coupled rows of dPhi_k,

    b(P) = -(1/2) sum_k D_k P[:, k],
    Q2(D, P) = Cov(B(e, e)/2) = (1/4) sum_kl [ P_kl D_k P D_l^T + (D_k P)[:, l] (D_l P)[:, k]^T ]:

the Gaussian second-order filter's bias correction of the estimate and its added covariance
(Athans, Wishner & Bertolini 1968, IEEE TAC 13(5) 504-514; Gelb 1974, *Applied Optimal
Estimation* §6.1; Maybeck 1982, *Stochastic Models, Estimation and Control* vol. 2 §12.3: for
component i, (1/2) tr(H_i P) and (1/2) tr(H_i P H_j P) with H_i its Hessian). The estimate
gets x_hat+ += b(P) at every step (P at the step's start).

Between two measurement updates e changes little (the attitude errors that carry the
LN-93's second-order terms move by omega x dphi dt), so the steps' remainders are almost
fully correlated: over N steps their sum has N^2 times one step's covariance, not N times.
The remainders are therefore accumulated as one quadratic form in the error at the last
update, A_j = Phi0_cc A_{j-1} + D_j (the reference transition's coupled rows), and each step adds
the increment Q2(A_j, P_u) - Phi0_cc Q2(A_{j-1}, P_u) Phi0_cc^T with P_u the run's covariance
after the last update: the Gaussian second-order filter applied to the map from one update to
the next. The accumulation restarts at every update epoch and reset.

Scenario key ``[filter] second_order``: ``"auto"`` (on for the EKF against the nonlinear
truth, the only case where its error has a second-order remainder: against the linear truth
e+ = Phi_J e exactly), ``"on"``, ``"off"``. docs/engine.md "The EKF's second-order terms".
"""

from __future__ import annotations

import numpy as np

__all__ = ["SECOND_ORDER", "SecondOrderTerm", "remainder_bias", "remainder_covariance", "second_order_applies"]

#: The choices of ``[filter] second_order``.
SECOND_ORDER = ("auto", "on", "off")


def second_order_applies(setting: str, linearization: str, nonlinear_truth: bool) -> bool:
    """Whether the Monte Carlo EKF adds the second-order covariance term.

    Parameters
    ----------
    setting : {"auto", "on", "off"}
        ``FilterDesign.second_order``.
    linearization : str
        ``"estimate"`` (the EKF) or ``"nominal"`` (never: the linearised filter is unchanged).
    nonlinear_truth : bool
        The truth's errors propagate on their own trajectories.

    Returns
    -------
    bool
        ``"on"``, or ``"auto"`` with a nonlinear truth, for the EKF.
    """
    if linearization != "estimate" or setting == "off":
        return False
    return setting == "on" or nonlinear_truth


def remainder_bias(D: np.ndarray, states: np.ndarray, P: np.ndarray) -> np.ndarray:
    """b(P) = E[-(1/2) sum_k e_k D_k e] = -(1/2) sum_k D_k P[:, k] for e ~ N(0, P_r), every run.

    Parameters
    ----------
    D : ndarray, shape (m, c, n)
        The step's quadratic form, coupled rows (module docstring).
    states : ndarray of int, shape (m,)
        Internal indices of the trajectory states.
    P : ndarray, shape (B, n, n)
        The runs' covariances at the step's start.

    Returns
    -------
    ndarray, shape (B, c)
        The correction added to the runs' propagated estimates (coupled states).
    """
    act = np.flatnonzero(np.any(D != 0, axis=(1, 2)))
    if len(act) == 0:
        return np.zeros((P.shape[0], D.shape[1]))
    cols = np.flatnonzero(np.any(D[act] != 0, axis=(0, 1)))
    Psk = np.take(np.take(P, cols, axis=1), np.asarray(states)[act], axis=2)  # (B, s, a)
    return -0.5 * np.einsum("kcs,bsk->bc", D[act][:, :, cols], Psk)


def remainder_covariance(D: np.ndarray, states: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Q2(D, P) = Cov((1/2) sum_k e_k D_k e) for e ~ N(0, P_r), every run r (module docstring).

    Parameters
    ----------
    D : ndarray, shape (m, c, n)
        The quadratic form's coupled rows, one (c, n) block per trajectory state.
    states : ndarray of int, shape (m,)
        Internal indices of the trajectory states (the e_k of D_k).
    P : ndarray, shape (B, n, n)
        The runs' covariances (internal order).

    Returns
    -------
    ndarray, shape (B, c, c)
        (1/4) sum_kl [P_kl D_k P D_l^T + (D_k P)_{:,l} (D_l P)_{:,k}^T], evaluated on the
        directions k and columns where D is nonzero.
    """
    B, c = P.shape[0], D.shape[1]
    act = np.flatnonzero(np.any(D != 0, axis=(1, 2)))
    out = np.zeros((B, c, c))
    if len(act) == 0:
        return out
    cols = np.flatnonzero(np.any(D[act] != 0, axis=(0, 1)))
    Da = np.ascontiguousarray(D[act][:, :, cols])  # (a, c, s)
    a, s = len(act), len(cols)
    sa = np.asarray(states)[act]
    Pc = np.take(P, cols, axis=1)
    Pss = np.take(Pc, cols, axis=2)
    Psk = np.take(Pc, sa, axis=2)  # (B, s, a)
    Pkk = P[:, sa[:, None], sa[None, :]]  # (B, a, a)
    M = np.matmul(Da.reshape(a * c, s), Pss).reshape(B, a, c, s)  # D_k P on the columns
    W = (Pkk @ Da.reshape(a, c * s)).reshape(B, a, c, s)  # sum_l P_kl D_l
    Mf = M.transpose(0, 2, 1, 3).reshape(B, c, a * s)
    Wf = W.transpose(0, 2, 1, 3).reshape(B, c, a * s)
    t1 = Mf @ np.swapaxes(Wf, 1, 2)
    S = np.matmul(Da[None], Psk[:, None])  # (B, a, c, a): S[b, k, :, l] = (D_k P)_{:, l}
    S1 = S.transpose(0, 2, 1, 3).reshape(B, c, a * a)  # [k, l]
    S2 = S.transpose(0, 2, 3, 1).reshape(B, c, a * a)  # [l, k] -> S[b, l, :, k] in slot (k, l)
    t2 = S1 @ np.swapaxes(S2, 1, 2)
    Q = 0.25 * (t1 + t2)
    return 0.5 * (Q + np.swapaxes(Q, 1, 2))


class SecondOrderTerm:
    """The second-order terms of one block of runs: the bias and the accumulated covariance
    (module docstring).

    Call :meth:`increment` at every propagation step with the step's per-run transitions and
    the runs' covariances at the step's start; :meth:`restart` at every update epoch and
    reset.
    """

    def __init__(self) -> None:
        self.restart()

    def restart(self) -> None:
        """Start a new accumulation (after an update epoch or a reset)."""
        self._acc: np.ndarray | None = None
        self._states: np.ndarray | None = None
        self._P_u: np.ndarray | None = None
        self._Q_prev: np.ndarray | None = None

    def increment(self, trf, P: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(b (B, c), dQ (B, c, c)): the correction of the estimates and the covariance to add
        to the coupled block after this step, or None.

        Parameters
        ----------
        trf : RunTransitions or Transition
            The step's filter transitions (their ``deriv`` and reference ``base``); a plain
            Transition (no trajectory dependence) adds nothing.
        P : ndarray, shape (B, n, n)
            The runs' covariances at the step's start.
        """
        deriv = getattr(trf, "deriv", None)
        if deriv is None or len(deriv.states) == 0:
            return None
        D = np.concatenate([np.asarray(deriv.phi_cc, float), np.asarray(deriv.phi_cd, float)], axis=2)
        if self._acc is None or self._states is None or not np.array_equal(self._states, deriv.states):
            self.restart()
            self._P_u = np.asarray(P, dtype=float).copy()
            self._states = np.asarray(deriv.states)
            acc, q_old = D, 0.0
        else:
            phi_cc = np.asarray(trf.base.phi_cc, dtype=float)
            acc = np.einsum("ij,kjn->kin", phi_cc, self._acc) + D
            q_old = phi_cc @ self._Q_prev @ phi_cc.T
        Q = remainder_covariance(acc, self._states, self._P_u)
        self._acc, self._Q_prev = acc, Q
        return remainder_bias(D, self._states, np.asarray(P, dtype=float)), Q - q_old
