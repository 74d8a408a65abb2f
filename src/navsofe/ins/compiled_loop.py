"""The forward filter over all epochs in compiled calls, for the standard aiding sources.

:meth:`navsofe.ins.integration.IntegrationEngine.run` steps through the epochs in Python,
calling each aiding source's ``apply``. When numba is in use and the sources are those of the
loosely coupled recorded-data path -- at most one each of
:class:`~navsofe.ins.aiding.GnssFixes`, :class:`~navsofe.ins.aiding.Zupt` and
:class:`~navsofe.ins.aiding.Nhc`, in any order -- :func:`run` does the same steps in
:func:`navsofe.ins._kernels.run_epochs` instead: the propagation, the measurements of those
three classes (the same equations as their ``apply``), the U-D updates, the feedback and the
records, then rebuilds the engine's epochs, innovations and smoother records from its arrays.
Any other source (the tightly coupled raw GNSS, a new kind of aiding) or a robust gating of the
fixes other than the scalar gate (:mod:`navsofe.ins.robust`) keeps the Python loop.
tests/ins/test_compiled_loop.py checks that the two loops agree.
"""

from __future__ import annotations

import math

import numpy as np

from navsofe.ins.aiding import GnssFixes, Nhc, Zupt

__all__ = ["source_codes", "run"]

_CODES = {GnssFixes: 0, Zupt: 1, Nhc: 2}
_CHUNK = 512  # epochs per call (progress reports between calls)


def source_codes(aiding: list) -> list[int] | None:
    """The kernel's codes of the sources in order, or None when one has no compiled form."""
    codes = [_CODES.get(type(a)) for a in aiding]
    if None in codes or len(set(codes)) != len(codes):
        return None
    if any(isinstance(a, GnssFixes) and a.gating[0] != "gate" for a in aiding):
        return None  # Huber / FDE gating (navsofe.ins.robust) stays in Python
    return codes


def _state(nav) -> np.ndarray:
    return np.concatenate([[nav.t, nav.lat, nav.lon, nav.alt, nav.wander], nav.vel_t, nav.quat, nav.bg, nav.ba,
                           nav.sg, nav.sa, nav.clk]).astype(np.float64)


def _nav(s: np.ndarray):
    from navsofe.ins.navstate import NavState

    return NavState(float(s[0]), float(s[1]), float(s[2]), float(s[3]), float(s[4]), s[5:8].copy(), s[8:12].copy(),
                    s[12:15].copy(), s[15:18].copy(), s[18:21].copy(), s[21:24].copy(), s[24:26].copy())


def _gate(g: float | None) -> float:
    return math.nan if g is None else float(g)


