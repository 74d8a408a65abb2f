"""Compiled joint covariance of a mismatched filter: truth x, error e and the filter's own P.

The primitives work on transitions in block form (internal or kernel order: the coupled
states C first, then the diagonal states D), Phi = [[Phi_cc, Phi_cd], [0, diag(lam)]], with
only the D columns that drive C kept in Phi_cd (``phi_drv`` = Phi_cd[:, drv], zero-padded):
identity and diagonal rows cost nothing.

* :func:`phi_left`: Phi X; :func:`phi_right_t`: X Phi^T; :func:`phi_sandwich`: Phi P Phi^T
  (plus Qd in block form) of a symmetric P, in place;
* :func:`map_times_phi` / :func:`phi_times_map`: M Phi_t and Phi_f M for a map M stored as
  padded sparse rows (``ptr``, ``col``, ``val``);
* :func:`joint_step`: one step of [x; e] (docs/engine.md, "combination states"), with
  D = M1 Phi_t - Phi_f M0 formed from the sparse rows and used on its nonzero rows and
  columns only (entries below 1e-12 of |M1 Phi_t| + |Phi_f M0| are round-off: zero),

      Pte+ = Phi_t (Ptt D^T + Pte Phi_f^T) + Qt M1^T
      Pee+ = D Ptt D^T + D Pte Phi_f^T + (.)^T + Phi_f Pee Phi_f^T + M1 Qt M1^T
      Ptt+ = Phi_t Ptt Phi_t^T + Qt;

* :func:`joint_update`: a scalar update with the filter's gain k and row h, truth row H_t,
  g = H_t - h M (Pte, Pee only; Ptt is not changed by an update)

      alpha = h Pee h^T + g Ptt g^T + 2 h Pte^T g^T + r_t
      Pte+ = Pte - (Pte h^T + Ptt g^T) k^T
      Pee+ = Pee - k c^T - c k^T + alpha k k^T,   c = Pee h^T + Pte^T g^T;

* :func:`run_events_joint`: a block of events (propagations, scalar updates on the joint
  covariance and on the filter's U-D factors by Bierman's update, output records) in one call.

The NumPy event loop of :mod:`navsofe.estimation.covariance` computes the same and is the
reference (and the path without numba).
"""

from __future__ import annotations

import numpy as np

from navsofe._numba import HAVE_NUMBA, numba

__all__ = ["HAVE_NUMBA", "ROUNDOFF"]

#: relative size of M1 Phi_t - Phi_f M0 taken as round-off (the two discretisations of one F)
ROUNDOFF = 1e-12

