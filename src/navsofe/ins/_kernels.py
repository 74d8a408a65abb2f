"""Compiled per-epoch work of the recorded-data filter (numba): IMU increments, compensation,
strapdown, error dynamics, exact discretisation and covariance propagation in one call.

:func:`propagate_epoch` does what :meth:`navsofe.ins.integration.IntegrationEngine._propagate_numpy`
does with NumPy, on the same equations:

* increments over the steps ending at the epoch from the piecewise-quadratic integrals of
  :class:`navsofe.ins.imu_data.ImuData` (the same formula, so the same numbers);
* compensation (:func:`navsofe.ins.navstate.compensate`) and the strapdown of
  :mod:`navsofe.trajectory._strapdown_kernels` (free vertical);
* per covariance sub-step, F and Qc of :func:`navsofe.ins.errorstate.error_dynamics` and their
  exact discretisation, Phi = expm(F h) and Qd = int_0^h expm(F s) Qc expm(F s)^T ds, by
  :func:`discretise` below; then x <- Phi x, P <- Phi P Phi^T + Qd (symmetrised) and the
  product of the Phi over the epoch for the smoother.

:func:`discretise` (Van Loan's integral by its Taylor series, scaling and squaring): with
tau = h / 2^s such that ||F tau||_1 <= 1,

    Phi(tau) = sum_k (F tau)^k / k!,   Qd(tau) = sum_k tau^(k+1) / (k+1)! L_k,
    L_0 = (Qc + Qc^T)/2, L_k = F L_(k-1) + L_(k-1) F^T

(the series of dQd/dt = F Qd + Qd F^T + Qc), each summed until its terms fall below 1e-18 of
the sum, then s doublings Qd <- Phi Qd Phi^T + Qd, Phi <- Phi Phi. It equals the dense Van
Loan exponential (:func:`navsofe.estimation.discretize.van_loan`) to rounding
(tests/ins/test_kernels.py), and zeros that F's structure implies stay exact zeros.
"""

from __future__ import annotations

import math

import numpy as np

from navsofe import earth
from navsofe._numba import jit
from navsofe.trajectory._strapdown_kernels import geo, mechanise

__all__ = ["propagate_epoch", "discretise", "error_dynamics_into", "integrals"]

_OMEGA = earth.OMEGA


@jit
def integrals(t, y, cum, times, hint, out):  # pragma: no cover - compiled
    """Theta(times) of :meth:`ImuData._integral` (piecewise quadratic), times ascending; returns
    the sample index of the last time (the next call's ``hint``)."""
    n = t.shape[0]
    i = min(max(hint, 0), n - 1)
    for q in range(times.shape[0]):
        x = times[q]
        while i + 1 < n and t[i + 1] <= x:
            i += 1
        while i > 0 and t[i] > x:
            i -= 1
        j = min(i, n - 2)
        h = t[j + 1] - t[j]
        s = x - t[j]
        for a in range(3):
            out[q, a] = cum[j, a] + y[j, a] * s + (y[j + 1, a] - y[j, a]) * s * s / (2.0 * h)
    return i


@jit
def _gravity(lat, h):  # pragma: no cover - compiled
    return geo(lat, h, 0.0)[6]


