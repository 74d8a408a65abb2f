"""Fault detection and exclusion (FDE) and robust estimation for least-squares GNSS solutions.

The estimators work on a *solver*: a function ``solve(subset, x0) -> Fit`` that runs the
(Gauss-Newton) weighted least squares on the measurements of ``subset`` (indices) from the start
``x0`` and returns the solution with its residuals v, design matrix G (rows d h/d x) and
weights w = 1/sigma^2 (:class:`Fit`). SPP (:mod:`navsofe.gnss.spp`) provides one; any
linearised model can.

* **Detection** (:func:`detect`): the global test on the a-posteriori residuals. ``"chi2"``:
  the weighted sum of squares T = sum w_i v_i^2 against the chi-square quantile with n - m
  degrees of freedom at the false-alarm probability ``p_fa`` (Teunissen 2003, "Testing
  theory", §4.4; RTKLIB's ``valsol``); ``"rms"``: the RMS residual against a limit in metres
  (GPSTk PRSolve's test).
* **Iterative exclusion** (:func:`iterative_exclusion`): while the test fails, exclude the
  measurement with the largest *standardised* residual |v_i| / sigma_vi, where
  Q_v = W^-1 - G (G^T W G)^-1 G^T is the covariance of the residuals (Baarda's w-test,
  Baarda 1968; Kuusniemi 2005, "User-level reliability ... FDE", §4), and re-solve from the
  current estimate. The work is bounded: at most ``max_exclusions`` re-solves, each on at most
  n measurements, i.e. O(k n m^2) for k exclusions, against the C(n, k) subsets of an exhaustive
  search.
* **Exhaustive search** (:func:`exhaustive_exclusion`): PRSolve's scheme -- every subset with
  1, 2, ... measurements removed, the one with the smallest RMS under the limit -- kept as an
  option, stopped after ``max_subsets`` subset solutions (the stated limit: C(20, 3) = 1140 already).
* **Robust estimation** (:func:`huber_weights`, :func:`irls`): iteratively reweighted least
  squares with Huber's weights, w_i <- w_i min(1, k / |u_i|), u_i = v_i sqrt(w_i) the
  normalised residual (Huber 1981 §7.8; k = 1.5 by default); down-weights rather than excludes.
* **Filters** (:func:`huber_inflation`): the same Huber rule applied to a Kalman filter's
  normalised innovations, as a factor on R (Karlgaard & Schaub 2007 form) instead of a hard gate.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["Fit", "FdeResult", "detect", "standardized_residuals", "iterative_exclusion", "exhaustive_exclusion",
           "huber_weights", "irls", "huber_inflation", "chi2_threshold"]


@dataclass
class Fit:
    """One least-squares solution on a subset: ``x``, residuals ``v`` (n,), design ``G`` (n, m),
    weights ``w`` (n,) = 1/sigma^2, ``converged``, and the solver's own extras in ``extra``."""

    subset: np.ndarray
    x: np.ndarray
    v: np.ndarray
    G: np.ndarray
    w: np.ndarray
    converged: bool
    extra: tuple = ()

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.v**2))) if self.v.size else np.nan

    @property
    def wssr(self) -> float:
        """Weighted sum of squared residuals sum w v^2."""
        return float(np.sum(self.w * self.v**2))

    @property
    def dof(self) -> int:
        return int(self.v.size - self.G.shape[1])


@dataclass
class FdeResult:
    """The accepted fit, the excluded measurement indices (in exclusion order), whether the final
    fit passes the test, and the number of subset solutions computed (the work done)."""

    fit: Fit
    excluded: list[int]
    passed: bool
    solves: int


@lru_cache(maxsize=256)
def chi2_threshold(dof: int, p_fa: float) -> float:
    """The (1 - p_fa) quantile of the chi-square distribution with ``dof`` degrees of freedom."""
    from scipy.stats import chi2

    return float(chi2.ppf(1.0 - p_fa, dof))


def detect(fit: Fit, test: str = "chi2", *, p_fa: float = 1e-3, rms_limit: float = 6.5) -> bool:
    """True when the fit *fails* the global test (a fault is detected); False without redundancy."""
    if fit.dof < 1:
        return False
    if test == "rms":
        return fit.rms > rms_limit
    if test == "chi2":
        return fit.wssr > chi2_threshold(fit.dof, p_fa)
    raise ValueError(f"unknown test {test!r} (expected 'chi2' or 'rms')")


def standardized_residuals(v: np.ndarray, G: np.ndarray, w: np.ndarray) -> np.ndarray:
    """|v_i| / sigma_vi with Q_v = W^-1 - G (G^T W G)^-1 G^T (module docstring); inf where the
    residual has no variance (a measurement the geometry fits exactly)."""
    n = np.linalg.inv(G.T @ (G * w[:, None]))
    qv = 1.0 / w - np.einsum("ij,jk,ik->i", G, n, G)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.abs(v) / np.sqrt(np.maximum(qv, 0.0))
    return np.where(qv > 1e-12 / np.maximum(w, 1e-300), out, 0.0)


def _linear_step(fit: Fit, j: int) -> Fit:
    """The fit without measurement j, from the linearisation at ``fit.x``: x' = x + dx with
    dx = (G'^T W' G')^-1 G'^T W' v', v'' = v' - G' dx (exact for a linear model; second order in
    the position change for GNSS ranges, millimetres for metre-level steps)."""
    keep = np.ones(fit.v.size, bool)
    keep[j] = False
    G, w, v = fit.G[keep], fit.w[keep], fit.v[keep]
    dx = np.linalg.solve(G.T @ (G * w[:, None]), G.T @ (w * v))
    return Fit(fit.subset[keep], fit.x + dx, v - G @ dx, G, w, True, fit.extra)