if HAVE_NUMBA:  # pragma: no cover - compiled code is exercised through run_covariance
    from navsofe.estimation._kernels import bierman_rows
    from navsofe.estimation._matched_kernels import _ud_quadform, _ud_time_update

    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")

    @_jit
    def phi_left(phi_cc, phi_drv, drv, lam, X, out):
        """out = Phi X for X (n, k) (out distinct from X)."""
        nc = phi_cc.shape[0]
        n, k = X.shape
        m = drv.shape[0] if nc > 0 else 0
        for i in range(nc):
            for j in range(k):
                out[i, j] = 0.0
            for p in range(nc):
                w = phi_cc[i, p]
                if w != 0.0:
                    for j in range(k):
                        out[i, j] += w * X[p, j]
            for a in range(m):
                w = phi_drv[i, a]
                if w != 0.0:
                    r = nc + drv[a]
                    for j in range(k):
                        out[i, j] += w * X[r, j]
        for i in range(n - nc):
            li = lam[i]
            for j in range(k):
                out[nc + i, j] = li * X[nc + i, j]

    @_jit
    def _coupled_rows_t(phi_cc, phi_drv, drv, Xt, top):
        """top (nc, k) = [Phi_cc, Phi_drv] Xt, Xt (nc + m, k) holding the coupled and driving
        columns of a matrix as rows (row-axpy form: the zeros of Phi cost nothing)."""
        nc = phi_cc.shape[0]
        m = drv.shape[0]
        k = Xt.shape[1]
        top[:, :] = 0.0
        for i in range(nc):
            for p in range(nc):
                w = phi_cc[i, p]
                if w != 0.0:
                    for r in range(k):
                        top[i, r] += w * Xt[p, r]
            for a in range(m):
                w = phi_drv[i, a]
                if w != 0.0:
                    for r in range(k):
                        top[i, r] += w * Xt[nc + a, r]

    @_jit
    def phi_right_t(X, phi_cc, phi_drv, drv, lam, out):
        """out = X Phi^T for X (k, n) (out distinct from X): the coupled columns as
        (Phi_c X^T)^T from a transposed copy of X's coupled and driving columns."""
        nc = phi_cc.shape[0]
        k, n = X.shape
        m = drv.shape[0] if nc > 0 else 0
        if nc > 0:
            Xt = np.empty((nc + m, k))
            for r in range(k):
                for p in range(nc):
                    Xt[p, r] = X[r, p]
                for a in range(m):
                    Xt[nc + a, r] = X[r, nc + drv[a]]
            top = np.empty((nc, k))
            _coupled_rows_t(phi_cc, phi_drv, drv, Xt, top)
            for r in range(k):
                for i in range(nc):
                    out[r, i] = top[i, r]
        for r in range(k):
            for j in range(n - nc):
                out[r, nc + j] = X[r, nc + j] * lam[j]

    @_jit
    def phi_sandwich(P, phi_cc, phi_drv, drv, lam, qcc, qcd, qdd, noise):
        """P <- Phi P Phi^T (+ Qd in block form when ``noise``), P symmetric (n, n), in place."""
        nc = phi_cc.shape[0]
        n = P.shape[0]
        nd = n - nc
        if nc > 0:
            R = np.empty((nc, n))
            m = drv.shape[0]
            for i in range(nc):  # R = Phi_c P, the coupled rows
                for j in range(n):
                    R[i, j] = 0.0
                for p in range(nc):
                    w = phi_cc[i, p]
                    if w != 0.0:
                        for j in range(n):
                            R[i, j] += w * P[p, j]
                for a in range(m):
                    w = phi_drv[i, a]
                    if w != 0.0:
                        r = nc + drv[a]
                        for j in range(n):
                            R[i, j] += w * P[r, j]
            Rt = np.empty((nc + m, nc))  # R's coupled and driving columns as rows
            for i in range(nc):
                for p in range(nc):
                    Rt[p, i] = R[i, p]
                for a in range(m):
                    Rt[nc + a, i] = R[i, nc + drv[a]]
            cc = np.empty((nc, nc))  # cc = Phi_c R_c^T = (R Phi_c^T)^T
            _coupled_rows_t(phi_cc, phi_drv, drv, Rt, cc)
            for i in range(nc):
                for j in range(i, nc):  # (R Phi_c^T)_ij, symmetrised
                    v = 0.5 * (cc[i, j] + cc[j, i])
                    if noise:
                        v += qcc[i, j]
                    P[i, j] = v
                    P[j, i] = v
                for j in range(nd):
                    v = R[i, nc + j] * lam[j]
                    if noise:
                        v += qcd[i, j]
                    P[i, nc + j] = v
                    P[nc + j, i] = v
        for i in range(nd):
            li = lam[i]
            for j in range(nd):
                P[nc + i, nc + j] *= li * lam[j]
            if noise:
                P[nc + i, nc + i] += qdd[i]

    @_jit
    def map_times_phi(ptr, col, val, phi_cc, phi_drv, drv, lam, out):
        """out = M Phi for M (nr, n) in sparse rows (row i: col/val[ptr[i]:ptr[i+1]])."""
        nc = phi_cc.shape[0]
        m = drv.shape[0] if nc > 0 else 0
        out[:, :] = 0.0
        for i in range(ptr.shape[0] - 1):
            for p in range(ptr[i], ptr[i + 1]):
                j = col[p]
                w = val[p]
                if j < nc:
                    for b in range(nc):
                        out[i, b] += w * phi_cc[j, b]
                    for a in range(m):
                        out[i, nc + drv[a]] += w * phi_drv[j, a]
                else:
                    out[i, j] += w * lam[j - nc]

    @_jit
    def phi_times_map(phi_cc, phi_drv, drv, lam, ptr, col, val, out):
        """out = Phi M for Phi (n, n) in block form and M (n, nt) in sparse rows."""
        nc = phi_cc.shape[0]
        n = ptr.shape[0] - 1
        m = drv.shape[0] if nc > 0 else 0
        out[:, :] = 0.0
        for i in range(nc):
            for k in range(nc):
                w = phi_cc[i, k]
                if w != 0.0:
                    for p in range(ptr[k], ptr[k + 1]):
                        out[i, col[p]] += w * val[p]
            for a in range(m):
                w = phi_drv[i, a]
                if w != 0.0:
                    k = nc + drv[a]
                    for p in range(ptr[k], ptr[k + 1]):
                        out[i, col[p]] += w * val[p]
        for i in range(nc, n):
            w = lam[i - nc]
            for p in range(ptr[i], ptr[i + 1]):
                out[i, col[p]] += w * val[p]

    @_jit
    def noise_times_map_t(qcc, qcd, qdd, ptr, col, val, out):
        """out = Qd M^T (nt, nf) for Qd in block form (qcc, qcd, diag qdd) and M in sparse rows."""
        nc = qcc.shape[0]
        nd = qdd.shape[0]
        out[:, :] = 0.0
        for i in range(ptr.shape[0] - 1):
            for p in range(ptr[i], ptr[i + 1]):
                j = col[p]
                w = val[p]
                if j < nc:
                    for a in range(nc):
                        out[a, i] += w * qcc[a, j]
                    for b in range(nd):
                        out[nc + b, i] += w * qcd[j, b]
                else:
                    jd = j - nc
                    for a in range(nc):
                        out[a, i] += w * qcd[a, jd]
                    out[j, i] += w * qdd[jd]

    @_jit
    def map_left(ptr, col, val, X, out):
        """out = M X for M (nr, n) in sparse rows and X (n, k)."""
        out[:, :] = 0.0
        k = X.shape[1]
        for i in range(ptr.shape[0] - 1):
            for p in range(ptr[i], ptr[i + 1]):
                j = col[p]
                w = val[p]
                for b in range(k):
                    out[i, b] += w * X[j, b]

    @_jit
    def joint_step(Ptt, Pte, Pee, tphi_cc, tphi_drv, tdrv, tlam, qcc, qcd, qdd,
                   fphi_cc, fphi_drv, fdrv, flam, p0, c0, v0, p1, c1, v1, A, B, QtT, TQtT, Z, rows, cols):
        """One step of the joint covariance (module docstring); A, B (nf, nt), QtT (nt, nf),
        TQtT, Z (nt, nf), rows (nf,), cols (nt,) are work arrays."""
        nt = Ptt.shape[0]
        nf = Pee.shape[0]
        map_times_phi(p1, c1, v1, tphi_cc, tphi_drv, tdrv, tlam, A)  # M1 Phi_t
        phi_times_map(fphi_cc, fphi_drv, fdrv, flam, p0, c0, v0, B)  # Phi_f M0
        nr = 0
        for i in range(nf):
            hit = False
            for j in range(nt):
                a = A[i, j]
                b = B[i, j]
                dv = a - b
                if dv != 0.0 and abs(dv) > ROUNDOFF * (abs(a) + abs(b)):
                    A[i, j] = dv
                    hit = True
                else:
                    A[i, j] = 0.0
            if hit:
                rows[nr] = i
                nr += 1
        ncl = 0
        for j in range(nt):
            for r in range(nr):
                if A[rows[r], j] != 0.0:
                    cols[ncl] = j
                    ncl += 1
                    break
        noise_times_map_t(qcc, qcd, qdd, p1, c1, v1, QtT)  # Qt M1^T
        map_left(p1, c1, v1, QtT, TQtT)  # M1 Qt M1^T
        phi_right_t(Pte, fphi_cc, fphi_drv, fdrv, flam, Z)  # Z = Pte Phi_f^T
        phi_sandwich(Pee, fphi_cc, fphi_drv, fdrv, flam, qcc, qcd, qdd, False)
        for i in range(nf):
            for j in range(nf):
                Pee[i, j] += 0.5 * (TQtT[i, j] + TQtT[j, i])
        if nr > 0 and ncl > 0:
            Y = np.zeros((nt, nr))  # Ptt D^T on D's rows and columns
            for i in range(nt):
                for c in range(ncl):
                    pc = Ptt[i, cols[c]]
                    if pc != 0.0:
                        for r in range(nr):
                            Y[i, r] += pc * A[rows[r], cols[c]]
            for r in range(nr):
                i = rows[r]
                for c in range(ncl):
                    dv = A[i, cols[c]]
                    if dv != 0.0:
                        j0 = cols[c]
                        for j in range(nf):  # D Pte Phi_f^T and its transpose
                            x = dv * Z[j0, j]
                            Pee[i, j] += x
                            Pee[j, i] += x
                for s2 in range(r, nr):  # D Ptt D^T
                    acc1 = 0.0
                    acc2 = 0.0
                    for c in range(ncl):
                        acc1 += A[i, cols[c]] * Y[cols[c], s2]
                        acc2 += A[rows[s2], cols[c]] * Y[cols[c], r]
                    v = 0.5 * (acc1 + acc2)
                    Pee[i, rows[s2]] += v
                    if s2 != r:
                        Pee[rows[s2], i] += v
            for i in range(nt):
                for r in range(nr):
                    Z[i, rows[r]] += Y[i, r]
        phi_left(tphi_cc, tphi_drv, tdrv, tlam, Z, Pte)
        for i in range(nt):
            for j in range(nf):
                Pte[i, j] += QtT[i, j]
        phi_sandwich(Ptt, tphi_cc, tphi_drv, tdrv, tlam, qcc, qcd, qdd, True)

    @_jit
    def joint_update(Ptt, Pte, Pee, h, k, ht, rt, ptr, col, val, g, u, w, pg, ph):
        """The rank-one joint update (module docstring); returns alpha, the true residual
        variance. g, u, w (nf or nt), pg, ph (nt) are work arrays."""
        nt = Ptt.shape[0]
        nf = Pee.shape[0]
        for j in range(nt):
            g[j] = ht[j]
        for i in range(nf):
            hi = h[i]
            if hi != 0.0:
                for p in range(ptr[i], ptr[i + 1]):
                    g[col[p]] -= hi * val[p]
        u[:] = 0.0
        ph[:] = 0.0
        for i in range(nf):
            hi = h[i]
            if hi != 0.0:
                for a in range(nf):
                    u[a] += Pee[i, a] * hi  # Pee symmetric: its row
                for a in range(nt):
                    ph[a] += Pte[a, i] * hi
        w[:] = 0.0
        pg[:] = 0.0
        for j in range(nt):
            gj = g[j]
            if gj != 0.0:
                for a in range(nf):
                    w[a] += Pte[j, a] * gj
                for a in range(nt):
                    pg[a] += Ptt[j, a] * gj  # Ptt symmetric: its row
        alpha = rt
        for i in range(nf):
            alpha += h[i] * u[i] + 2.0 * h[i] * w[i]
        for j in range(nt):
            alpha += g[j] * pg[j]
        for a in range(nt):
            x = ph[a] + pg[a]
            if x != 0.0:
                for b in range(nf):
                    Pte[a, b] -= x * k[b]
        for a in range(nf):
            ka = k[a]
            ca = u[a] + w[a]
            for b in range(nf):
                Pee[a, b] += -ka * (u[b] + w[b]) - ca * k[b] + alpha * ka * k[b]
        return alpha

    @_jit
    def run_events_joint(Ptt, Pte, Pee, L, d, nc, tr_ptr, t_ids, f_ids, m0_ids, m1_ids,
                         tphi_cc, tphi_drv, tdrv, tlam, qcc, qcd, qdd,
                         fphi_cc, fphi_drv, fdrv, flam, ilam, S, G, gq, nS,
                         mptr, mcol, mval, sc_ptr, H, R, HT, RT, sc_map,
                         out_idx, drows, sig_f, sig_t, dsig_f, dsig_t, res_sig, res_true, sc_offset):
        """Events e = 0..E-1: steps tr_ptr[e]:tr_ptr[e+1] (truth table t_ids, filter table
        f_ids, maps m0_ids / m1_ids at the step's ends), then scalar updates sc_ptr[e]:
        sc_ptr[e+1] (filter rows H, R in kernel order, truth rows HT, RT, the map sc_map at
        the update), then an output record when out_idx[e] >= 0. The filter's covariance is
        carried as U-D factors (L = U^T, d), propagated as in
        :func:`~navsofe.estimation._matched_kernels.run_events_ud`. Returns the count of
        non-positive innovation variances."""
        nt = Ptt.shape[0]
        nf = Pee.shape[0]
        A = np.empty((nf, nt))
        B = np.empty((nf, nt))
        QtT = np.empty((nt, nf))
        TQtT = np.empty((nf, nf))
        Z = np.empty((nt, nf))
        rows = np.empty(nf, dtype=np.int64)
        cols = np.empty(nt, dtype=np.int64)
        a = np.empty(nf)
        f = np.empty(nf)
        v = np.empty(nf)
        b = np.empty(nf)
        kg = np.empty(nf)
        nz = np.empty(nf, dtype=np.int64)
        g = np.empty(nt)
        u = np.empty(nf)
        w = np.empty(nf)
        pg = np.empty(nt)
        ph = np.empty(nt)
        acc = np.empty(nf)
        bad = 0
        for e in range(tr_ptr.shape[0] - 1):
            for s in range(tr_ptr[e], tr_ptr[e + 1]):
                tt = t_ids[s]
                ft = f_ids[s]
                k0 = m0_ids[s]
                k1 = m1_ids[s]
                joint_step(Ptt, Pte, Pee, tphi_cc[tt], tphi_drv[tt], tdrv[tt], tlam[tt], qcc[tt], qcd[tt], qdd[tt],
                           fphi_cc[ft], fphi_drv[ft], fdrv[ft], flam[ft], mptr[k0], mcol[k0], mval[k0],
                           mptr[k1], mcol[k1], mval[k1], A, B, QtT, TQtT, Z, rows, cols)
                _ud_time_update(L, d, nc, fphi_cc[ft], fphi_drv[ft], fdrv[ft], flam[ft], ilam[ft], S[ft], G[ft],
                                gq[ft], nS[ft], a)
            for s in range(sc_ptr[e], sc_ptr[e + 1]):
                val = bierman_rows(L, d, H[s], R[s], f, v, b, nz)
                if val <= 0.0:
                    bad += 1
                    res_sig[sc_offset + s] = 0.0
                    res_true[sc_offset + s] = 0.0
                    continue
                res_sig[sc_offset + s] = np.sqrt(val)
                for i in range(nf):
                    kg[i] = b[i] / val
                km = sc_map[s]
                alpha = joint_update(Ptt, Pte, Pee, H[s], kg, HT[s], RT[s], mptr[km], mcol[km], mval[km],
                                     g, u, w, pg, ph)
                res_true[sc_offset + s] = np.sqrt(max(alpha, 0.0))
            k = out_idx[e]
            if k >= 0:
                acc[:] = 0.0
                for j in range(nf):
                    dj = d[j]
                    for i in range(j):
                        x = L[j, i]
                        acc[i] += x * x * dj
                    acc[j] += dj
                for i in range(nf):
                    sig_f[k, i] = np.sqrt(max(acc[i], 0.0))
                    sig_t[k, i] = np.sqrt(max(Pee[i, i], 0.0))
                for j in range(drows.shape[1]):
                    row = drows[k, j]
                    dsig_f[k, j] = np.sqrt(max(_ud_quadform(L, d, row), 0.0))
                    q = 0.0
                    for i in range(nf):
                        ri = row[i]
                        if ri != 0.0:
                            for m in range(nf):
                                q += ri * Pee[i, m] * row[m]
                    dsig_t[k, j] = np.sqrt(max(q, 0.0))
        return bad