def run(eng, times: np.ndarray, aiding: list, codes: list[int], progress=None) -> None:
    """:meth:`IntegrationEngine.run` for sources with the compiled codes ``codes``."""
    from navsofe.ins import _kernels
    from navsofe.ins.integration import Epoch, Innovation

    kern, c = eng._kernel
    lay = eng.layout
    n = lay.n
    # the epochs the Python loop would step through
    keep, last = [], eng.nav.t
    for i, t in enumerate(np.asarray(times, dtype=float).tolist()):
        if t > last + 1e-9:
            keep.append(i)
            last = t
    if not keep:
        return
    idx = np.array(keep)
    ts = np.ascontiguousarray(np.asarray(times, dtype=float)[idx])
    K = len(ts)
    src = {type(a): a for a in aiding}
    req = ("C", "W")
    gf = src.get(GnssFixes)
    if gf is not None:
        j = np.searchsorted(gf.t, ts - 1e-6)
        jc = np.minimum(j, len(gf.t) - 1)
        found = (j < len(gf.t)) & (np.abs(gf.t[jc] - ts) < 1e-6)
        fix_index = np.where(found & np.asarray(gf.use, dtype=bool)[jc], jc, -1).astype(np.int64)
        fix_llh = np.require(np.stack([gf.lat, gf.lon, gf.alt], axis=1), np.float64, req)
        has_vel = gf.use_velocity and gf.vel is not None
        fix_vel = np.require(gf.vel if has_vel else np.zeros((len(gf.t), 3)), np.float64, req)
        cov_pos = np.require(gf.cov_pos, np.float64, req)
        cov_vel = np.require(gf.cov_vel if has_vel else np.zeros((len(gf.t), 3, 3)), np.float64, req)
        lever = np.require(gf.lever, np.float64, req)
        flags = np.array([bool(gf.horizontal), has_vel])
        g_gate, latency = _gate(gf.gate), float(gf.vel_latency)
    else:
        fix_index = np.full(K, -1, dtype=np.int64)
        fix_llh = fix_vel = np.zeros((1, 3))
        cov_pos = cov_vel = np.zeros((1, 3, 3))
        lever, flags, g_gate, latency = np.zeros(3), np.array([True, False]), math.nan, 0.0
    zu, nh = src.get(Zupt), src.get(Nhc)
    static = np.zeros(K, dtype=np.bool_)
    detector = zu if zu is not None else (nh.zupt if nh is not None else None)
    if detector is not None:
        detector.prepare(ts)
        static = np.array([detector.is_static(t) for t in ts.tolist()], dtype=np.bool_)
    z_win = float(zu.window) if zu is not None else 0.0
    z_sv = float(zu.sigma_v) if zu is not None else 0.0
    z_sw = float(zu.sigma_w) if zu is not None and zu.sigma_w is not None else -1.0
    z_gate = _gate(zu.gate) if zu is not None else math.nan
    n_sig = np.array(nh.sigma if nh is not None else (0.0, 0.0), dtype=np.float64)
    n_lx = float(nh.lever_x) if nh is not None else 0.0
    n_min = float(nh.min_speed) if nh is not None else 0.0
    n_gate = _gate(nh.gate) if nh is not None else math.nan
    n_static = bool(nh is not None and nh.zupt is not None)
    order = np.array(codes, dtype=np.int64)
    record = eng.kf.record
    state = _state(eng.nav)
    P = np.require(eng.kf.P, np.float64, req).copy()
    imu = eng.imu
    nav_minus, nav_plus = np.empty((K, 26)), np.empty((K, 26))
    P_filt, P_pred = np.empty((K, n, n)), np.empty((K, n, n))
    X_filt = np.empty((K, n))
    phi = np.empty((K, n, n)) if record else np.empty((1, n, n))
    omega, f = np.empty((K, 3)), np.empty((K, 3))
    aided = np.full((K, 5), -1, dtype=np.int64)
    cap = 14 * K
    inn_t, inn_val, inn_sig = np.empty(cap), np.empty(cap), np.empty(cap)
    inn_kind, inn_comp = np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64)
    inn_ok = np.empty(cap, dtype=np.bool_)
    ninn, hint = 0, eng._hint
    for k0 in range(0, K, _CHUNK):
        k1 = min(K, k0 + _CHUNK)
        sl = slice(k0, k1)
        ninn, hint = kern.run_epochs(
            imu.t, imu.gyro, imu.accel, imu.cum_gyro, imu.cum_accel, ts[sl], float(eng.s.imu_dt), float(eng.s.cov_dt),
            hint, state, P, record, *c, order, fix_index[sl], fix_llh, fix_vel, cov_pos, cov_vel, lever, flags, g_gate,
            latency, static[sl], z_win, z_sv, z_sw, z_gate, n_sig, n_lx, n_min, n_gate, n_static, nav_minus[sl],
            nav_plus[sl], P_filt[sl], X_filt[sl], P_pred[sl], phi[sl] if record else phi, omega[sl], f[sl],
            aided[sl], inn_t, inn_kind, inn_comp, inn_val, inn_sig, inn_ok, ninn)
        if ninn < 0:
            k = k0 - 1 - ninn
            raise RuntimeError(f"strapdown iteration did not converge before t = {ts[k]:.3f} s")
        imu.work += 2 * int(round((ts[k1 - 1] - (ts[k0 - 1] if k0 else eng.nav.t)) / eng.s.imu_dt)) + 2 * (k1 - k0)
        if progress is not None:
            progress(int(idx[k1 - 1]), len(times))
    # the engine's records, as the Python loop leaves them
    kinds, comps = _kernels.KINDS, _kernels.COMPONENTS
    zero = np.zeros(n)
    for k in range(K):
        row = aided[k]
        eng.epochs.append(Epoch(float(ts[k]), _nav(nav_minus[k]), _nav(nav_plus[k]), P_filt[k].copy(), omega[k].copy(),
                                f[k].copy(), [kinds[a] for a in row.tolist() if a >= 0]))
        eng.kf.append_record(float(ts[k]), zero.copy(), P_pred[k].copy(), X_filt[k].copy(), P_filt[k].copy(),
                             phi[k].copy() if record else None)
    eng.innovations.extend(
        Innovation(t, kinds[a], comps[a][ci], v, s, ok) for t, a, ci, v, s, ok in
        zip(inn_t[:ninn].tolist(), inn_kind[:ninn].tolist(), inn_comp[:ninn].tolist(), inn_val[:ninn].tolist(),
            inn_sig[:ninn].tolist(), inn_ok[:ninn].tolist(), strict=True))
    eng.nav = _nav(state)
    eng.kf.resume(np.zeros(n), P)
    eng.omega_b, eng.f_b = omega[-1].copy(), f[-1].copy()
    eng.vel_history = (np.array([eng.nav.t]), eng.nav.vel_n[None, :])
    eng._hint = hint