def iterative_exclusion(solve: Callable[[np.ndarray, np.ndarray], Fit], fit: Fit, *, test: str = "chi2",
                        p_fa: float = 1e-3, rms_limit: float = 6.5, max_exclusions: int = -1,
                        min_remaining: int | None = None) -> FdeResult:
    """Exclude the worst standardised residual and re-solve while the test fails (module docstring).

    Each exclusion re-solves the linearised problem; once the test passes, ``solve``
    relinearises on the remaining measurements and the test is applied again (and the
    exclusions go on if it fails).

    Parameters
    ----------
    solve : callable
        ``solve(rows, x0) -> Fit``: the full (relinearised) solution on a subset of measurements.
    fit : Fit
        The solution with every measurement.
    test : {"chi2", "rms"}
        The consistency test: chi-square of the weighted residuals at false-alarm probability
        ``p_fa``, or their RMS against ``rms_limit`` [m].
    p_fa : float
        False-alarm probability of the chi-square test.
    rms_limit : float
        RMS threshold [m].
    max_exclusions : int
        At most this many exclusions (-1: no limit beyond ``min_remaining``).
    min_remaining : int, optional
        Least measurements kept (default m + 1: the test keeps one degree of freedom).

    Returns
    -------
    FdeResult
        The final fit, ``excluded`` (indices into the original measurements), whether the test
        passed, and ``solves`` (the subset solutions, linear and full).
    """
    m = fit.G.shape[1]
    floor = m + 1 if min_remaining is None else min_remaining
    excluded: list[int] = []
    solves = 0
    cur = fit
    linear = False  # cur comes from a linear step (not yet relinearised)
    while True:
        if not detect(cur, test, p_fa=p_fa, rms_limit=rms_limit):
            if not linear:
                return FdeResult(cur, excluded, True, solves)
            nxt = solve(cur.subset, cur.x)
            solves += 1
            if not nxt.converged:
                return FdeResult(cur, excluded, False, solves)
            cur, linear = nxt, False
            continue
        if cur.subset.size - 1 < floor or (0 <= max_exclusions <= len(excluded)):
            if linear:
                cur = solve(cur.subset, cur.x)
                solves += 1
            return FdeResult(cur, excluded, False, solves)
        try:
            u = standardized_residuals(cur.v, cur.G, cur.w)
            j = int(np.argmax(u))
            nxt = _linear_step(cur, j)
        except np.linalg.LinAlgError:
            return FdeResult(cur, excluded, False, solves)
        excluded.append(int(cur.subset[j]))
        solves += 1
        cur, linear = nxt, True


def exhaustive_exclusion(solve: Callable[[np.ndarray, np.ndarray], Fit], fit: Fit, *, rms_limit: float = 6.5,
                         max_reject: int = -1, min_remaining: int = 5, max_subsets: int = 2000,
                         test: str = "rms", p_fa: float = 1e-3) -> FdeResult:
    """PRSolve's exhaustive subset search (module docstring), stopped after ``max_subsets`` solves.

    The subsets with k = 1, 2, ... measurements removed are solved in order; at the first k with
    a subset passing the test the smallest-RMS passing one is kept. At the limit the search stops
    and the epoch fails the test (``passed`` False) unless a passing subset was already found.
    """
    n = fit.subset.size
    max_k = n - min_remaining if max_reject < 0 else min(max_reject, n - min_remaining)
    solves = 0
    for k in range(1, max_k + 1):
        good: list[tuple[float, Fit, tuple]] = []
        for drop in itertools.combinations(range(n), k):
            if solves >= max_subsets:
                break
            f = solve(np.delete(fit.subset, drop), fit.x)
            solves += 1
            if f.converged and not detect(f, test, p_fa=p_fa, rms_limit=rms_limit):
                good.append((f.rms, f, drop))
        if good:
            _, best, drop = min(good, key=lambda c: c[0])
            return FdeResult(best, [int(fit.subset[d]) for d in drop], True, solves)
        if solves >= max_subsets:
            break
    return FdeResult(fit, [], False, solves)


def huber_weights(u: np.ndarray, k: float = 1.5) -> np.ndarray:
    """Huber's weight factor min(1, k/|u|) for normalised residuals u."""
    a = np.abs(np.asarray(u, dtype=float))
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-300))


def irls(solve_weighted: Callable[[np.ndarray, np.ndarray], Fit], fit: Fit, *, k: float = 1.5,
         iterations: int = 10, tol: float = 1e-3) -> tuple[Fit, np.ndarray]:
    """Huber IRLS: re-solve with the weights scaled by :func:`huber_weights` of the normalised
    residuals until the factors change by < ``tol``. ``solve_weighted(factors, x0)`` solves the
    full set with w_i multiplied by ``factors``. Returns the final fit and the factors."""
    fac = np.ones(fit.v.size)
    cur = fit
    for _ in range(iterations):
        u = cur.v * np.sqrt(cur.w / fac)  # normalised by the nominal sigma
        new = huber_weights(u, k)
        if np.max(np.abs(new - fac)) < tol:
            break
        fac = new
        cur = solve_weighted(fac, cur.x)
    return cur, fac


def huber_inflation(z: np.ndarray, k: float = 3.0) -> np.ndarray:
    """Factor on R for normalised innovations z = nu / sqrt(S): 1 inside |z| <= k, |z|/k outside
    (Huber's weight as an inflated measurement variance; the update is damped, not refused)."""
    a = np.abs(np.asarray(z, dtype=float))
    return np.where(a <= k, 1.0, a / k)
