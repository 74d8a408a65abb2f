"""Compiled gain pass of an error budget: the nominal U-D carried run, recording its gains.

:func:`ud_gains` is the event loop of ``_matched_kernels.run_events_ud`` (the same time
update, the same Bierman kernel, so the same arithmetic as ``navsofe run``'s path
``"ud-carried"``) that also stores each scalar's gain k = P^- h^T / (h P^- h^T + r), which
Bierman's recursion leaves in its work vector b (seed eqs 2.37-2.42: K = b / a_n).
"""

from __future__ import annotations

import numpy as np

from navsofe.estimation._kernels import HAVE_NUMBA

if HAVE_NUMBA:  # pragma: no cover - compiled code is exercised through run_budget
    import numba

    from navsofe.estimation._kernels import bierman_rows
    from navsofe.estimation._matched_kernels import _ud_quadform, _ud_time_update

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def ud_gains(L, d, nc, tr_ptr, tr_ids, phi_cc, phi_drv, drv, lam, ilam, S, G, g, nS,
                 sc_ptr, H, R, out_idx, drows, sig, dsig, K, sc_offset):
        """``run_events_ud`` with the gains of scalar s stored in K[sc_offset + s] (kernel
        order; zero for a non-positive innovation variance). Returns the count of those."""
        n = d.shape[0]
        a = np.empty(n, dtype=L.dtype)
        f = np.empty(n, dtype=L.dtype)
        v = np.empty(n, dtype=L.dtype)
        b = np.empty(n, dtype=L.dtype)
        nz = np.empty(n, dtype=np.int64)
        acc = np.empty(n)
        bad = 0
        for e in range(tr_ptr.shape[0] - 1):
            for q in range(tr_ptr[e], tr_ptr[e + 1]):
                t = tr_ids[q]
                _ud_time_update(L, d, nc, phi_cc[t], phi_drv[t], drv[t], lam[t], ilam[t], S[t], G[t], g[t], nS[t], a)
            for s in range(sc_ptr[e], sc_ptr[e + 1]):
                val = bierman_rows(L, d, H[s], R[s], f, v, b, nz)
                if val <= 0.0:
                    bad += 1
                    K[sc_offset + s, :] = 0.0
                else:
                    for i in range(n):
                        K[sc_offset + s, i] = b[i] / val
            k = out_idx[e]
            if k >= 0:
                acc[:] = 0.0
                for j in range(n):
                    dj = d[j]
                    for i in range(j):
                        x = L[j, i]
                        acc[i] += x * x * dj
                    acc[j] += dj
                for i in range(n):
                    sig[k, i] = np.sqrt(max(acc[i], 0.0))
                for j in range(drows.shape[1]):
                    dsig[k, j] = np.sqrt(max(_ud_quadform(L, d, drows[k, j]), 0.0))
        return bad