@jit
def error_dynamics_into(F, Qc, lat, h, ve, vn, vu, fn, c_bn, wb, fb, sf, clk, lam_g, q_g, lam_a, q_a, ng2, na2,
                        psd0, psd1):  # pragma: no cover - compiled
    """F and Qc of :func:`navsofe.ins.errorstate.error_dynamics` into zeroed (n, n) arrays.

    ``sf``: scale-factor states at 15..20; ``clk``: index of the clock bias (-1: none)."""
    s_l = math.sin(lat)
    c_l = math.cos(lat)
    den = 1.0 - earth.E2 * s_l * s_l
    rm = earth.A * (1.0 - earth.E2) / den ** 1.5 + h
    rt = earth.A / math.sqrt(den) + h
    tl = s_l / c_l
    om = _OMEGA
    wie1, wie2 = om * c_l, om * s_l
    wen0, wen1, wen2 = -vn / rm, ve / rt, ve * tl / rt
    # d omega_ie / dr, d omega_en / dr, d omega_en / dv (3x3, mostly zero)
    dwie = np.zeros((3, 3))
    dwie[1, 1] = -om * s_l / rm
    dwie[2, 1] = om * c_l / rm
    dwen = np.zeros((3, 3))
    dwen[0, 2] = vn / rm ** 2
    dwen[1, 2] = -ve / rt ** 2
    dwen[2, 1] = ve / (rt * c_l * c_l) / rm
    dwen[2, 2] = -ve * tl / rt ** 2
    dwv = np.zeros((3, 3))
    dwv[0, 1] = -1.0 / rm
    dwv[1, 0] = 1.0 / rt
    dwv[2, 0] = tl / rt
    # position rows
    F[0, 3] = 1.0
    F[1, 4] = 1.0
    F[2, 5] = 1.0
    F[1, 1] = vu / rm
    F[1, 2] = -vn / rm
    F[0, 1] = ve * tl / rm
    F[0, 2] = -ve / rt
    F[0, 0] = vu / rt - vn * tl / rm
    # skew(v) rows
    sv = np.zeros((3, 3))
    sv[0, 1], sv[0, 2], sv[1, 0], sv[1, 2], sv[2, 0], sv[2, 1] = -vu, vn, vu, -ve, -vn, ve
    # velocity rows: -[f x] psi, -[(2 w_ie + w_en) x] + [v x] d w_en/dv, [v x](2 dwie + dwen)
    F[3, 7], F[3, 8], F[4, 6], F[4, 8], F[5, 6], F[5, 7] = fn[2], -fn[1], -fn[2], fn[0], fn[1], -fn[0]
    w0, w1, w2 = wen0, 2.0 * wie1 + wen1, 2.0 * wie2 + wen2
    sk = np.zeros((3, 3))
    sk[0, 1], sk[0, 2], sk[1, 0], sk[1, 2], sk[2, 0], sk[2, 1] = -w2, w1, w2, -w0, -w1, w0
    for i in range(3):
        for j in range(3):
            a = 0.0
            b = 0.0
            for k in range(3):
                a += sv[i, k] * dwv[k, j]
                b += sv[i, k] * (2.0 * dwie[k, j] + dwen[k, j])
            F[3 + i, 3 + j] = -sk[i, j] + a
            F[3 + i, j] = b
    gl = (_gravity(lat + 1e-6, h) - _gravity(lat - 1e-6, h)) / (2 * 1e-6)
    gh = (_gravity(lat, h + 1.0) - _gravity(lat, h - 1.0)) / (2 * 1.0)
    F[5, 1] += -gl / rm
    F[5, 2] += -gh
    # attitude rows: -[w_in x], -(dwie + dwen), -dwen/dv
    w0, w1, w2 = wen0, wie1 + wen1, wie2 + wen2
    F[6, 7], F[6, 8], F[7, 6], F[7, 8], F[8, 6], F[8, 7] = w2, -w1, -w2, w0, w1, -w0
    for i in range(3):
        for j in range(3):
            F[6 + i, j] = -(dwie[i, j] + dwen[i, j])
            F[6 + i, 3 + j] = -dwv[i, j]
            F[3 + i, 12 + j] = c_bn[i, j]
            F[6 + i, 9 + j] = c_bn[i, j]
            if sf:
                F[6 + i, 15 + j] = c_bn[i, j] * wb[j]
                F[3 + i, 18 + j] = c_bn[i, j] * fb[j]
    for i in range(3):
        F[9 + i, 9 + i] = lam_g
        F[12 + i, 12 + i] = lam_a
        Qc[9 + i, 9 + i] = q_g
        Qc[12 + i, 12 + i] = q_a
    for i in range(3):
        for j in range(3):
            qa = 0.0
            qg = 0.0
            for k in range(3):
                qa += c_bn[i, k] * na2[k] * c_bn[j, k]
                qg += c_bn[i, k] * ng2[k] * c_bn[j, k]
            Qc[3 + i, 3 + j] = qa
            Qc[6 + i, 6 + j] = qg
    if clk >= 0:
        F[clk, clk + 1] = 1.0
        Qc[clk, clk] = psd0
        Qc[clk + 1, clk + 1] = psd1


@jit
def _left(F, X, out):  # pragma: no cover - compiled
    """out = F X, skipping the zeros of F."""
    n = F.shape[0]
    out[:, :] = 0.0
    for i in range(n):
        for k in range(n):
            f = F[i, k]
            if f != 0.0:
                for j in range(n):
                    out[i, j] += f * X[k, j]


@jit
def _matmul(A, B, out):  # pragma: no cover - compiled
    n = A.shape[0]
    out[:, :] = 0.0
    for i in range(n):
        for k in range(n):
            a = A[i, k]
            if a != 0.0:
                for j in range(n):
                    out[i, j] += a * B[k, j]


