"""A step-by-step Kalman filter over recorded data, and the Rauch–Tung–Striebel smoother.

The simulation modes (covariance, Monte Carlo) drive the filter from a time line; processing
real data needs the same filter driven by the data: propagate with a
:class:`~navsofe.estimation.discretize.Transition`, update with scalar measurements (Bierman UD
or Joseph, residual monitoring), and optionally record what the smoother needs. The same
discretisation and update functions are used as in the simulations.

RTS smoother (Rauch, Tung & Striebel 1965; Maybeck 1982 §8.5): with the filtered x_k|k, P_k|k,
the predictions x_k+1|k, P_k+1|k and the transitions Phi_k,

    C_k = P_k|k Phi_k^T P_k+1|k^-1
    x_k|N = x_k|k + C_k (x_k+1|N - x_k+1|k)
    P_k|N = P_k|k + C_k (P_k+1|N - P_k+1|k) C_k^T.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from navsofe.estimation import _kernels
from navsofe.estimation.discretize import Transition
from navsofe.estimation.ud import joseph_update, ud_factor, ud_to_cov, ud_update_inplace
from navsofe.estimation.whitening import decorrelate


@dataclass
class ScalarResult:
    """Outcome of one scalar update: the residual and its predicted sigma sqrt(h P h^T + r)
    (measurement units), and whether residual monitoring accepted it."""

    residual: float
    sigma: float
    accepted: bool


@dataclass
class _Record:
    t: float
    x_pred: np.ndarray
    P_pred: np.ndarray
    x_filt: np.ndarray
    P_filt: np.ndarray
    phi: np.ndarray | None  # transition from the previous record to this one


class SequentialFilter:
    """Kalman filter state (x, P) advanced by :meth:`predict` and :meth:`update_scalar`.

    Parameters
    ----------
    x0 : ndarray, shape (n,)
        Initial estimate (states' units).
    P0 : ndarray, shape (n, n)
        Initial covariance (states' units squared).
    method : {"ud", "joseph"}
        Scalar update: Bierman's on the U-D factors of P (seed eqs 2.34–2.43) or the Joseph
        form.
    record : bool
        Keep what the RTS smoother needs at every :meth:`mark` call.

    References
    ----------
    Seed §2.6: propagation eqs 2.24–2.25, update eqs 2.31–2.43.
    """

    def __init__(self, x0: np.ndarray, P0: np.ndarray, method: str = "ud", record: bool = False) -> None:
        self.x = np.array(x0, dtype=float)
        self.P = np.array(P0, dtype=float)
        self.method = method
        self.record = record
        self.history: list[_Record] = []
        self._phi_acc: np.ndarray | None = None
        self._x_pred = self.x.copy()
        self._P_pred = self.P.copy()

    def predict(self, transition: Transition | tuple[np.ndarray, np.ndarray]) -> None:
        """x <- Phi x, P <- Phi P Phi^T + Qd (a Transition, or dense (Phi, Qd))."""
        if isinstance(transition, Transition):
            self.x = transition.propagate_states(self.x[None, :])[0]
            self.P = transition.propagate_cov(self.P)
            phi = transition.phi() if self.record else None
        else:
            phi, qd = transition
            self.x = phi @ self.x
            self.P = phi @ self.P @ phi.T + qd
            self.P = 0.5 * (self.P + self.P.T)
        if self.record:
            self._phi_acc = phi if self._phi_acc is None else phi @ self._phi_acc
        self._x_pred = self.x.copy()
        self._P_pred = self.P.copy()

    def predicted(self, x: np.ndarray, P: np.ndarray, phi: np.ndarray | None = None) -> None:
        """Take (x, P) of a prediction computed elsewhere (a compiled propagation) with its
        transition ``phi`` (needed when recording), as :meth:`predict` would have left them."""
        self.x = x
        self.P = P
        if self.record:
            self._phi_acc = phi if self._phi_acc is None else phi @ self._phi_acc
        self._x_pred = self.x.copy()
        self._P_pred = self.P.copy()

    def append_record(self, t: float, x_pred: np.ndarray, P_pred: np.ndarray, x_filt: np.ndarray, P_filt: np.ndarray,
                      phi: np.ndarray | None) -> None:
        """Add the smoother record of an epoch filtered elsewhere (a compiled loop that did the
        prediction, the updates and :meth:`mark` itself); nothing when not recording."""
        if self.record:
            self.history.append(_Record(t, x_pred, P_pred, x_filt, P_filt, phi))

    def resume(self, x: np.ndarray, P: np.ndarray) -> None:
        """Continue from (x, P) as :meth:`mark` leaves the filter (after an epoch filtered elsewhere)."""
        self.x = x
        self.P = P
        self._phi_acc = None
        self._x_pred = x.copy()
        self._P_pred = P.copy()

    def update_scalar(self, h: np.ndarray, residual: float, r: float, threshold: float | None = None) -> ScalarResult:
        """Update with one scalar: ``residual`` = z - h(x); rejected if |residual| > threshold * sigma."""
        h = np.asarray(h, dtype=float)
        s = float(h @ self.P @ h) + r
        sigma = np.sqrt(s)
        if threshold is not None and abs(residual) > threshold * sigma:
            return ScalarResult(residual, sigma, False)
        if self.method == "ud":
            U, d = ud_factor(self.P)
            k, _ = ud_update_inplace(U, d, h, r)
            self.P = ud_to_cov(U, d)
        else:
            self.P, k = joseph_update(self.P, h, r)
        self.x = self.x + k * residual
        return ScalarResult(residual, sigma, True)

    def update(self, H: np.ndarray, residuals: np.ndarray, R: np.ndarray,
               threshold: float | None = None) -> list[ScalarResult]:
        """A vector measurement as sequential scalars (R decorrelated first if not diagonal).

        ``residuals`` = z - h(x) at the start; later scalars are corrected for the earlier
        scalars' updates (r_j - H_j (x - x_start)).
        """
        H = np.atleast_2d(np.asarray(H, dtype=float))
        res = np.atleast_1d(np.asarray(residuals, dtype=float))
        if self.method == "ud" and _kernels.HAVE_NUMBA:
            return self._update_compiled(H, res, R, threshold)
        H, rv, res = decorrelate(H, R, res)
        x0 = self.x.copy()
        if self.method == "ud" and threshold is None:
            U, d = ud_factor(self.P)
            out = []
            for j in range(len(res)):
                rj = res[j] - H[j] @ (self.x - x0)
                k, a = ud_update_inplace(U, d, H[j], rv[j])
                self.x = self.x + k * rj
                out.append(ScalarResult(rj, float(np.sqrt(a)), True))
            self.P = ud_to_cov(U, d)
            return out
        return [self.update_scalar(H[j], res[j] - H[j] @ (self.x - x0), rv[j], threshold) for j in range(len(res))]

    def _update_compiled(self, H, res, R, threshold) -> list[ScalarResult]:
        """:meth:`update` in one call of :func:`navsofe.estimation._kernels.ud_sequence` (whitening included)."""
        m = len(res)
        if not (self.P.flags.c_contiguous and self.P.flags.writeable and self.P.dtype == np.float64):
            self.P = np.array(self.P, dtype=float, order="C")
        self.x = np.array(self.x, dtype=float)
        out_r, out_s, ok = np.empty(m), np.empty(m), np.empty(m, dtype=np.bool_)
        req = ("C", "W")  # one compiled signature: writable C-contiguous float64
        _kernels.ud_sequence(self.P, self.x, np.require(H, np.float64, req), np.require(res, np.float64, req),
                             np.require(np.atleast_2d(R), np.float64, req), threshold is not None,
                             0.0 if threshold is None else float(threshold), out_r, out_s, ok)
        return [ScalarResult(r, s, a) for r, s, a in zip(out_r.tolist(), out_s.tolist(), ok.tolist(), strict=True)]

    def mark(self, t: float) -> None:
        """Record the state at time t (after this epoch's updates) for the smoother."""
        if not self.record:
            return
        self.history.append(_Record(t, self._x_pred, self._P_pred, self.x.copy(), self.P.copy(), self._phi_acc))
        self._phi_acc = None
        self._x_pred = self.x.copy()
        self._P_pred = self.P.copy()

    def reset_states(self, idx: np.ndarray, value: float = 0.0) -> None:
        """Feedback: after applying estimates to the navigation solution, set them to zero."""
        self.x[idx] = value


@dataclass
class SmoothedResult:
    """Smoothed estimates: ``times`` (k,) [s], ``x`` (k, n), ``P`` (k, n, n), and the filtered
    estimates ``x_filtered`` (k, n) they came from."""

    times: np.ndarray
    x: np.ndarray  # (k, n)
    P: np.ndarray  # (k, n, n)
    x_filtered: np.ndarray = field(default=None)


def rts_smooth(history: list[_Record]) -> SmoothedResult:
    """Backward Rauch–Tung–Striebel pass over the records of a :class:`SequentialFilter`.

    Parameters
    ----------
    history : list
        ``SequentialFilter.history`` of a filter made with ``record=True``.

    Returns
    -------
    SmoothedResult
        x_k|N and P_k|N at every record.

    References
    ----------
    Rauch, Tung & Striebel (1965); Maybeck (1982) §8.5: C_k = P_k|k Phi_k^T P_k+1|k^-1,
    x_k|N = x_k|k + C_k (x_k+1|N - x_k+1|k), P_k|N = P_k|k + C_k (P_k+1|N - P_k+1|k) C_k^T.
    """
    N = len(history)
    n = history[0].x_filt.shape[0]
    xs = np.zeros((N, n))
    Ps = np.zeros((N, n, n))
    xs[-1] = history[-1].x_filt
    Ps[-1] = history[-1].P_filt
    for k in range(N - 2, -1, -1):
        nxt = history[k + 1]
        cur = history[k]
        phi = nxt.phi if nxt.phi is not None else np.eye(n)
        C = np.linalg.solve(nxt.P_pred.T, (cur.P_filt @ phi.T).T).T
        xs[k] = cur.x_filt + C @ (xs[k + 1] - nxt.x_pred)
        Pk = cur.P_filt + C @ (Ps[k + 1] - nxt.P_pred) @ C.T
        Ps[k] = 0.5 * (Pk + Pk.T)
    return SmoothedResult(np.array([h.t for h in history]), xs, Ps,
                          np.array([h.x_filt for h in history]))
