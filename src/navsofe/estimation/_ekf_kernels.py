"""Compiled kernels of the Monte Carlo EKF on per-run U-D factors (:mod:`.ekf_ud`).

Each run r of a block carries its own filter covariance as U-D factors P_r = U_r D_r U_r^T
(stored as L_r = U_r^T, the kernel order of :func:`~navsofe.estimation.compiled_covariance.kernel_order`)
through the whole run, so nothing is O(n^3) per step:

* :func:`propagate_runs`: per run, Phi_r = Phi0 + sum_k e_rk dPhi_k and Qd_r = Qd0 + sum_k e_rk dQd_k
  on the coupled rows only, the factors with the estimate's Jacobian Phi_r - w J_r(x_hat) (:mod:`navsofe.estimation.ekf`; the runs share the pattern of Phi,
  only the trajectory-dependent entries differ), x_hat_c <- Phi_cc x_hat_c + Phi_cd x_hat_d,
  then the block U-D time update with Agee-Turner rank-one terms for Qd on its support
  (:func:`navsofe.estimation._matched_kernels._ud_time_update`, seed §2.7.2);
* :func:`update_runs`: the residual gate h P h^T + r from the factors, then Bierman's scalar
  update (:func:`navsofe.estimation._kernels.bierman_rows`, seed eqs 2.37-2.42) of the
  accepted runs, gains K = P^- h^T / (h P^- h^T + r);
* :func:`output_runs`: the output records' sigmas, derived sigmas and NEES from the factors;
* :func:`covariance_runs`: P_r = U_r D_r U_r^T (seed eq 2.34), scattered to the engine's
  internal order, for resets and a hand-over to the covariance form.
"""

from __future__ import annotations

__all__ = ["HAVE_NUMBA"]

import numpy as np

from navsofe.estimation._kernels import HAVE_NUMBA