if HAVE_NUMBA:  # pragma: no cover

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def propagate_stack(C, nc, phi_cc, phi_drv, drv, lam, markov, qd, qsup, qn, npr):
        """C[:, b, :] <- Phi C[:, b, :] Phi^T (+ Qd_b for b < npr) for every member b of the
        stack C (n, B, n), internal order; Phi = [[phi_cc, phi_cd], [0, diag(lam)]] with
        phi_cd nonzero only in the driver columns drv (phi_drv = phi_cd[:, drv]).

        R = Phi_c P is one matrix product over the whole stack (the rows of C are the members
        side by side); ``markov``: the diagonal states with lam != 1 (the others keep P_dd);
        Qd_b = qd[b] on its support qsup[b, :qn[b]]."""
        n, B, _ = C.shape
        nd = n - nc
        m = drv.shape[0]
        C2 = C.reshape(n, B * n)
        R = np.dot(phi_cc, C2[:nc])  # (nc, B n)
        if m > 0:
            rows = np.empty((m, B * n))
            for a in range(m):
                rows[a] = C2[nc + drv[a]]
            R += np.dot(phi_drv, rows)
        for b in range(B):
            o = b * n
            # P'_dd = lam_i P_dd lam_j: only the rows and columns of states with lam != 1
            for x in range(markov.shape[0]):
                i = markov[x]
                li = lam[i]
                for j in range(nd):
                    C[nc + i, b, nc + j] *= li
                    C[nc + j, b, nc + i] *= li
            # P'_cd = R_d diag(lam), P'_dc its transpose
            for i in range(nc):
                for j in range(nd):
                    v = R[i, o + nc + j] * lam[j]
                    C[i, b, nc + j] = v
                    C[nc + j, b, i] = v
            # P'_cc = R Phi_c^T
            for i in range(nc):
                for j in range(i, nc):
                    acc = 0.0
                    accT = 0.0
                    for k in range(nc):
                        acc += R[i, o + k] * phi_cc[j, k]
                        accT += R[j, o + k] * phi_cc[i, k]
                    for a in range(m):
                        acc += R[i, o + nc + drv[a]] * phi_drv[j, a]
                        accT += R[j, o + nc + drv[a]] * phi_drv[i, a]
                    v = 0.5 * (acc + accT)
                    C[i, b, j] = v
                    C[j, b, i] = v
            if b < npr:
                for x in range(qn[b]):
                    i = qsup[b, x]
                    for y in range(qn[b]):
                        j = qsup[b, y]
                        C[i, b, j] += qd[b, i, j]

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def update_stack(C, W, H, rs, owners):
        """One epoch of fixed-gain updates on every member of C (n, B, n), in place:
        P <- P - W Z^T - Z W^T with Z = P H^T - W (H P H^T) / 2 (A = I - W H), and
        P_o += r_j W_j W_j^T for scalar j's member o = owners[j] (o < 0: none). The products
        W Z^T of all members are one matrix product (the rows of C hold the members side by
        side); the upper triangle is updated and mirrored."""
        n, B, _ = C.shape
        m = H.shape[0]
        C2 = C.reshape(n, B * n)
        # Y[a, (b, i)] = (P_b h_a^T)_i = sum_j h_a[j] P_b[j, i]: sparse rows of H
        Y = np.zeros((m, B * n))
        for a in range(m):
            for j in range(n):
                hj = H[a, j]
                if hj != 0.0:
                    for x in range(B * n):
                        Y[a, x] += hj * C2[j, x]
        Z = Y.copy()
        for b in range(B):
            o = b * n
            for a in range(m):
                for c in range(m):
                    mac = 0.0  # (H P_b H^T)[a, c]
                    for j in range(n):
                        mac += H[a, j] * Y[c, o + j]
                    for i in range(n):
                        Z[c, o + i] -= 0.5 * W[i, a] * mac
        if m >= 3:
            G = np.dot(W, Z)  # (n, B n): G[i, (b, j)] = (W Z_b^T)[i, j]
        for b in range(B):
            o = b * n
            if m >= 3:
                for i in range(n):
                    for j in range(i, n):
                        C[i, b, j] -= G[i, o + j] + G[j, o + i]
            else:  # rank 2 or 4: row by row
                for i in range(n):
                    for a in range(m):
                        wi = W[i, a]
                        zi = Z[a, o + i]
                        for j in range(i, n):
                            C[i, b, j] -= wi * Z[a, o + j] + zi * W[j, a]
            for a in range(m):
                if owners[a] == b:
                    r = rs[a]
                    for i in range(n):
                        wi = r * W[i, a]
                        for j in range(i, n):
                            C[i, b, j] += wi * W[j, a]
            for i in range(n):
                for j in range(i + 1, n):
                    C[j, b, i] = C[i, b, j]