@jit
def _sandwich(A, P, out, work):  # pragma: no cover - compiled
    """out = A P A^T (symmetrised)."""
    n = A.shape[0]
    _matmul(A, P, work)
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(n):
                s += work[i, k] * A[j, k]
            out[i, j] = s
    for i in range(n):
        for j in range(i + 1, n):
            out[j, i] = out[i, j]


@jit
def discretise(F, Qc, h, Phi, Qd):  # pragma: no cover - compiled
    """Phi = expm(F h) and Qd of Van Loan (module docstring) into Phi, Qd (n, n)."""
    n = F.shape[0]
    norm = 0.0
    for j in range(n):
        c = 0.0
        for i in range(n):
            c += abs(F[i, j])
        norm = max(norm, c)
    s = 0
    while norm * h / 2.0 ** s > 1.0 and s < 60:
        s += 1
    tau = h / 2.0 ** s
    T = np.empty((n, n))
    L = np.empty((n, n))
    M = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            T[i, j] = 1.0 if i == j else 0.0
            Phi[i, j] = T[i, j]
            L[i, j] = 0.5 * (Qc[i, j] + Qc[j, i])
            Qd[i, j] = tau * L[i, j]
    # Phi series
    for k in range(1, 40):
        _left(F, T, M)
        big = 0.0
        tot = 0.0
        c = tau / k
        for i in range(n):
            for j in range(n):
                v = M[i, j] * c
                T[i, j] = v
                Phi[i, j] += v
                big = max(big, abs(v))
                tot = max(tot, abs(Phi[i, j]))
        if big <= 1e-18 * tot:
            break
    # Qd series: coefficient tau^(k+1)/(k+1)!
    coef = tau
    for k in range(1, 40):
        _left(F, L, M)
        coef *= tau / (k + 1)
        big = 0.0
        tot = 0.0
        for i in range(n):
            for j in range(i, n):
                v = M[i, j] + M[j, i]
                L[i, j] = v
                L[j, i] = v
        for i in range(n):
            for j in range(n):
                d = coef * L[i, j]
                Qd[i, j] += d
                big = max(big, abs(d))
                tot = max(tot, abs(Qd[i, j]))
        if big <= 1e-18 * tot or tot == 0.0:
            break
    for _ in range(s):
        _sandwich(Phi, Qd, M, T)
        for i in range(n):
            for j in range(n):
                Qd[i, j] += M[i, j]
        _matmul(Phi, Phi, T)
        Phi[:, :] = T


