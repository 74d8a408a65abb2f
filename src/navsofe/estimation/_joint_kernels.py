"""Compiled joint covariance of a mismatched filter: truth x, error e and the filter's own P.

The primitives work on transitions in block form (internal or kernel order: the coupled
states C first, then the diagonal states D), Phi = [[Phi_cc, Phi_cd], [0, diag(lam)]], with
only the D columns that drive C kept in Phi_cd (``phi_drv`` = Phi_cd[:, drv], zero-padded):
identity and diagonal rows cost nothing.

* :func:`phi_left`: Phi X; :func:`phi_right_t`: X Phi^T; :func:`phi_sandwich`: Phi P Phi^T
  (plus Qd in block form) of a symmetric P, in place;
* :func:`add_map_noise`: Qd M^T and M Qd M^T for a map M stored as padded sparse rows
  (``ptr``, ``col``, ``val``) and columns (``cptr``, ``crow``, ``cval``);
* :func:`joint_step`: one step of [x; e] (docs/engine.md, "combination states"), with
  D = M1 Phi_t - Phi_f M0 formed row by row on the entries the sparse rows touch, kept
  sparse and used on its nonzero entries only (entries below 1e-12 of |M1 Phi_t| + |Phi_f M0|
  are round-off: zero),

      Pte+ = Phi_t (Ptt D^T + Pte Phi_f^T) + Qt M1^T
      Pee+ = D Ptt D^T + D Pte Phi_f^T + (.)^T + Phi_f Pee Phi_f^T + M1 Qt M1^T
      Ptt+ = Phi_t Ptt Phi_t^T + Qt;

* :func:`joint_update`: a scalar update with the filter's gain k and row h, truth row H_t,
  g = H_t - h M (Pte, Pee only; Ptt is not changed by an update)

      alpha = h Pee h^T + g Ptt g^T + 2 h Pte^T g^T + r_t
      Pte+ = Pte - (Pte h^T + Ptt g^T) k^T
      Pee+ = Pee - k c^T - c k^T + alpha k k^T,   c = Pee h^T + Pte^T g^T
           = Pee + k z^T + z k^T,   z = alpha k / 2 - c;

* :func:`run_events_joint`: a block of events (propagations, scalar updates on the joint
  covariance and on the filter's U-D factors by Bierman's update, output records) in one call;
  with ``compose``, the steps of one event (the fighter's two 1 s steps between its 2 s
  updates) are one joint step of their composed transitions (:func:`_compose_phi`,
  :func:`_compose_noise`: Phi = Phi_2 Phi_1, Qd = Phi_2 Qd_1 Phi_2^T + Qd_2, the algebra of
  :func:`~navsofe.estimation.compose.compose_blocks`; exact, the products in another order:
  within 2e-13 of step by step), the filter's U-D factors still stepped one step at a time.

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
    def _coupled_rows(phi_cc, phi_drv, drv, X, out):
        """out[:nc] = Phi_c X = Phi_cc X_c + Phi_drv X[drv], the coupled rows of Phi X for X
        (n, k) (row-axpy form: the zeros of Phi cost nothing)."""
        nc = phi_cc.shape[0]
        k = X.shape[1]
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

    @_jit
    def _coupled_rows_sparse(phi_cc, phi_drv, drv, X, out, lists):
        """out[:nc] = Phi_c X as :func:`_coupled_rows`, each entry the same sum in the same order,
        the zeros of X skipped too (they add nothing): an input row of X that is all zeros is
        skipped; with ``lists``, a row with few nonzeros (under a quarter) is used on them only
        (for the truth's noise part, whose noiseless random constants keep their rows at zero,
        and the initial-condition factor W_x, one entry a row on most states); without, a
        nonzero row is used whole (the error blocks the updates fill: the scan stops at the
        row's first nonzero).
        """
        nc = phi_cc.shape[0]
        k = X.shape[1]
        m = drv.shape[0] if nc > 0 else 0
        cnt = np.zeros(nc + m, dtype=np.int64)
        cols = np.empty((nc + m, k if lists else 1), dtype=np.int64)
        for p in range(nc + m):
            r = p if p < nc else nc + drv[p - nc]
            c = 0
            if lists:
                for j in range(k):  # branch-free: the column is written, kept where the entry is nonzero
                    cols[p, c] = j
                    c += X[r, j] != 0.0
            else:
                for j in range(k):
                    if X[r, j] != 0.0:
                        c = k
                        break
            cnt[p] = c
        for i in range(nc):
            for j in range(k):
                out[i, j] = 0.0
            for p in range(nc + m):
                c = cnt[p]
                if c == 0:
                    continue
                w = phi_cc[i, p] if p < nc else phi_drv[i, p - nc]
                if w == 0.0:
                    continue
                r = p if p < nc else nc + drv[p - nc]
                if 4 * c < k:
                    for e in range(c):
                        j = cols[p, e]
                        out[i, j] += w * X[r, j]
                else:
                    for j in range(k):
                        out[i, j] += w * X[r, j]

    @_jit
    def _not_one(lam):
        """The indices j with lam[j] != 1 (a random constant's lam is exactly 1: x * 1 = x)."""
        out = np.empty(lam.shape[0], dtype=np.int64)
        n = 0
        for j in range(lam.shape[0]):
            if lam[j] != 1.0:
                out[n] = j
                n += 1
        return out[:n]

    @_jit
    def phi_left_inplace(phi_cc, phi_drv, drv, lam, X, top, lists):
        """X <- Phi X for X (n, k), in place (``top`` (nc, k) a work array): the same numbers
        as :func:`phi_left`, the rows with lam = 1 left as they are (``lists``: X mostly zeros,
        :func:`_coupled_rows_sparse`)."""
        nc = phi_cc.shape[0]
        n, k = X.shape
        _coupled_rows_sparse(phi_cc, phi_drv, drv, X, top, lists)
        for i in range(n - nc):
            li = lam[i]
            if li != 1.0:
                for j in range(k):
                    X[nc + i, j] *= li
        for i in range(nc):
            for j in range(k):
                X[i, j] = top[i, j]

    @_jit
    def phi_right_t_inplace(X, phi_cc, phi_drv, drv, lam):
        """X <- X Phi^T for X (k, n), in place, row by row: the same numbers as
        :func:`phi_right_t` (each coupled entry sums the same terms in the same order; a
        skipped term is 0 * phi), no transposed copies, the columns with lam = 1 untouched."""
        nc = phi_cc.shape[0]
        k, n = X.shape
        m = drv.shape[0] if nc > 0 else 0
        nu = _not_one(lam)
        PT = np.empty((nc + m, nc))  # row p: column p of [Phi_cc, Phi_drv]
        for i in range(nc):
            for p in range(nc):
                PT[p, i] = phi_cc[i, p]
            for a in range(m):
                PT[nc + a, i] = phi_drv[i, a]
        idx = np.empty(nc + m, dtype=np.int64)  # the input columns
        for p in range(nc + m):
            idx[p] = p if p < nc else nc + drv[p - nc]
        c = np.empty(nc)
        for r in range(k):
            for i in range(nc):
                c[i] = 0.0
            live = False  # a row that is zero on the inputs (most of the truth's noise part) adds nothing
            for p in range(nc + m):
                if X[r, idx[p]] != 0.0:
                    live = True
                    break
            if live:  # branch-free: a zero input adds 0 * phi
                for p in range(nc + m):
                    x = X[r, idx[p]]
                    for i in range(nc):
                        c[i] += PT[p, i] * x
            for e in range(nu.shape[0]):
                j = nu[e]
                X[r, nc + j] *= lam[j]
            for i in range(nc):
                X[r, i] = c[i]

    @_jit
    def phi_left(phi_cc, phi_drv, drv, lam, X, out):
        """out = Phi X for X (n, k) (out distinct from X)."""
        nc = phi_cc.shape[0]
        n, k = X.shape
        _coupled_rows(phi_cc, phi_drv, drv, X, out)
        for i in range(n - nc):
            li = lam[i]
            for j in range(k):
                out[nc + i, j] = li * X[nc + i, j]

    @_jit
    def _coupled_rows_t(phi_cc, phi_drv, drv, Xt, top):
        """top (nc, k) = [Phi_cc, Phi_drv] Xt, Xt (nc + m, k) holding the coupled and driving
        columns of a matrix as rows (row-axpy form: the zeros of Phi cost nothing)."""
        _coupled_rows(phi_cc, phi_drv, np.arange(drv.shape[0]), Xt, top)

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
    def phi_sandwich(P, phi_cc, phi_drv, drv, lam, qcc, qcd, qdd, noise, lists):
        """P <- Phi P Phi^T (+ Qd in block form when ``noise``), P symmetric (n, n), in place
        (``lists``: P mostly zeros, :func:`_coupled_rows_sparse`)."""
        nc = phi_cc.shape[0]
        R = np.empty((nc, P.shape[0]))
        if nc > 0:
            _coupled_rows_sparse(phi_cc, phi_drv, drv, P, R, lists)  # R = Phi_c P
        sandwich_from_rows(P, R, phi_cc, phi_drv, drv, lam, qcc, qcd, qdd, noise)

    @_jit
    def sandwich_from_rows(P, R, phi_cc, phi_drv, drv, lam, qcc, qcd, qdd, noise):
        """:func:`phi_sandwich` given R = Phi_c P (nc, n), the coupled rows of Phi P."""
        nc = phi_cc.shape[0]
        n = P.shape[0]
        nd = n - nc
        if nc > 0:
            m = drv.shape[0]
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
        nu = _not_one(lam)
        for i in range(nd):
            li = lam[i]
            if li == 1.0:  # li lam_j = lam_j: only the columns with lam_j != 1 change
                for e in range(nu.shape[0]):
                    j = nu[e]
                    P[nc + i, nc + j] *= lam[j]
            else:
                for j in range(nd):
                    P[nc + i, nc + j] *= li * lam[j]
            if noise:
                P[nc + i, nc + i] += qdd[i]

    @_jit
    def _touch(b, mark, touched, nto):
        """Record column b in a sparse row's pattern (touched[:nto]) once; the new count."""
        if mark[b] == 0:
            mark[b] = 1
            touched[nto] = b
            return nto + 1
        return nto

    @_jit
    def _row_nonzero(X, c):
        """1 if row c of X has a nonzero entry, else 0."""
        for a in range(X.shape[1]):
            if X[c, a] != 0.0:
                return 1
        return 0

    @_jit
    def _qt_column(qcc, qcd, qdd, j, out_idx, out_val):
        """The nonzero entries of column j of Qd (block form); returns their count."""
        nc = qcc.shape[0]
        nd = qdd.shape[0]
        n = 0
        if j < nc:
            for a in range(nc):
                v = qcc[a, j]
                if v != 0.0:
                    out_idx[n] = a
                    out_val[n] = v
                    n += 1
            for b in range(nd):
                v = qcd[j, b]
                if v != 0.0:
                    out_idx[n] = nc + b
                    out_val[n] = v
                    n += 1
        else:
            jd = j - nc
            for a in range(nc):
                v = qcd[a, jd]
                if v != 0.0:
                    out_idx[n] = a
                    out_val[n] = v
                    n += 1
            if qdd[jd] != 0.0:
                out_idx[n] = j
                out_val[n] = qdd[jd]
                n += 1
        return n

    @_jit
    def add_map_noise(Pte, Pee, qcc, qcd, qdd, ptr, col, val, cptr, crow, cval, qi, qv):
        """Pte += Qd M^T and Pee += M Qd M^T for M in sparse rows (ptr, col, val) and columns
        (cptr, crow, cval); qi, qv (n_t,) are work arrays."""
        for i in range(ptr.shape[0] - 1):
            for p in range(ptr[i], ptr[i + 1]):
                j = col[p]
                w = val[p]
                nq = _qt_column(qcc, qcd, qdd, j, qi, qv)
                for e in range(nq):
                    jj = qi[e]
                    x = w * qv[e]
                    Pte[jj, i] += x
                    for pp in range(cptr[jj], cptr[jj + 1]):
                        Pee[i, crow[pp]] += x * cval[pp]

    @_jit
    def joint_step(Ptt, Pte, Pee, Wx, We, tphi_cc, tphi_drv, tdrv, tlam, qcc, qcd, qdd,
                   fphi_cc, fphi_drv, fdrv, flam, p0, c0, v0, p1, c1, v1, cp1, cr1, cv1, work, iwork):
        """One step of the joint covariance (module docstring). D = M1 Phi_t - Phi_f M0 is
        formed row by row on the entries the sparse rows touch and kept sparse (``work``
        (3 n_t + n_f n_t + n_t n_f), ``iwork`` (3 n_t + n_f + 1 + n_f n_t) are work arrays)."""
        nt = Ptt.shape[0]
        nf = Pee.shape[0]
        nct = tphi_cc.shape[0]
        mt = tdrv.shape[0] if nct > 0 else 0
        ncf = fphi_cc.shape[0]
        mf = fdrv.shape[0] if ncf > 0 else 0
        arow = work[:nt]
        brow = work[nt:2 * nt]
        qv = work[2 * nt:3 * nt]
        dval = work[3 * nt:3 * nt + nf * nt]
        touched = iwork[:nt]
        mark = iwork[nt:2 * nt]
        qi = iwork[2 * nt:3 * nt]
        dptr = iwork[3 * nt:3 * nt + nf + 1]
        dcol = iwork[3 * nt + nf + 1:3 * nt + nf + 1 + nf * nt]
        for j in range(nt):
            arow[j] = 0.0
            brow[j] = 0.0
            mark[j] = 0
        nnz = 0
        rows = np.empty(nf, dtype=np.int64)
        nr = 0
        for i in range(nf):
            dptr[i] = nnz
            nto = 0
            for p in range(p1[i], p1[i + 1]):  # row i of M1 Phi_t
                j = c1[p]
                w = v1[p]
                if j < nct:
                    for b in range(nct):
                        arow[b] += w * tphi_cc[j, b]
                        nto = _touch(b, mark, touched, nto)
                    for a in range(mt):
                        b = nct + tdrv[a]
                        arow[b] += w * tphi_drv[j, a]
                        nto = _touch(b, mark, touched, nto)
                else:
                    arow[j] += w * tlam[j - nct]
                    nto = _touch(j, mark, touched, nto)
            if i < ncf:  # row i of Phi_f M0
                for k in range(ncf + mf):
                    if k < ncf:
                        w = fphi_cc[i, k]
                        kk = k
                    else:
                        w = fphi_drv[i, k - ncf]
                        kk = ncf + fdrv[k - ncf]
                    if w != 0.0:
                        for p in range(p0[kk], p0[kk + 1]):
                            b = c0[p]
                            brow[b] += w * v0[p]
                            nto = _touch(b, mark, touched, nto)
            else:
                w = flam[i - ncf]
                for p in range(p0[i], p0[i + 1]):
                    b = c0[p]
                    brow[b] += w * v0[p]
                    nto = _touch(b, mark, touched, nto)
            for e in range(nto):
                b = touched[e]
                a = arow[b]
                c = brow[b]
                dv = a - c
                if dv != 0.0 and abs(dv) > ROUNDOFF * (abs(a) + abs(c)):
                    dcol[nnz] = b
                    dval[nnz] = dv
                    nnz += 1
                arow[b] = 0.0
                brow[b] = 0.0
                mark[b] = 0
            if nnz > dptr[i]:
                rows[nr] = i
                nr += 1
        dptr[nf] = nnz
        Z = Pte
        phi_right_t_inplace(Z, fphi_cc, fphi_drv, fdrv, flam)  # Z = Pte Phi_f^T (old Pte not needed again)
        # D's columns are mostly the truth's random constants a reduced filter drops (no noise:
        # their rows of the noise parts Ptt and Z are zero; one entry a row of W_x): the rows of
        # Ptt, Z and W_x that D reaches are classified once (-1: not yet), the zero terms skipped
        pz = mark  # Ptt row: 0 zero, 1 nonzero (``mark`` is cleared at the next step's start)
        zz = qi  # Z row: the same
        for j in range(nt):
            pz[j] = -1
            zz[j] = -1
        Yt = np.zeros((max(nr, 1), nt))  # (Ptt D^T)^T on D's rows (Ptt symmetric: its rows), old Ptt
        ylive = np.zeros(max(nr, 1), dtype=np.bool_)
        for r in range(nr):
            i = rows[r]
            for p in range(dptr[i], dptr[i + 1]):
                c = dcol[p]
                if pz[c] < 0:
                    pz[c] = _row_nonzero(Ptt, c)
                if pz[c] == 0:
                    continue
                ylive[r] = True
                dv = dval[p]
                for a in range(nt):
                    Yt[r, a] += dv * Ptt[c, a]
        for which in range(2):  # one call site: Phi_f Pee Phi_f^T, then Phi_t Ptt Phi_t^T + Qt
            if which == 0:
                phi_sandwich(Pee, fphi_cc, fphi_drv, fdrv, flam, qcc, qcd, qdd, False, False)
            else:
                phi_sandwich(Ptt, tphi_cc, tphi_drv, tdrv, tlam, qcc, qcd, qdd, True, True)
        for r in range(nr):
            i = rows[r]
            for p in range(dptr[i], dptr[i + 1]):
                c = dcol[p]
                if zz[c] < 0:
                    zz[c] = _row_nonzero(Z, c)
                if zz[c] == 0:
                    continue
                dv = dval[p]
                for j in range(nf):  # D Pte Phi_f^T and its transpose
                    x = dv * Z[c, j]
                    Pee[i, j] += x
                    Pee[j, i] += x
        for r in range(nr):  # D Ptt D^T, symmetrised
            i = rows[r]
            for s2 in range(r, nr):
                if not (ylive[r] or ylive[s2]):
                    continue  # both products zero
                i2 = rows[s2]
                acc1 = 0.0
                for p in range(dptr[i], dptr[i + 1]):
                    acc1 += dval[p] * Yt[s2, dcol[p]]
                acc2 = 0.0
                for p in range(dptr[i2], dptr[i2 + 1]):
                    acc2 += dval[p] * Yt[r, dcol[p]]
                v = 0.5 * (acc1 + acc2)
                Pee[i, i2] += v
                if s2 != r:
                    Pee[i2, i] += v
        for r in range(nr):
            if ylive[r]:
                i = rows[r]
                for a in range(nt):
                    Z[a, i] += Yt[r, a]
        phi_left_inplace(tphi_cc, tphi_drv, tdrv, tlam, Pte, np.empty((nct, nf)), False)  # Pte = Phi_t Z
        # the initial-condition factor: W_e+ = D W_x + Phi_f W_e, W_x+ = Phi_t W_x
        r0 = Wx.shape[1]
        if r0 > 0:
            phi_left_inplace(fphi_cc, fphi_drv, fdrv, flam, We, np.empty((ncf, r0)), False)
            wn = pz  # W_x row: its count of nonzeros (-1: not yet), listed in wcols where few
            for j in range(nt):
                wn[j] = -1
            wcols = np.empty((nt, r0), dtype=np.int64) if nr > 0 else np.empty((1, 1), dtype=np.int64)
            for r in range(nr):
                i = rows[r]
                for p in range(dptr[i], dptr[i + 1]):
                    c = dcol[p]
                    if wn[c] < 0:
                        n_c = 0
                        for b in range(r0):  # branch-free: the column is written, kept where nonzero
                            wcols[c, n_c] = b
                            n_c += Wx[c, b] != 0.0
                        wn[c] = n_c
                    n_c = wn[c]
                    if n_c == 0:
                        continue
                    dv = dval[p]
                    if 4 * n_c < r0:
                        for e in range(n_c):
                            b = wcols[c, e]
                            We[i, b] += dv * Wx[c, b]
                    else:
                        for b in range(r0):
                            We[i, b] += dv * Wx[c, b]
            phi_left_inplace(tphi_cc, tphi_drv, tdrv, tlam, Wx, np.empty((nct, r0)), True)
        add_map_noise(Pte, Pee, qcc, qcd, qdd, p1, c1, v1, cp1, cr1, cv1, qi, qv)  # + Qt M1^T, M1 Qt M1^T

    @_jit
    def _dense_cd(phi_drv, drv, out):
        """out (nc, nd) = Phi_cd from its driver columns (padding adds zeros to column 0)."""
        nc, nd = out.shape
        for i in range(nc):
            for j in range(nd):
                out[i, j] = 0.0
        m = drv.shape[0] if nc > 0 else 0
        for a in range(m):
            j = drv[a]
            for i in range(nc):
                out[i, j] += phi_drv[i, a]

    @_jit
    def _compose_phi(A1, B1, l1, A2, B2, l2, A, B, lam):
        """Phi_2 Phi_1 in block form (:func:`~navsofe.estimation.compose.compose_blocks`):
        A = A2 A1, B = A2 B1 + B2 diag(l1), lam = l2 l1 (B1, B2, B dense (nc, nd)); each
        column the same sum in the same order whatever the others (row-axpy form), so that
        two models sharing a column compose it to the same bits."""
        nc, nd = B.shape
        for i in range(nc):
            for j in range(nc):
                A[i, j] = 0.0
            for j in range(nd):
                B[i, j] = 0.0
            for p in range(nc):
                w = A2[i, p]
                if w != 0.0:
                    for j in range(nc):
                        A[i, j] += w * A1[p, j]
                    for j in range(nd):
                        B[i, j] += w * B1[p, j]
            for j in range(nd):
                B[i, j] += B2[i, j] * l1[j]
        for j in range(nd):
            lam[j] = l2[j] * l1[j]

    @_jit
    def _two_products(L1, R1, L2, R2, cols, ncols, out):
        """out (n, n) = L1 R1^T + L2[:, cols] R2[:, cols]^T (the first ``ncols`` of ``cols``)."""
        n = out.shape[0]
        m = L1.shape[1]
        for i in range(n):
            for k in range(n):
                acc = 0.0
                for p in range(m):
                    acc += L1[i, p] * R1[k, p]
                for e in range(ncols):
                    j = cols[e]
                    acc += L2[i, j] * R2[k, j]
                out[i, k] = acc

    @_jit
    def _compose_noise(A2, B2, l2, Q1, S1, d1, Q2, S2, d2, Q, S, d, X, Y):
        """Qd of step 1 then step 2: Phi_2 Qd_1 Phi_2^T + Qd_2 in block form (Q: CC, S: CD,
        d: DD diagonal; :func:`~navsofe.estimation.compose.compose_blocks`), with
        X = A2 Q1 + B2 S1^T, Y = A2 S1 + B2 diag(d1) (work arrays (nc, nc), (nc, nd)):
        Q = X A2^T + Y B2^T + Q2 (symmetrised), S = Y diag(l2) + S2, d = l2^2 d1 + d2; the
        diagonal states without noise in step 1 (a zero column of Y) skipped."""
        nc, nd = S.shape
        noisy = np.empty(nd, dtype=np.int64)
        nn = 0
        for j in range(nd):
            live = d1[j] != 0.0
            if not live:
                for i in range(nc):
                    if S1[i, j] != 0.0:
                        live = True
                        break
            if live:
                noisy[nn] = j
                nn += 1
        _two_products(A2, Q1, B2, S1, noisy, nn, X)  # X = A2 Q1 + B2 S1^T (Q1 symmetric)
        for i in range(nc):
            for j in range(nd):
                Y[i, j] = 0.0
            for p in range(nc):
                w = A2[i, p]
                if w != 0.0:
                    for e in range(nn):
                        j = noisy[e]
                        Y[i, j] += w * S1[p, j]
            for e in range(nn):
                j = noisy[e]
                Y[i, j] += B2[i, j] * d1[j]
        _two_products(X, A2, Y, B2, noisy, nn, Q)  # X A2^T + Y B2^T
        for i in range(nc):
            for k in range(i, nc):
                v = 0.5 * (Q[i, k] + Q[k, i]) + 0.5 * (Q2[i, k] + Q2[k, i])
                Q[i, k] = v
                Q[k, i] = v
            for j in range(nd):
                S[i, j] = Y[i, j] * l2[j] + S2[i, j]
        for j in range(nd):
            d[j] = l2[j] * l2[j] * d1[j] + d2[j]

    @_jit
    def _drivers(B):
        """(phi_drv, drv) of a dense Phi_cd (nc, nd): its nonzero columns."""
        nc, nd = B.shape
        cols = np.empty(nd, dtype=np.int64)
        m = 0
        for j in range(nd):
            for i in range(nc):
                if B[i, j] != 0.0:
                    cols[m] = j
                    m += 1
                    break
        drv = cols[:m].copy()
        out = np.empty((nc, m))
        for a in range(m):
            for i in range(nc):
                out[i, a] = B[i, drv[a]]
        return out, drv

    @_jit
    def joint_update(Ptt, Pte, Pee, Wx, We, h, k, ht, rt, ptr, col, val, g, u, w, pg, ph, vw):
        """The rank-one joint update (module docstring) of the noise part and of the
        initial-condition factor, W_e+ = W_e - k v, v = h W_e + g W_x; returns the true residual
        variance alpha + v v^T. g, u, w (nf or nt), pg, ph (nt), vw (rank) are work arrays."""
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
        r0 = Wx.shape[1]
        vw[:] = 0.0
        for i in range(nf):
            hi = h[i]
            if hi != 0.0:
                for b in range(r0):
                    vw[b] += hi * We[i, b]
        for j in range(nt):
            gj = g[j]
            if gj != 0.0:
                for b in range(r0):
                    vw[b] += gj * Wx[j, b]
        vv = 0.0
        for b in range(r0):
            vv += vw[b] * vw[b]
        for a in range(nf):
            ka = k[a]
            if ka != 0.0:
                for b in range(r0):
                    We[a, b] -= ka * vw[b]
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
        half = 0.5 * alpha  # Pee - k c^T - c k^T + alpha k k^T = Pee + k z^T + z k^T, z = alpha k / 2 - c
        for a in range(nf):
            u[a] = half * k[a] - (u[a] + w[a])  # u <- z (u and w are not needed again)
        for a in range(nf):  # (a, b) and (b, a) are the same two products, summed: Pee stays symmetric
            ka = k[a]
            za = u[a]
            if ka != 0.0 or za != 0.0:  # a row the update does not reach is left as it is
                for b in range(nf):
                    Pee[a, b] += ka * u[b] + za * k[b]
        return alpha + vv

    @_jit
    def run_events_joint(Ptt, Pte, Pee, Wx, We, L, d, nc, tr_ptr, t_ids, f_ids, m0_ids, m1_ids,
                         tphi_cc, tphi_drv, tdrv, tlam, qcc, qcd, qdd,
                         fphi_cc, fphi_drv, fdrv, flam, ilam, S, G, gq, nS,
                         mptr, mcol, mval, mcptr, mcrow, mcval, sc_ptr, H, R, HT, RT, sc_map,
                         out_idx, drows, sig_f, sig_t, dsig_f, dsig_t, res_sig, res_true, sc_offset, compose):
        """Events e = 0..E-1: steps tr_ptr[e]:tr_ptr[e+1] (truth table t_ids, filter table
        f_ids, maps m0_ids / m1_ids at the step's ends), then scalar updates sc_ptr[e]:
        sc_ptr[e+1] (filter rows H, R in kernel order, truth rows HT, RT, the map sc_map at
        the update), then an output record when out_idx[e] >= 0. The filter's covariance is
        carried as U-D factors (L = U^T, d), propagated as in
        :func:`~navsofe.estimation._matched_kernels.run_events_ud`. Returns the count of
        non-positive innovation variances."""
        nt = Ptt.shape[0]
        nf = Pee.shape[0]
        work = np.empty(3 * nt + nf * nt)
        iwork = np.empty(3 * nt + nf + 1 + nf * nt, dtype=np.int64)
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
        vw = np.empty(max(Wx.shape[1], 1))
        acc = np.empty(nf)
        bad = 0
        nct = tphi_cc.shape[1]
        ndt = tlam.shape[1]
        ncf = fphi_cc.shape[1]
        ndf = flam.shape[1]
        # the composed transitions of an event's steps (two sets: the running one and the next)
        cA = np.empty((2, nct, nct))
        cB = np.empty((2, nct, ndt))
        cl = np.empty((2, ndt))
        cQ = np.empty((2, nct, nct))
        cS = np.empty((2, nct, ndt))
        cd = np.empty((2, ndt))
        fA = np.empty((2, ncf, ncf))
        fB = np.empty((2, ncf, ndf))
        fl = np.empty((2, ndf))
        Bt = np.empty((nct, ndt))
        Bf = np.empty((ncf, ndf))
        Xw = np.empty((nct, nct))
        Yw = np.empty((nct, ndt))
        for e in range(tr_ptr.shape[0] - 1):
            s_lo = tr_ptr[e]
            s_hi = tr_ptr[e + 1]
            if compose and s_hi - s_lo > 1:
                # one joint step over the event's steps (no update, output or jump of M between
                # them: e(t_end) = M_end x - x_hat is D x + Phi_f e + M_end w with D = M_end Phi_t
                # - Phi_f M_start of the composed Phi_t, Phi_f, Qt); the filter's U-D factors step by step
                cur = 0
                for s in range(s_lo, s_hi):
                    tt = t_ids[s]
                    ft = f_ids[s]
                    if s == s_lo:
                        for i in range(nct):
                            for j in range(nct):
                                cA[0, i, j] = tphi_cc[tt, i, j]
                                cQ[0, i, j] = qcc[tt, i, j]
                            for j in range(ndt):
                                cS[0, i, j] = qcd[tt, i, j]
                        _dense_cd(tphi_drv[tt], tdrv[tt], cB[0])
                        for j in range(ndt):
                            cl[0, j] = tlam[tt, j]
                            cd[0, j] = qdd[tt, j]
                        for i in range(ncf):
                            for j in range(ncf):
                                fA[0, i, j] = fphi_cc[ft, i, j]
                        _dense_cd(fphi_drv[ft], fdrv[ft], fB[0])
                        for j in range(ndf):
                            fl[0, j] = flam[ft, j]
                    else:
                        nxt = 1 - cur
                        _dense_cd(tphi_drv[tt], tdrv[tt], Bt)
                        _compose_noise(tphi_cc[tt], Bt, tlam[tt], cQ[cur], cS[cur], cd[cur], qcc[tt], qcd[tt], qdd[tt],
                                       cQ[nxt], cS[nxt], cd[nxt], Xw, Yw)
                        _compose_phi(cA[cur], cB[cur], cl[cur], tphi_cc[tt], Bt, tlam[tt], cA[nxt], cB[nxt], cl[nxt])
                        _dense_cd(fphi_drv[ft], fdrv[ft], Bf)
                        _compose_phi(fA[cur], fB[cur], fl[cur], fphi_cc[ft], Bf, flam[ft], fA[nxt], fB[nxt], fl[nxt])
                        cur = nxt
                    _ud_time_update(L, d, nc, fphi_cc[ft], fphi_drv[ft], fdrv[ft], flam[ft], ilam[ft], S[ft], G[ft],
                                    gq[ft], nS[ft], a)
                t_drv_v, t_drv = _drivers(cB[cur])
                f_drv_v, f_drv = _drivers(fB[cur])
                k0 = m0_ids[s_lo]
                k1 = m1_ids[s_hi - 1]
                joint_step(Ptt, Pte, Pee, Wx, We, cA[cur], t_drv_v, t_drv, cl[cur], cQ[cur], cS[cur], cd[cur],
                           fA[cur], f_drv_v, f_drv, fl[cur], mptr[k0], mcol[k0], mval[k0],
                           mptr[k1], mcol[k1], mval[k1], mcptr[k1], mcrow[k1], mcval[k1], work, iwork)
            else:
                for s in range(s_lo, s_hi):
                    tt = t_ids[s]
                    ft = f_ids[s]
                    k0 = m0_ids[s]
                    k1 = m1_ids[s]
                    joint_step(Ptt, Pte, Pee, Wx, We, tphi_cc[tt], tphi_drv[tt], tdrv[tt], tlam[tt], qcc[tt], qcd[tt],
                               qdd[tt], fphi_cc[ft], fphi_drv[ft], fdrv[ft], flam[ft], mptr[k0], mcol[k0], mval[k0],
                               mptr[k1], mcol[k1], mval[k1], mcptr[k1], mcrow[k1], mcval[k1], work, iwork)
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
                alpha = joint_update(Ptt, Pte, Pee, Wx, We, H[s], kg, HT[s], RT[s], mptr[km], mcol[km], mval[km],
                                     g, u, w, pg, ph, vw)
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
                r0 = Wx.shape[1]
                for i in range(nf):
                    sig_f[k, i] = np.sqrt(max(acc[i], 0.0))
                    x = Pee[i, i]
                    for bb in range(r0):
                        x += We[i, bb] * We[i, bb]
                    sig_t[k, i] = np.sqrt(max(x, 0.0))
                for j in range(drows.shape[1]):
                    row = drows[k, j]
                    dsig_f[k, j] = np.sqrt(max(_ud_quadform(L, d, row), 0.0))
                    q = 0.0
                    for i in range(nf):
                        ri = row[i]
                        if ri != 0.0:
                            for m in range(nf):
                                q += ri * Pee[i, m] * row[m]
                    vw[:] = 0.0
                    for i in range(nf):
                        ri = row[i]
                        if ri != 0.0:
                            for bb in range(r0):
                                vw[bb] += ri * We[i, bb]
                    for bb in range(r0):
                        q += vw[bb] * vw[bb]
                    dsig_t[k, j] = np.sqrt(max(q, 0.0))
        return bad