if HAVE_NUMBA:  # pragma: no cover

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def _propagate_factor(X, nc, phi_cc, phi_drv, drv, lam, markov, nmk, T):
        """X <- Phi X for a factor X (n, q): the coupled rows through [phi_cc, phi_drv]
        (``T`` (nc, q) work), the Markov rows scaled by lam (the other diagonal rows keep)."""
        q = X.shape[1]
        m = drv.shape[0]
        for i in range(nc):
            for c in range(q):
                T[i, c] = 0.0
            for k in range(nc):
                f = phi_cc[i, k]
                if f != 0.0:
                    for c in range(q):
                        T[i, c] += f * X[k, c]
            for a in range(m):
                f = phi_drv[i, a]
                if f != 0.0:
                    r = nc + drv[a]
                    for c in range(q):
                        T[i, c] += f * X[r, c]
        for i in range(nc):
            for c in range(q):
                X[i, c] = T[i, c]
        for x in range(nmk):
            j = markov[x]
            f = lam[j]
            for c in range(q):
                X[nc + j, c] *= f

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def _propagate_member(P, nc, phi_cc, phi_drv, drv, lam, markov, nmk, R):
        """P <- Phi P Phi^T for one member P (n, n): R = Phi_c P (``R`` (nc, n) work) over the
        nonzero entries of Phi_c, P'_cd = R_d diag(lam), P'_cc = R Phi_c^T (symmetrised),
        P'_dd = lam_i P_dd lam_j on the Markov rows and columns only."""
        n = P.shape[0]
        nd = n - nc
        m = drv.shape[0]
        for i in range(nc):
            for j in range(n):
                R[i, j] = 0.0
            for k in range(nc):
                f = phi_cc[i, k]
                if f != 0.0:
                    for j in range(n):
                        R[i, j] += f * P[k, j]
            for a in range(m):
                f = phi_drv[i, a]
                if f != 0.0:
                    r = nc + drv[a]
                    for j in range(n):
                        R[i, j] += f * P[r, j]
        for x in range(nmk):
            i = nc + markov[x]
            f = lam[markov[x]]
            for j in range(nc, n):
                P[i, j] *= f
            for j in range(nc, n):
                P[j, i] *= f
        for i in range(nc):
            for j in range(nd):
                v = R[i, nc + j] * lam[j]
                P[i, nc + j] = v
                P[nc + j, i] = v
        for i in range(nc):
            for j in range(i, nc):
                acc = 0.0
                accT = 0.0
                for k in range(nc):
                    acc += R[i, k] * phi_cc[j, k]
                    accT += R[j, k] * phi_cc[i, k]
                for a in range(m):
                    acc += R[i, nc + drv[a]] * phi_drv[j, a]
                    accT += R[j, nc + drv[a]] * phi_drv[i, a]
                v = 0.5 * (acc + accT)
                P[i, j] = v
                P[j, i] = v

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def _update_member(P, Wt, H, hnz, hn, m, U, own, Yt, Zt):
        """One epoch's fixed gains on one member P (n, n), in place: P <- A P A^T (A = I - W H)
        = P - W Z^T - Z W^T with Z = P H^T - W (H P H^T) / 2, plus u u^T for every scalar
        whose noise the member carries (``own[a]``; U[a] = sqrt(r_a) W_a). ``Wt`` (m, n) is
        W transposed; H's rows are read on their nonzero entries ``hnz[a, :hn[a]]``; each
        entry is formed from symmetric terms, so P stays exactly symmetric."""
        n = P.shape[0]
        for a in range(m):
            for i in range(n):
                Yt[a, i] = 0.0
            for x in range(hn[a]):
                j = hnz[a, x]
                f = H[a, j]
                for i in range(n):
                    Yt[a, i] += f * P[j, i]  # (P h_a^T)_i, P symmetric
        for c in range(m):
            for i in range(n):
                Zt[c, i] = Yt[c, i]
            for a in range(m):
                mac = 0.0  # (H P H^T)[a, c]
                for x in range(hn[a]):
                    j = hnz[a, x]
                    mac += H[a, j] * Yt[c, j]
                for i in range(n):
                    Zt[c, i] -= 0.5 * Wt[a, i] * mac
        for i in range(n):
            for a in range(m):
                wi = Wt[a, i]
                zi = Zt[a, i]
                if own[a]:
                    ui = U[a, i]
                    for j in range(n):
                        P[i, j] += U[a, j] * ui - (wi * Zt[a, j] + zi * Wt[a, j])
                else:
                    for j in range(n):
                        P[i, j] -= wi * Zt[a, j] + zi * Wt[a, j]

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def budget_events(L, d, nc, tr_ptr, tr_ids, phi_cc, phi_drv, drv, lam, ilam, S, G, g, nS,
                      sc_ptr, H, R, out_idx, drows, sig, dsig, markov, nmk, qsup, qn, qblk,
                      X, col, C, cov_src, npr, owner, budget, derived):
        """The error budget's whole pass over a chunk of events, kernel order: the nominal
        U-D carried run (``run_events_ud``: the same time update and Bierman kernel, so the
        same gains k = P^- h^T / (h P^- h^T + r)) and, through the same transitions and
        gains, the initial sources' factor X (n, q) (column c in source ``col[c]``) and the
        stack C (B, n, n) of the other sources' covariances (member b = source
        ``cov_src[b]``; the first ``npr`` members add their own Qd, table t's block
        ``qblk[t, b]`` on the support ``qsup[t, b, :qn[t, b]]``; scalar s's noise goes to
        member ``owner[s]``). At an epoch of m scalars the map (I - k_m h_m)...(I - k_1 h_1)
        = I - W H is applied at once. At output k: sig, dsig (nominal sigmas) and the
        contributions ``budget[k]`` (n, S) to each state's variance, ``derived[k]`` (q, S)
        to each derived row's. Returns the count of non-positive innovation variances (their
        gain is zero)."""
        n = d.shape[0]
        B = C.shape[0]
        q = X.shape[1]
        mmax = 1
        for e in range(tr_ptr.shape[0] - 1):
            mmax = max(mmax, sc_ptr[e + 1] - sc_ptr[e])
        a = np.empty(n, dtype=L.dtype)
        f = np.empty(n, dtype=L.dtype)
        v = np.empty(n, dtype=L.dtype)
        b = np.empty(n, dtype=L.dtype)
        nz = np.empty(n, dtype=np.int64)
        acc = np.empty(n)
        T = np.empty((nc, max(q, n)))
        Kt = np.empty((mmax, n))
        Wt = np.empty((mmax, n))
        U = np.empty((mmax, n))
        Yt = np.empty((mmax, n))
        Zt = np.empty((mmax, n))
        HX = np.empty((mmax, q))
        hnz = np.empty((mmax, n), dtype=np.int64)
        hn = np.empty(mmax, dtype=np.int64)
        own = np.empty(mmax, dtype=np.bool_)
        rx = np.empty(q)
        bad = 0
        for e in range(tr_ptr.shape[0] - 1):
            for p in range(tr_ptr[e], tr_ptr[e + 1]):
                t = tr_ids[p]
                _ud_time_update(L, d, nc, phi_cc[t], phi_drv[t], drv[t], lam[t], ilam[t], S[t], G[t], g[t], nS[t], a)
                _propagate_factor(X, nc, phi_cc[t], phi_drv[t], drv[t], lam[t], markov[t], nmk[t], T)
                for mb in range(B):
                    P = C[mb]
                    _propagate_member(P, nc, phi_cc[t], phi_drv[t], drv[t], lam[t], markov[t], nmk[t], T)
                    if mb < npr:
                        for x in range(qn[t, mb]):
                            i = qsup[t, mb, x]
                            for y in range(qn[t, mb]):
                                P[i, qsup[t, mb, y]] += qblk[t, mb, x, y]
            s0, s1 = sc_ptr[e], sc_ptr[e + 1]
            m = s1 - s0
            if m > 0:
                for j in range(m):
                    s = s0 + j
                    val = bierman_rows(L, d, H[s], R[s], f, v, b, nz)
                    if val <= 0.0:
                        bad += 1
                        for i in range(n):
                            Kt[j, i] = 0.0
                    else:
                        for i in range(n):
                            Kt[j, i] = b[i] / val
                    c = 0
                    for i in range(n):
                        if H[s, i] != 0.0:
                            hnz[j, c] = i
                            c += 1
                    hn[j] = c
                # W_j = A_m ... A_{j+1} k_j (A_i = I - k_i h_i)
                for j in range(m):
                    for i in range(n):
                        Wt[j, i] = Kt[j, i]
                    for i2 in range(j + 1, m):
                        hw = 0.0
                        for x in range(hn[i2]):
                            hw += H[s0 + i2, hnz[i2, x]] * Wt[j, hnz[i2, x]]
                        for i in range(n):
                            Wt[j, i] -= Kt[i2, i] * hw
                    sr = np.sqrt(R[s0 + j])
                    for i in range(n):
                        U[j, i] = sr * Wt[j, i]
                # X <- X - W (H X)
                for j in range(m):
                    for c in range(q):
                        HX[j, c] = 0.0
                    for x in range(hn[j]):
                        i = hnz[j, x]
                        hv = H[s0 + j, i]
                        for c in range(q):
                            HX[j, c] += hv * X[i, c]
                for i in range(n):
                    for j in range(m):
                        w = Wt[j, i]
                        if w != 0.0:
                            for c in range(q):
                                X[i, c] -= w * HX[j, c]
                for mb in range(B):
                    for j in range(m):
                        own[j] = owner[s0 + j] == mb
                    _update_member(C[mb], Wt, H[s0:s1], hnz, hn, m, U, own, Yt, Zt)
            k = out_idx[e]
            if k >= 0:
                acc[:] = 0.0
                for j in range(n):
                    dj = d[j]
                    for i in range(j):
                        x = L[j, i]
                        acc[i] += x * x * dj
                    acc[j] += dj
                for i in range(n):
                    sig[k, i] = np.sqrt(max(acc[i], 0.0))
                for j in range(drows.shape[1]):
                    dsig[k, j] = np.sqrt(max(_ud_quadform(L, d, drows[k, j]), 0.0))
                for i in range(n):
                    for c in range(q):
                        budget[k, i, col[c]] += X[i, c] * X[i, c]
                    for mb in range(B):
                        budget[k, i, cov_src[mb]] = C[mb, i, i]
                for j in range(drows.shape[1]):
                    r = drows[k, j]
                    c2 = 0
                    for i in range(n):
                        if r[i] != 0.0:
                            nz[c2] = i
                            c2 += 1
                    for c in range(q):
                        rx[c] = 0.0
                    for x in range(c2):
                        ri = r[nz[x]]
                        for c in range(q):
                            rx[c] += ri * X[nz[x], c]
                    for c in range(q):
                        derived[k, j, col[c]] += rx[c] * rx[c]
                    for mb in range(B):
                        P = C[mb]
                        tot = 0.0
                        for x in range(c2):
                            i = nz[x]
                            t2 = 0.0
                            for y in range(c2):
                                t2 += P[i, nz[y]] * r[nz[y]]
                            tot += r[i] * t2
                        derived[k, j, cov_src[mb]] = tot
        return bad
