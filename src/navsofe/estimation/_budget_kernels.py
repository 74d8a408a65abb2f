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