if HAVE_NUMBA:  # pragma: no cover - compiled code is exercised through the Monte Carlo EKF
    import numba

    from navsofe.estimation._kernels import _ud_factor_compiled, bierman_rows, mwgs
    from navsofe.estimation._matched_kernels import _agee_turner, _ud_quadform

    @numba.njit(cache=True, nogil=True, fastmath=True)
    def _max_abs(L):  # pragma: no cover
        """max |L_ij| (vectorised; the factors' finiteness is checked on d)."""
        big = 0.0
        for j in range(L.shape[0]):
            for i in range(L.shape[1]):
                big = max(big, abs(L[j, i]))
        return big

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def _time_update(L, d, nc, pccT, pdrvT, drv, lam, ilam, S, G, g, a, bt):  # pragma: no cover
        """The block U-D time update of :func:`navsofe.estimation._matched_kernels._ud_time_update`
        (L = U^T, kernel order) with Phi_cc^T (nc, nc) and the drive columns' Phi_cd^T
        (md, nc) given transposed and B^T = L_dc Phi_cc^T + L_dd[:, drv] Phi_drv^T formed row
        by row over the nonzero entries of L only (L_dd is lower triangular and sparse: the
        diagonal states are correlated with few others)."""
        n = d.shape[0]
        nd = n - nc
        md = drv.shape[0]
        if nc > 0:
            A = np.empty((nc, nc))
            for i in range(nc):
                for k in range(nc):
                    acc = pccT[k, i]  # U_cc[k, k] = 1; U_cc[j, k] = L[k, j] for j < k, zero below
                    for j in range(k):
                        acc += pccT[j, i] * L[k, j]
                    A[i, k] = acc
            for r in range(nd):
                row = L[nc + r]
                for i in range(nc):
                    bt[i] = 0.0
                for j in range(nc):
                    x = row[j]
                    if x != 0.0:
                        for i in range(nc):
                            bt[i] += x * pccT[j, i]
                for q in range(md):
                    col = drv[q]
                    if col > r:
                        break
                    x = row[nc + col]
                    if x != 0.0:
                        for i in range(nc):
                            bt[i] += x * pdrvT[q, i]
                f = ilam[r]
                for i in range(nc):
                    row[i] = bt[i] * f
            dcc = d[:nc].copy()
            Unew = np.zeros((nc, nc))
            dnew = np.zeros(nc)
            mwgs(A, dcc, Unew, dnew)
            for j in range(nc):
                d[j] = dnew[j]
                for i in range(j):
                    L[j, i] = Unew[i, j]
        for j in range(nd):
            f = ilam[j]
            row = L[nc + j]
            for i in range(j):
                row[nc + i] *= lam[i] * f
            d[nc + j] *= lam[j] * lam[j]
        for k in range(S.shape[0]):  # process noise: rank-one terms g_k G[:, k] on the support S
            if g[k] > 0.0:
                for i in range(S[k] + 1):
                    a[i] = 0.0
                for i in range(k + 1):
                    a[S[i]] = G[i, k]
                _agee_turner(L, d, a, g[k], S[k])
        for j in range(n):  # a state whose variance vanished carries no correlations
            if d[j] == 0.0:
                for i in range(j):
                    L[j, i] = 0.0

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def propagate_runs(L, d, X, nc, ek, jst, jw, pccT0, dpccT, pdrvT0, dpdrvT, drv, drv_x, lam, ilam,
                       S, Q0, dQ, check, out):  # pragma: no cover
        """One step of every run r: the coupled rows of x_hat (X (B, n) internal order, the
        diagonal states' part is left to the caller) into ``out`` and (L_r, d_r) in place.
        ``ek`` (B, m) are the runs' errors in the trajectory states; Phi_cc^T = pccT0 + sum ek
        dpccT, for the drive columns ``drv`` (kernel order of D, ascending; ``drv_x`` their
        internal indices) Phi_drv^T = pdrvT0 + sum ek dpdrvT, and on the noise support S (kernel
        order) Qd = Q0 + sum ek dQ. The factors propagate with the Jacobian of the estimate's
        step, Phi_r - jw J_r: row jst[k] of Phi_cc^T (trajectory state k, a coupled state) less
        jw dPhi_k x_hat_r (:meth:`navsofe.estimation.ekf.RunTransitions.covariance_transition`).
        With ``check``, returns max |L| over the runs (inf when a d is not finite), else 0."""
        B = X.shape[0]
        m = ek.shape[1]
        md = drv.shape[0]
        ns = S.shape[0]
        n = d.shape[1]
        pccT = np.empty((nc, nc))
        pdrvT = np.empty((md, nc))
        Q = np.empty((ns, ns))
        G = np.empty((ns, ns))
        g = np.empty(ns)
        a = np.empty(n)
        bt = np.empty(max(nc, 1))
        xc = np.empty(max(nc, 1))
        big = 0.0
        for r in range(B):
            pccT[:, :] = pccT0
            pdrvT[:, :] = pdrvT0
            for k in range(m):
                e = ek[r, k]
                for j in range(nc):
                    for i in range(nc):
                        pccT[j, i] += e * dpccT[k, j, i]
                for j in range(md):
                    for i in range(nc):
                        pdrvT[j, i] += e * dpdrvT[k, j, i]
            for i in range(nc):
                xc[i] = 0.0
            for j in range(nc):
                x = X[r, j]
                for i in range(nc):
                    xc[i] += pccT[j, i] * x
            for j in range(md):
                x = X[r, drv_x[j]]
                for i in range(nc):
                    xc[i] += pdrvT[j, i] * x
            for i in range(nc):
                out[r, i] = xc[i]
            if jw != 0.0:
                for k in range(m):
                    for i in range(nc):
                        xc[i] = 0.0
                    for j in range(nc):
                        x = X[r, j]
                        for i in range(nc):
                            xc[i] += dpccT[k, j, i] * x
                    for j in range(md):
                        x = X[r, drv_x[j]]
                        for i in range(nc):
                            xc[i] += dpdrvT[k, j, i] * x
                    for i in range(nc):
                        pccT[jst[k], i] -= jw * xc[i]
            for i in range(ns):
                for j in range(i, ns):
                    acc = Q0[i, j]
                    for k in range(m):
                        acc += ek[r, k] * dQ[k, i, j]
                    Q[i, j] = acc
                    Q[j, i] = acc
                    G[i, j] = 0.0
                    G[j, i] = 0.0
                G[i, i] = 1.0
                g[i] = 0.0
            if ns > 0:
                _ud_factor_compiled(Q, G, g)
            for i in range(ns):
                if g[i] < 0.0:
                    g[i] = 0.0
            Lr = L[r]
            dr = d[r]
            _time_update(Lr, dr, nc, pccT, pdrvT, drv, lam, ilam, S, G, g, a, bt)
            if check:
                for j in range(n):
                    if not abs(dr[j]) < np.inf:  # inf or NaN
                        big = np.inf
                big = max(big, _max_abs(Lr))
        return big

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def _innovation_variance(L, d, h, r, nz):  # pragma: no cover
        """h P h^T + r = r + sum_j d_j f_j^2 with f = U^T h^T, over the nonzero entries of h."""
        n = d.shape[0]
        m = 0
        for i in range(n):
            if h[i] != 0.0:
                nz[m] = i
                m += 1
        a = r
        for j in range(nz[0] if m else n, n):
            acc = h[j]
            for t in range(m):
                i = nz[t]
                if i >= j:
                    break
                acc += L[j, i] * h[i]
            a += d[j] * acc * acc
        return a

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def update_runs(L, d, H, r, res, threshold, gate, gains, sig, ok):  # pragma: no cover
        """One scalar update of every run: row H[r] (H (B, n), or (1, n) shared; kernel
        order), variance r, residual res[r]. With ``gate``: sigma = sqrt(h P h^T + r) from the
        factors and the run updated only when |res| <= threshold sigma; else every run, sigma
        from Bierman's a_n. Gains (B, n) K = P^- h^T / a_n, zero for a rejected run."""
        B, n = d.shape
        f = np.empty(n)
        v = np.empty(n)
        b = np.empty(n)
        nz = np.empty(n, dtype=np.int64)
        shared = H.shape[0] == 1
        for q in range(B):
            h = H[0] if shared else H[q]
            accept = True
            if gate:
                s = np.sqrt(_innovation_variance(L[q], d[q], h, r, nz))
                sig[q] = s
                accept = abs(res[q]) <= threshold * s
            ok[q] = accept
            if accept:
                an = bierman_rows(L[q], d[q], h, r, f, v, b, nz)
                if not gate:
                    sig[q] = np.sqrt(an)
                for i in range(n):
                    gains[q, i] = b[i] / an
            else:
                for i in range(n):
                    gains[q, i] = 0.0

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def covariance_runs(L, d, order, P):  # pragma: no cover
        """P_r = L_r^T D_r L_r = sum_j d_j l_j l_j^T (l_j the row j of L_r, zero beyond j; only
        the nonzero entries are walked) for every run, P[r][order[i], order[k]] = entry (i, k)
        in kernel order."""
        B, n = d.shape
        Pk = np.empty((n, n))
        for q in range(B):
            Pk[:, :] = 0.0
            for j in range(n):
                dj = d[q, j]
                if not dj > 0.0:
                    continue
                lj = L[q, j]
                for i in range(j + 1):
                    t = lj[i]
                    if t != 0.0:
                        t *= dj
                        row = Pk[i]
                        for k in range(i + 1):
                            row[k] += t * lj[k]
            for i in range(n):
                oi = order[i]
                for k in range(i + 1):
                    x = Pk[i, k]
                    P[q, oi, order[k]] = x
                    P[q, order[k], oi] = x

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def output_runs(L, d, E, R, sd, s2, nees):  # pragma: no cover
        """The output statistics of every run from its factors (kernel order): sd[r] the
        sigmas sqrt(diag P), s2[r, k] = R_k P R_k^T of the rows R (K, n), and
        nees[r] = e^T P^+ e = sum over d_j > 0 of y_j^2 / d_j with U y = e (states with
        d_j = 0 -- zero variance, or exactly dependent on others -- left out)."""
        B, n = d.shape
        acc = np.empty(n)
        y = np.empty(n)
        for q in range(B):
            Lq = L[q]
            dq = d[q]
            acc[:] = 0.0
            for j in range(n):
                dj = dq[j]
                if dj > 0.0:
                    for i in range(j):
                        x = Lq[j, i]
                        acc[i] += x * x * dj
                    acc[j] += dj
            for i in range(n):
                sd[q, i] = np.sqrt(max(acc[i], 0.0))
            for k in range(R.shape[0]):
                s2[q, k] = max(_ud_quadform(Lq, dq, R[k]), 0.0)
            for i in range(n):
                y[i] = E[q, i]
            tot = 0.0
            for j in range(n - 1, -1, -1):  # U y = e from the last state (row j of L = column j of U)
                yj = y[j]
                if yj != 0.0:
                    for i in range(j):
                        y[i] -= Lq[j, i] * yj
                if dq[j] > 0.0:
                    tot += yj * yj / dq[j]
            nees[q] = tot
