"""A nonlinear truth for Monte Carlo: each run's errors propagate on its own perturbed trajectory.

navsofe's default truth is the linear error model x+ = Phi(true trajectory) x + w (seed eq
2.21 discretised), which is exactly the linearised filter's model. MSOFE's truth is a general
nonlinear model (seed §2.6, §4.4): the INS indicates true + x, and its errors obey the exact
error dynamics dx/dt = f(true + x) - f(true) (+ noise). With a model whose F depends on the
trajectory (:meth:`~navsofe.estimation.system.Dynamics.trajectory_sensitivity`, G_k = dF/dx_k,
so that F(true + x) = F0 + sum_k x_k G_k is the Jacobian of f at true + x),

    f(true + x) - f(true) = int_0^1 F(true + s x) ds x = F(true + x/2) x   (exact for F linear in x),

so the state propagates with the transition evaluated at the midpoint of the true and the
INS trajectories, and the noise, which perturbs the run's own trajectory true + x, enters
through the Jacobian there:

    x_r+ = Phi(x_r / 2) x_r + w_r,   w_r ~ N(0, Qd(x_r)),
    Phi(y) = Phi0 + sum_k y_k dPhi_k,   Qd(y) = Qd0 + sum_k y_k dQd_k,

with dPhi_k, dQd_k the derivative tables of the EKF (:mod:`navsofe.estimation.ekf`, the same
compiled central differences, on the truth's partition), x_r at the step's start, and one
square root of Qd(x_r) per run and step (its own standard normals: the run's process-noise
stream, as the linear truth draws it). The EKF that faces this truth propagates its estimate
by the same rule (:func:`midpoint_estimates`, docs/engine.md "A nonlinear truth"); the Monte
Carlo forms its per-run transition at e + x_hat/2, the same sum, and propagates its covariance
with that step's Jacobian (:meth:`~navsofe.estimation.ekf.RunTransitions.covariance_transition`).
"""

from __future__ import annotations

import numpy as np

from navsofe.estimation.discretize import Transition
from navsofe.estimation.ekf import DynamicsRelinearization, RunTransitions, TransitionDerivative

__all__ = ["TRUTH_DYNAMICS", "NonlinearTruth", "nonlinear_truth", "midpoint_estimates", "run_noise"]

#: The truth's error dynamics: ``"linear"`` (x+ = Phi(true) x + w, the default) or
#: ``"nonlinear"`` (each run on its own trajectory, :class:`NonlinearTruth`).
TRUTH_DYNAMICS = ("linear", "nonlinear")


def _per_run(base: np.ndarray, deriv: np.ndarray, ek: np.ndarray) -> np.ndarray:
    """base + sum_k ek[b, k] deriv[k] for every run b."""
    return base + np.einsum("bk,kij->bij", ek, deriv)


