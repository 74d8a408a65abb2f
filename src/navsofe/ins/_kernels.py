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
from navsofe.estimation._kernels import HAVE_NUMBA as _ENGINE_COMPILED
from navsofe.trajectory._strapdown_kernels import geo, mechanise, qmul4, quat_rotvec

if _ENGINE_COMPILED:
    from navsofe.estimation._kernels import ud_sequence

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


# -- the whole forward filter for the standard aiding sources ------------------------------------

#: kind codes of the compiled loop's updates (the names of IntegrationEngine.update's ``kind``)
KINDS = ("gnss_pos", "gnss_vel", "zupt", "zaru", "nhc")
#: component labels by kind (an update's components are indices into these)
COMPONENTS = ("ENU", "ENU", "ENU", "xyz", "xyz")


@jit
def _dcm_bn(q, wander, c):  # pragma: no cover - compiled
    """C_b^n = C_t^n C_b^t (navstate.NavState.c_bn) into c (3, 3)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    b00 = w * w + x * x - y * y - z * z
    b01 = 2 * (x * y - w * z)
    b02 = 2 * (x * z + w * y)
    b10 = 2 * (x * y + w * z)
    b11 = w * w - x * x + y * y - z * z
    b12 = 2 * (y * z - w * x)
    ca, sa = math.cos(wander), math.sin(wander)
    c[0, 0] = ca * b00 - sa * b10
    c[0, 1] = ca * b01 - sa * b11
    c[0, 2] = ca * b02 - sa * b12
    c[1, 0] = sa * b00 + ca * b10
    c[1, 1] = sa * b01 + ca * b11
    c[1, 2] = sa * b02 + ca * b12
    c[2, 0] = 2 * (x * z - w * y)
    c[2, 1] = 2 * (y * z + w * x)
    c[2, 2] = w * w - x * x - y * y + z * z


@jit
def _radii(lat):  # pragma: no cover - compiled
    s = math.sin(lat)
    den = 1.0 - earth.E2 * s * s
    return earth.A * (1.0 - earth.E2) / den ** 1.5, earth.A / math.sqrt(den)


@jit
def _update(P, x, H, y, R, gate, t, kind, comp0, inn_t, inn_kind, inn_comp, inn_val, inn_sig, inn_ok,
            ninn):  # pragma: no cover - compiled
    """IntegrationEngine.update: y - H x_hat, the U-D scalar updates, the innovation records
    (components comp0, comp0 + 1, ...); returns the new record count."""
    m = y.shape[0]
    n = x.shape[0]
    yy = y.copy()
    for i in range(m):
        for j in range(n):
            yy[i] -= H[i, j] * x[j]
    out_r = np.empty(m)
    out_s = np.empty(m)
    ok = np.empty(m, dtype=np.bool_)
    gated = not math.isnan(gate)
    ud_sequence(P, x, H, yy, R, gated, gate if gated else 0.0, out_r, out_s, ok)
    for j in range(m):
        inn_t[ninn + j] = t
        inn_kind[ninn + j] = kind
        inn_comp[ninn + j] = comp0 + j
        inn_val[ninn + j] = out_r[j]
        inn_sig[ninn + j] = out_s[j]
        inn_ok[ninn + j] = ok[j]
    return ninn + m


@jit
def run_epochs(imu_t, gyro, accel, cum_g, cum_a, times, imu_dt, cov_dt, hint, state, P, phi_rec,
               sf, clk, lam_g, q_g, lam_a, q_a, ng2, na2, psd0, psd1,
               order, fix_index, fix_llh, fix_vel, fix_cov_pos, fix_cov_vel, lever, gnss_flags, gnss_gate,
               vel_latency, static, zupt_window, zupt_sigma_v, zupt_sigma_w, zupt_gate, nhc_sigma, nhc_lever_x,
               nhc_min_speed, nhc_gate, nhc_static, nav_minus, nav_plus, P_filt, X_filt, P_pred, phi_out, omega_out,
               f_out, aided, inn_t, inn_kind, inn_comp, inn_val, inn_sig, inn_ok, ninn):  # pragma: no cover
    """IntegrationEngine.step at every time of ``times`` with the aiding sources of ``order``
    (codes 0 GnssFixes, 1 Zupt, 2 Nhc, in the order they apply), as the Python loop does.

    ``state`` (26: t, lat, lon, alt, wander, vel_t, quat, bg, ba, sg, sa, clk) is the
    navigation state, updated in place; P likewise. Per epoch k the states before and after the
    updates go to nav_minus[k], nav_plus[k] (the layout of ``state``), P and x after the updates
    (before the feedback) to P_filt[k], X_filt[k], P after the propagation to P_pred[k], the
    epoch's Phi to phi_out[k] (when ``phi_rec``), the compensated rate and specific force to
    omega_out[k], f_out[k], the kinds applied to aided[k] (-1 padded) and the innovations to the
    inn_* records from ``ninn``. GNSS: ``fix_index[k]`` the fix of epoch k (-1: none or
    withheld), ``gnss_flags`` = (all three position components, use velocity). ZUPT/ZARU:
    ``static[k]``, ZARU when zupt_sigma_w >= 0; NHC skips static epochs when ``nhc_static``.
    NaN gates mean none. Returns (the record count, the IMU index hint) or (-1 - k, ...) when the
    strapdown did not converge at epoch k.
    """
    n = P.shape[0]
    # kind and component codes of _update as int64 values: literal arguments would compile one
    # _update per distinct value
    kc = np.arange(5)
    x = np.zeros(n)
    c = np.empty((3, 3))
    wb = np.empty(3)
    fb = np.empty(3)
    out_nav = np.empty(4)
    out_vel = np.empty(3)
    out_quat = np.empty(4)
    vt = state[5:8].copy()
    q = state[8:12].copy()
    bg = state[12:15].copy()
    ba = state[15:18].copy()
    sg = state[18:21].copy()
    sa = state[21:24].copy()
    has_clk = clk >= 0
    for k in range(times.shape[0]):
        t = times[k]
        t_nav = state[0]
        span = t - t_nav
        m = max(1, int(math.ceil(span / imu_dt - 1e-6)))
        dt = span / m
        g = max(1, int(round(cov_dt / dt)))
        phi = np.eye(n)
        vel_hist = np.empty((m + 1, 3))
        tt = np.empty(m + 1)
        hint = propagate_epoch(imu_t, gyro, accel, cum_g, cum_a, t_nav, dt, m, t, hint, state[1:5], vt, q, bg, ba,
                               sg, sa, sf, clk, lam_g, q_g, lam_a, q_a, ng2, na2, psd0, psd1, g, x, P, phi,
                               out_nav, out_vel, out_quat, wb, fb, vel_hist, tt)
        if hint < 0:
            return -1 - k, 0
        state[0] = t_nav + dt * m
        state[1:5] = out_nav
        vt[:] = out_vel
        q[:] = out_quat
        if has_clk:  # nominal receiver clock: b(t + T) = b(t) + d T
            state[24] = state[24] + state[25] * span
        state[5:8] = vt
        state[8:12] = q
        for i in range(n):
            for j in range(n):
                P_pred[k, i, j] = P[i, j]
        if phi_rec:
            phi_out[k] = phi
        omega_out[k] = wb
        f_out[k] = fb
        nav_minus[k] = state
        lat, lon, alt, wander = state[1], state[2], state[3], state[4]
        t_now = state[0]
        _dcm_bn(q, wander, c)
        ca, sa_ = math.cos(wander), math.sin(wander)
        vn = np.array([ca * vt[0] - sa_ * vt[1], sa_ * vt[0] + ca * vt[1], vt[2]])
        na = 0
        for src in order:
            if src == 0:  # GnssFixes.apply
                i = fix_index[k]
                if i < 0:
                    continue
                arm = c @ lever
                rm, rt = _radii(lat)
                lat_a = lat + arm[1] / (rm + alt)
                lon_a = lon + arm[0] / ((rt + alt) * math.cos(lat))
                alt_a = alt + arm[2]
                rm0, rt0 = _radii(lat_a)
                dlon = fix_llh[i, 1] - lon_a
                dlon = dlon - 2.0 * math.pi * np.round(dlon / (2.0 * math.pi))
                y = np.array([dlon * (rt0 + alt_a) * math.cos(lat_a), (fix_llh[i, 0] - lat_a) * (rm0 + alt_a),
                              fix_llh[i, 2] - alt_a])
                H = np.zeros((3, n))
                for a in range(3):
                    H[a, a] = -1.0
                H[0, 7], H[0, 8], H[1, 6], H[1, 8], H[2, 6], H[2, 7] = -arm[2], arm[1], arm[2], -arm[0], -arm[1], arm[0]
                if gnss_flags[0]:
                    ninn = _update(P, x, H, y, fix_cov_pos[i], gnss_gate, t_now, kc[0], kc[0], inn_t, inn_kind, inn_comp,
                                   inn_val, inn_sig, inn_ok, ninn)
                else:
                    ninn = _update(P, x, np.ascontiguousarray(H[2:]), np.ascontiguousarray(y[2:]),
                                   np.ascontiguousarray(fix_cov_pos[i, 2:, 2:]), gnss_gate, t_now, kc[0], kc[2], inn_t,
                                   inn_kind, inn_comp, inn_val, inn_sig, inn_ok, ninn)
                aided[k, na] = 0
                na += 1
                if gnss_flags[1]:
                    # antenna velocity v + C_b^n ((omega_ib - C_n^b w_in) x l), w_in = w_ie + w_en
                    rm, rt = rm + alt, rt + alt
                    w_in = np.array([-vn[1] / rm, earth.OMEGA * math.cos(lat) + vn[0] / rt,
                                     earth.OMEGA * math.sin(lat) + vn[0] * math.tan(lat) / rt])
                    w_nb = wb - c.T @ w_in
                    cr = np.array([w_nb[1] * lever[2] - w_nb[2] * lever[1], w_nb[2] * lever[0] - w_nb[0] * lever[2],
                                   w_nb[0] * lever[1] - w_nb[1] * lever[0]])
                    va = vn + c @ cr
                    if vel_latency != 0.0:  # IntegrationEngine.velocity_at(t - tau)
                        tq = t - vel_latency
                        if tq <= tt[0]:
                            v_at = vel_hist[0].copy()
                        elif tq >= tt[m]:
                            v_at = vel_hist[m].copy()
                        else:
                            j = np.searchsorted(tt, tq, side="right") - 1
                            w = (tq - tt[j]) / (tt[j + 1] - tt[j])
                            v_at = vel_hist[j] + w * (vel_hist[j + 1] - vel_hist[j])
                        va = va - (vn - v_at)
                    y = fix_vel[i] - va
                    b = c @ np.array([wb[1] * lever[2] - wb[2] * lever[1], wb[2] * lever[0] - wb[0] * lever[2],
                                      wb[0] * lever[1] - wb[1] * lever[0]])
                    H = np.zeros((3, n))
                    for a in range(3):
                        H[a, 3 + a] = -1.0
                    H[0, 7], H[0, 8], H[1, 6], H[1, 8], H[2, 6], H[2, 7] = -b[2], b[1], b[2], -b[0], -b[1], b[0]
                    sl = np.zeros((3, 3))
                    sl[0, 1], sl[0, 2], sl[1, 0], sl[1, 2], sl[2, 0], sl[2, 1] = (-lever[2], lever[1], lever[2],
                                                                                 -lever[0], -lever[1], lever[0])
                    H[:, 9:12] = c @ sl
                    ninn = _update(P, x, H, y, fix_cov_vel[i], gnss_gate, t_now, kc[1], kc[0], inn_t, inn_kind, inn_comp,
                                   inn_val, inn_sig, inn_ok, ninn)
                    aided[k, na] = 1
                    na += 1
            elif src == 1:  # Zupt.apply
                if not static[k]:
                    continue
                H = np.zeros((3, n))
                for a in range(3):
                    H[a, 3 + a] = -1.0
                ninn = _update(P, x, H, -vn, np.eye(3) * zupt_sigma_v ** 2, zupt_gate, t_now, kc[2], kc[0], inn_t, inn_kind,
                               inn_comp, inn_val, inn_sig, inn_ok, ninn)
                aided[k, na] = 2
                na += 1
                if zupt_sigma_w >= 0.0:  # ZARU: the window-mean rate against the Earth rate
                    i0 = np.searchsorted(imu_t, t - zupt_window)
                    i1 = np.searchsorted(imu_t, t)
                    mean = np.zeros(3)
                    for j in range(i0, i1):
                        mean += gyro[j]
                    mean /= i1 - i0
                    w_c = (mean - bg) / (1.0 + sg)
                    y = w_c - c.T @ np.array([0.0, earth.OMEGA * math.cos(lat), earth.OMEGA * math.sin(lat)])
                    H = np.zeros((3, n))
                    for a in range(3):
                        H[a, 9 + a] = 1.0
                    ninn = _update(P, x, H, y, np.eye(3) * zupt_sigma_w ** 2, zupt_gate, t_now, kc[3], kc[0], inn_t,
                                   inn_kind, inn_comp, inn_val, inn_sig, inn_ok, ninn)
                    aided[k, na] = 3
                    na += 1
            else:  # Nhc.apply
                if math.sqrt(vn[0] * vn[0] + vn[1] * vn[1] + vn[2] * vn[2]) < nhc_min_speed:
                    continue
                if nhc_static and static[k]:
                    continue
                vb = c.T @ vn
                H = np.zeros((2, n))
                sv = np.zeros((3, 3))
                sv[0, 1], sv[0, 2], sv[1, 0], sv[1, 2], sv[2, 0], sv[2, 1] = -vn[2], vn[1], vn[2], -vn[0], -vn[1], vn[0]
                cnb = c.T.copy()
                rows = cnb[1:3]
                H[:, 3:6] = -rows
                H[:, 6:9] = -(rows @ sv)
                s_lat = math.hypot(nhc_sigma[0], nhc_lever_x * wb[2])
                R = np.array([[s_lat ** 2, 0.0], [0.0, nhc_sigma[1] ** 2]])
                ninn = _update(P, x, H, np.ascontiguousarray(-vb[1:3]), R, nhc_gate, t_now, kc[4], kc[1], inn_t, inn_kind, inn_comp, inn_val,
                               inn_sig, inn_ok, ninn)
                aided[k, na] = 4
                na += 1
        # feedback (navstate.apply_correction) and the records
        for i in range(n):
            X_filt[k, i] = x[i]
            for j in range(n):
                P_filt[k, i, j] = P[i, j]
        nonzero = False
        for i in range(n):
            if x[i] != 0.0:
                nonzero = True
        if nonzero:
            rm, rt = _radii(lat)
            state[1] = lat - x[1] / (rm + alt)
            state[2] = lon - x[0] / ((rt + alt) * math.cos(lat))
            state[3] = alt - x[2]
            # C_n^t = C_t^n(-wander)
            d0 = ca * x[3] + sa_ * x[4]
            d1 = -sa_ * x[3] + ca * x[4]
            vt[0] -= d0
            vt[1] -= d1
            vt[2] -= x[5]
            p0 = -(ca * x[6] + sa_ * x[7])
            p1 = -(-sa_ * x[6] + ca * x[7])
            p2 = -x[8]
            zq = quat_rotvec(p0, p1, p2)
            nq = qmul4(zq[0], zq[1], zq[2], zq[3], q[0], q[1], q[2], q[3])
            nrm = math.sqrt(nq[0] * nq[0] + nq[1] * nq[1] + nq[2] * nq[2] + nq[3] * nq[3])
            for a in range(4):
                q[a] = nq[a] / nrm
            for a in range(3):
                bg[a] += x[9 + a]
                ba[a] += x[12 + a]
                if sf:
                    sg[a] += x[15 + a]
                    sa[a] += x[18 + a]
            if has_clk:
                state[24] -= x[clk]
                state[25] -= x[clk + 1]
            state[5:8] = vt
            state[8:12] = q
            state[12:15] = bg
            state[15:18] = ba
            state[18:21] = sg
            state[21:24] = sa
        x[:] = 0.0
        nav_plus[k] = state
    return ninn, hint