@jit
def propagate_epoch(imu_t, gyro, accel, cum_g, cum_a, t0, dt, m, t1, hint, nav, vel_t, quat, bg, ba, sg, sa,
                    sf, clk, lam_g, q_g, lam_a, q_a, ng2, na2, psd0, psd1, group, x, P, phi_acc,
                    out_nav, out_vel, out_quat, out_wb, out_fb, vel_hist, times):  # pragma: no cover
    """One epoch of :meth:`IntegrationEngine._propagate_numpy` (module docstring).

    ``nav`` = (lat, lon, alt, wander) and ``vel_t``, ``quat``, ``bg`` .. ``sa`` the state at
    ``t0``; the epoch is ``m`` steps of ``dt`` ending at ``t1``; ``group`` steps per covariance
    sub-step. x (n,), P (n, n) and phi_acc (n, n, the product of this epoch's Phi, which starts
    as the identity) are updated in place; the state at the end goes to ``out_nav``,
    ``out_vel``, ``out_quat``, the compensated rate and specific force of the last step to
    ``out_wb``, ``out_fb``, the ENU velocity at the m+1 step boundaries to ``vel_hist`` and
    their times to ``times``. Returns the IMU index hint for the next epoch, or -1 when the
    strapdown did not converge.
    """
    n = P.shape[0]
    for j in range(m + 1):
        times[j] = t0 + dt * j
    times[m] = t1
    th = np.empty((m + 1, 3))
    vv = np.empty((m + 1, 3))
    integrals(imu_t, gyro, cum_g, times, hint, th)
    hint = integrals(imu_t, accel, cum_a, times, hint, vv)
    dth = np.empty((m, 3))
    dvc = np.empty((m, 3))
    for j in range(m):
        for a in range(3):
            dth[j, a] = (th[j + 1, a] - th[j, a] - bg[a] * dt) / (1.0 + sg[a])
            dvc[j, a] = (vv[j + 1, a] - vv[j, a] - ba[a] * dt) / (1.0 + sa[a])
    lat = np.empty(m + 1)
    lon = np.empty(m + 1)
    alt = np.empty(m + 1)
    alpha = np.empty(m + 1)
    vel = np.empty((m + 1, 3))
    qq = np.empty((m + 1, 4))
    iters = np.empty(m, dtype=np.int64)
    empty = np.zeros(1)
    failed = mechanise(dth, dvc, dt, dth[0], dvc[0], nav[0], nav[1], nav[2], nav[3], vel_t, quat, 0, empty, empty,
                       1e-10, 1e-8, 40, lat, lon, alt, alpha, vel, qq, iters)
    if failed:
        return -1
    # covariance sub-steps
    F = np.zeros((n, n))
    Qc = np.zeros((n, n))
    Phi = np.empty((n, n))
    Qd = np.empty((n, n))
    W = np.empty((n, n))
    W2 = np.empty((n, n))
    xt = np.empty(n)
    cbn = np.empty((3, 3))
    c0 = np.empty((3, 3))
    fn = np.empty(3)
    fb = np.empty(3)
    wb = np.empty(3)
    for j0 in range(0, m, group):
        j1 = min(m, j0 + group)
        span = (j1 - j0) * dt
        fn[:] = 0.0
        fb[:] = 0.0
        wb[:] = 0.0
        for j in range(j0, j1):
            ca, sa_ = math.cos(alpha[j]), math.sin(alpha[j])
            w, qx, qy, qz = qq[j, 0], qq[j, 1], qq[j, 2], qq[j, 3]
            # C_b^t, then C_b^n = C_t^n C_b^t (C_t^n = [[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
            b00 = w * w + qx * qx - qy * qy - qz * qz
            b01 = 2.0 * (qx * qy - w * qz)
            b02 = 2.0 * (qx * qz + w * qy)
            b10 = 2.0 * (qx * qy + w * qz)
            b11 = w * w - qx * qx + qy * qy - qz * qz
            b12 = 2.0 * (qy * qz - w * qx)
            b20 = 2.0 * (qx * qz - w * qy)
            b21 = 2.0 * (qy * qz + w * qx)
            b22 = w * w - qx * qx - qy * qy + qz * qz
            cbn[0, 0] = ca * b00 - sa_ * b10
            cbn[0, 1] = ca * b01 - sa_ * b11
            cbn[0, 2] = ca * b02 - sa_ * b12
            cbn[1, 0] = sa_ * b00 + ca * b10
            cbn[1, 1] = sa_ * b01 + ca * b11
            cbn[1, 2] = sa_ * b02 + ca * b12
            cbn[2, 0] = b20
            cbn[2, 1] = b21
            cbn[2, 2] = b22
            if j == j0:
                c0[:, :] = cbn
            for a in range(3):
                fn[a] += cbn[a, 0] * dvc[j, 0] + cbn[a, 1] * dvc[j, 1] + cbn[a, 2] * dvc[j, 2]
                fb[a] += dvc[j, a]
                wb[a] += dth[j, a]
        for a in range(3):
            fn[a] /= span
            fb[a] /= span
            wb[a] /= span
        ca, sa_ = math.cos(alpha[j0]), math.sin(alpha[j0])
        ve = ca * vel[j0, 0] - sa_ * vel[j0, 1]
        vn = sa_ * vel[j0, 0] + ca * vel[j0, 1]
        F[:, :] = 0.0
        Qc[:, :] = 0.0
        error_dynamics_into(F, Qc, lat[j0], alt[j0], ve, vn, vel[j0, 2], fn, c0, wb, fb, sf, clk, lam_g, q_g,
                            lam_a, q_a, ng2, na2, psd0, psd1)
        discretise(F, Qc, span, Phi, Qd)
        for i in range(n):
            s = 0.0
            for k in range(n):
                s += Phi[i, k] * x[k]
            xt[i] = s
        x[:] = xt
        _sandwich(Phi, P, W, W2)
        for i in range(n):
            for k in range(n):
                P[i, k] = W[i, k] + Qd[i, k]
        _matmul(Phi, phi_acc, W)
        phi_acc[:, :] = W
    for a in range(3):
        out_wb[a] = dth[m - 1, a] / dt
        out_fb[a] = dvc[m - 1, a] / dt
    out_nav[0], out_nav[1], out_nav[2], out_nav[3] = lat[m], lon[m], alt[m], alpha[m]
    for a in range(3):
        out_vel[a] = vel[m, a]
    for a in range(4):
        out_quat[a] = qq[m, a]
    for j in range(m + 1):
        ca, sa_ = math.cos(alpha[j]), math.sin(alpha[j])
        vel_hist[j, 0] = ca * vel[j, 0] - sa_ * vel[j, 1]
        vel_hist[j, 1] = sa_ * vel[j, 0] + ca * vel[j, 1]
        vel_hist[j, 2] = vel[j, 2]
    return hint