def run_noise(base: Transition, deriv: TransitionDerivative, X: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Process noise (B, n) of every run from Qd(x_r) = Qd0 + sum_k x_rk dQd_k.

    Parameters
    ----------
    base : Transition
        The reference transition (internal order).
    deriv : TransitionDerivative
        Its derivative tables.
    X : ndarray, shape (B, n)
        The runs' truth states at the step's start (internal order).
    xi : ndarray, shape (B, n)
        Standard normals.

    Returns
    -------
    ndarray, shape (B, n)
        w_r = L_r xi_r on S (the coupled states and the drivers correlated with them), L_r a
        square root of Qd_S(x_r) on the states with noise (:func:`_scaled_root`: Cholesky on the
        reference's scale; the eigenvalue root there, negative eigenvalues zero, where a run's
        Qd lost definiteness), and sqrt(qd_dd) xi elsewhere.
    """
    c, n = base.nc, base.n
    ek = X[:, deriv.states]
    cc = _per_run(base.qd_cc, deriv.qd_cc, ek)
    cd = _per_run(base.qd_cd, deriv.qd_cd, ek)
    drv = np.flatnonzero(np.any(base.qd_cd != 0, axis=0) | np.any(deriv.qd_cd != 0, axis=(0, 1)))
    S = np.concatenate([np.arange(c), c + drv]).astype(int)
    B = X.shape[0]
    Q = np.zeros((B, len(S), len(S)))
    Q[:, :c, :c] = 0.5 * (cc + np.swapaxes(cc, 1, 2))
    Q[:, :c, c:] = cd[:, :, drv]
    Q[:, c:, :c] = np.swapaxes(cd[:, :, drv], 1, 2)
    Q[:, np.arange(c, len(S)), np.arange(c, len(S))] = base.qd_dd[drv]
    act = np.flatnonzero(np.diagonal(base.qd()[np.ix_(S, S)]) > 0)
    w = np.zeros_like(xi)
    La = _scaled_root(Q[:, act[:, None], act[None, :]], np.diagonal(base.qd()[np.ix_(S, S)])[act])
    Sa = S[act]
    w[:, Sa] = np.einsum("bij,bj->bi", La, xi[:, Sa])
    rest = np.setdiff1d(np.arange(c, n), S)
    w[:, rest] = xi[:, rest] * np.sqrt(np.maximum(base.qd_dd[rest - c], 0.0))
    return w


def _scaled_root(Qa: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Square roots L_r (B, a, a) of the runs' Qd_r, factored on the reference's scale.

    With D = diag(q0)^(1/2) (the reference Qd's variances, all positive), C_r = D^-1 Qd_r D^-1
    is factored by Cholesky; a run whose C_r is not positive definite gets the symmetric
    eigenvalue root of C_r with its negative eigenvalues set to zero. Qd(x) = Qd0 + sum_k
    x_k dQd_k is first order in x and not positive semidefinite in general: a state whose
    reference noise is itself second order in the trajectory (the LN-93's wander-angle error
    in flight, Qd ~ rho^2) changes sign with a velocity error of a fraction of the speed. An
    eigenvalue root of the unscaled Qd (eigenvalues 3.1 down to round-off, 1e-15, beside
    variances of 1e-36) gave such states the round-off: in ln93-fighter's first flight step up
    to 4.5e23 times their reference variance (481 times with this root, where Qd(x) itself
    spans -2670 to 457 times it), a wander-angle noise of 3e-9 rad per step where the
    reference's is 4e-20 (docs/engine.md "A nonlinear truth")."""
    d = np.sqrt(q0)
    C = Qa / d[:, None] / d[None, :]
    L = np.empty_like(C)
    for r in range(C.shape[0]):
        try:
            L[r] = np.linalg.cholesky(C[r])
        except np.linalg.LinAlgError:
            lam, V = np.linalg.eigh(0.5 * (C[r] + C[r].T))
            L[r] = V * np.sqrt(np.clip(lam, 0.0, None))[None, :]
    return L * d[:, None]


class NonlinearTruth:
    """The truth's propagation on each run's own trajectory (module docstring).

    Parameters
    ----------
    prep : Prepared
        The prepared problem; its truth dynamics must depend on the trajectory
        (``trajectory_sensitivity``), else the truth stays linear (:func:`nonlinear_truth`).
    """

    def __init__(self, prep) -> None:
        self.relin = DynamicsRelinearization(prep, prep.problem.truth.dynamics, prep.st)

    def step(self, t: float, h: float, tr: Transition, X: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """x_r+ = Phi(x_r / 2) x_r + w_r, w_r ~ N(0, Qd(x_r)) over [t, t + h] for X (B, n_t)."""
        deriv = self.relin.derivative(t, h)
        if deriv is None:
            return tr.propagate_states(X) + tr.draw_noise(xi)
        mid = RunTransitions(tr, deriv, 0.5 * X)
        return mid.propagate_states(X) + run_noise(tr, deriv, X, xi)


def nonlinear_truth(prep) -> NonlinearTruth | None:
    """The nonlinear truth of ``prep`` when its problem asks for one (``truth_dynamics =
    "nonlinear"``) and the truth's F depends on the trajectory; None otherwise."""
    if getattr(prep.problem, "truth_dynamics", "linear") != "nonlinear":
        return None
    if prep.problem.truth.dynamics.trajectory_sensitivity(prep.problem.t0) is None:
        return None
    return NonlinearTruth(prep)


def midpoint_estimates(tr_f, Xh_prev: np.ndarray, Xh_next: np.ndarray) -> np.ndarray:
    """The EKF's estimates propagated by the nonlinear truth's rule.

    The filter's trajectory is true + e (INS minus estimate, e = x - x_hat), the INS's is
    true + x; the estimate's exact propagation is f(true + x) - f(true + e) = F(true + e +
    x_hat / 2) x_hat, i.e. Phi(e) x_hat (what the per-run filter computed, ``Xh_next``) plus
    (1/2) sum_k x_hat_k dPhi_k x_hat on the coupled rows. The Monte Carlo computes the same as
    Phi(e + x_hat/2) x_hat (:class:`~navsofe.estimation.ekf.DynamicsRelinearization` with
    ``midpoint``); this is the reference its test compares with.

    Parameters
    ----------
    tr_f : RunTransitions or Transition
        The filter's per-run transitions of the step (a plain Transition: no correction).
    Xh_prev, Xh_next : ndarray, shape (B, n_f)
        Estimates at the step's start and Phi(e_r) x_hat_r.

    Returns
    -------
    ndarray
        Xh_next plus the correction (same dtype).
    """
    if not isinstance(tr_f, RunTransitions) or tr_f.deriv is None:
        return Xh_next
    d, c = tr_f.deriv, tr_f.nc
    xh = np.asarray(Xh_prev, dtype=float)
    half = 0.5 * xh[:, d.states]
    corr = np.einsum("bk,kij,bj->bi", half, d.phi_cc, xh[:, :c]) + np.einsum("bk,kij,bj->bi", half, d.phi_cd, xh[:, c:])
    out = np.array(Xh_next, copy=True)
    out[:, :c] += corr.astype(out.dtype)
    return out
