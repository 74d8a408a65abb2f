"""Closed-loop error-state INS/GNSS filter and RTS smoother over recorded data.

The engine is navsofe's own: the error-state (F, Qc) of :mod:`navsofe.ins.errorstate` is
discretised with :func:`navsofe.estimation.discretize.discretize` (exact Van Loan) along the
mechanised trajectory, and :class:`navsofe.estimation.sequential.SequentialFilter` does the
prediction, the sequential scalar (Bierman UD) updates with innovation gating, and keeps the
records for :func:`navsofe.estimation.sequential.rts_smooth`.

Per epoch t_k (every GNSS epoch, withheld or not, plus fill-in epochs in gaps):

1. the strapdown (:func:`navsofe.ins.navstate.propagate`) runs from t_k-1 to t_k exactly, on
   IMU increments integrated over intervals ending at t_k (:class:`ImuData`), so aiding is
   applied at its own time;
2. the covariance is propagated in sub-steps of about ``cov_dt`` with F at the start of each
   sub-step and the mean specific force over it (f^n = sum C_b^n dv_c / dt);
3. the aiding sources apply their measurements (GNSS, ZUPT/ZARU, non-holonomic constraints);
4. the estimate is fed back (:func:`apply_correction`) and the error state reset to zero.

Smoothing with feedback: the records hold x_k|k = the correction applied at t_k relative to
the *pre-update* solution N_k^-, and x_k|k-1 = 0. The RTS recursion then gives x_k|N relative
to N_k^- (x_k|N = x_k|k + C_k x_k+1|N, since every prediction is zero), and the smoothed solution
is N_k^- corrected by x_k|N.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from navsofe import frames
from navsofe.estimation.discretize import Structure, discretize
from navsofe.estimation.sequential import SequentialFilter, rts_smooth
from navsofe.ins.errorstate import StateLayout, error_dynamics
from navsofe.ins.imu_data import ImuData
from navsofe.ins.imu_model import ImuErrorModel
from navsofe.ins.navstate import NavState, apply_correction, propagate
from navsofe.trajectory.strapdown import dcm_from_quat

__all__ = ["EngineSettings", "Innovation", "Epoch", "IntegrationEngine", "euler_sigmas"]


@dataclass
class EngineSettings:
    """Engine settings (SI). ``imu_dt``: mechanisation step; ``cov_dt``: covariance sub-step."""

    layout: StateLayout
    model: ImuErrorModel
    imu_dt: float = 0.01
    cov_dt: float = 0.05
    clock_psd: tuple[float, float] = (0.0, 0.0)
    smoother: bool = True


@dataclass
class Innovation:
    t: float
    kind: str
    component: str
    value: float
    sigma: float
    accepted: bool


@dataclass
class Epoch:
    """What the engine keeps per epoch: the state before and after the updates, P after."""

    t: float
    nav_minus: NavState
    nav_plus: NavState
    P: np.ndarray
    omega_b: np.ndarray
    f_b: np.ndarray
    aided: list[str] = field(default_factory=list)


def _vec(a: np.ndarray) -> np.ndarray:
    """A writable C-contiguous float64 array (one compiled signature for every caller)."""
    return np.require(a, np.float64, ("C", "W"))


def _compiled_kernel(settings: EngineSettings):
    """(the kernel module, its model arguments) when numba is there, else None."""
    from navsofe._numba import HAVE_NUMBA

    if not HAVE_NUMBA:
        return None
    from navsofe.ins import _kernels

    lay, model = settings.layout, settings.model
    lam_g, q_g = model.gyro.bias_dynamics()
    lam_a, q_a = model.accel.bias_dynamics()
    ng2 = _vec(np.broadcast_to(np.asarray(model.gyro.noise_density, dtype=float) ** 2, (3,)))
    na2 = _vec(np.broadcast_to(np.asarray(model.accel.noise_density, dtype=float) ** 2, (3,)))
    clk = lay.clk.start if lay.clock else -1
    return _kernels, (bool(lay.scale_factors), int(clk), float(lam_g), float(q_g), float(lam_a), float(q_a), ng2, na2,
                      float(settings.clock_psd[0]), float(settings.clock_psd[1]))


def euler_sigmas(nav: NavState, P_att: np.ndarray) -> np.ndarray:
    """1-sigma roll, pitch, heading [rad] from the ENU attitude-error covariance (numeric Jacobian)."""
    e0 = np.array(nav.euler())
    J = np.zeros((3, 3))
    h = 1e-6
    c_bn = nav.c_bn
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        c = frames.dcm_from_rotation_vector(d) @ c_bn
        e = np.array(frames.euler_from_dcm_body_from_true(c.T))
        de = (e - e0 + np.pi) % (2 * np.pi) - np.pi
        J[:, i] = de / h
    return np.sqrt(np.maximum(np.diagonal(J @ P_att @ J.T), 0.0))


class IntegrationEngine:
    """Runs the filter over ``imu`` from an aligned initial state (see the module docstring)."""

    def __init__(self, settings: EngineSettings, imu: ImuData, nav0: NavState, P0: np.ndarray) -> None:
        self.s = settings
        self.layout = settings.layout
        self.imu = imu
        self.nav = nav0.copy()
        self.kf = SequentialFilter(np.zeros(self.layout.n), P0, method="ud", record=settings.smoother)
        self.structure = Structure.dense(self.layout.n)
        self.innovations: list[Innovation] = []
        self.epochs: list[Epoch] = []
        self.omega_b = np.zeros(3)
        self.f_b = np.zeros(3)
        self._aided: list[str] = []
        #: (times, ENU velocity) of the nominal solution at the IMU steps of the last interval
        self.vel_history = (np.array([nav0.t]), nav0.vel_n[None, :])
        self._kernel = _compiled_kernel(settings)
        self._hint = 0
        self.kf.mark(nav0.t)
        self.epochs.append(Epoch(nav0.t, nav0.copy(), nav0.copy(), self.kf.P.copy(), self.omega_b, self.f_b))

    # -- measurement interface used by the aiding sources ---------------------------------
    def update(self, kind: str, components: list[str], H: np.ndarray, y: np.ndarray, R: np.ndarray,
               gate: float | None = None) -> list[Innovation]:
        """Sequential scalar update; records each innovation with its predicted sigma.

        ``y`` is computed from the nominal (not yet corrected) state, so earlier updates of the
        same epoch are accounted for: the filter sees y - H x_hat (x_hat the current estimate).
        """
        H = np.atleast_2d(H)
        x = self.kf.x
        y = np.asarray(y, dtype=float)
        if x.any():
            y = y - H @ x
        res = self.kf.update(H, y, R, threshold=gate)
        t = self.nav.t
        out = [Innovation(t, kind, c, r.residual, r.sigma, r.accepted) for c, r in zip(components, res, strict=True)]
        self.innovations.extend(out)
        self._aided.append(kind)
        return out

    # -- propagation ------------------------------------------------------------------------
    def _propagate_to(self, t: float) -> None:
        """Strapdown and covariance from the current time to t (compiled, or :meth:`_propagate_numpy`)."""
        if self._kernel is None:
            self._propagate_numpy(t)
        else:
            self._propagate_compiled(t)

    def _propagate_compiled(self, t: float) -> None:
        """:meth:`_propagate_numpy` in one call of :func:`navsofe.ins._kernels.propagate_epoch`."""
        nav = self.nav
        span = t - nav.t
        if span <= 1e-9:
            return
        m = max(1, int(np.ceil(span / self.s.imu_dt - 1e-6)))
        dt = span / m
        g = max(1, int(round(self.s.cov_dt / dt)))
        kern, c = self._kernel
        imu = self.imu
        x = np.array(self.kf.x, dtype=float)
        P = np.array(self.kf.P, dtype=float, order="C")
        phi = np.eye(self.layout.n)
        out_nav, out_vel, out_quat, w_b, f_b = np.empty(4), np.empty(3), np.empty(4), np.empty(3), np.empty(3)
        vel_hist = np.empty((m + 1, 3))
        times = np.empty(m + 1)
        hint = kern.propagate_epoch(imu.t, imu.gyro, imu.accel, imu.cum_gyro, imu.cum_accel, float(nav.t), dt, m,
                                    float(t), self._hint, np.array([nav.lat, nav.lon, nav.alt, nav.wander]),
                                    *(_vec(v) for v in (nav.vel_t, nav.quat, nav.bg, nav.ba, nav.sg, nav.sa)), *c, g,
                                    x, P, phi, out_nav, out_vel, out_quat, w_b, f_b, vel_hist, times)
        if hint < 0:
            raise RuntimeError(f"strapdown iteration did not converge between t = {nav.t:.3f} and {t:.3f} s")
        self._hint = hint
        imu.work += 2 * (m + 1)
        self.kf.predicted(x, P, phi)
        lat, lon, alt, wander = out_nav.tolist()
        new = NavState(nav.t + dt * m, lat, lon, alt, wander, out_vel, out_quat, nav.bg.copy(), nav.ba.copy(),
                       nav.sg.copy(), nav.sa.copy(), nav.clk.copy())
        self.omega_b = w_b
        self.f_b = f_b
        self.vel_history = (times, vel_hist)
        if self.layout.clock:  # nominal receiver clock: b(t + T) = b(t) + d T
            new.clk = np.concatenate([[nav.clk[0] + nav.clk[1] * span, nav.clk[1]], nav.clk[2:]])
        self.nav = new

    def _propagate_numpy(self, t: float) -> None:
        nav = self.nav
        span = t - nav.t
        if span <= 1e-9:
            return
        m = max(1, int(np.ceil(span / self.s.imu_dt - 1e-6)))
        dt = span / m
        times = nav.t + dt * np.arange(m + 1)
        times[-1] = t
        dth, dv = self.imu.increments(times)
        new, res = propagate(nav, dth, dv, dt)
        g = max(1, int(round(self.s.cov_dt / dt)))
        dth_c, dv_c = res.dtheta_c, res.dv_c
        c_bt = dcm_from_quat(res.quat)
        for j0 in range(0, m, g):
            j1 = min(m, j0 + g)
            c_tn = frames.dcm_nav_from_true(res.wander_angle[j0:j1])
            c_bn_steps = c_tn @ c_bt[j0:j1]
            f_n = np.einsum("kij,kj->i", c_bn_steps, dv_c[j0:j1]) / ((j1 - j0) * dt)
            f_b = dv_c[j0:j1].sum(axis=0) / ((j1 - j0) * dt)
            w_b = dth_c[j0:j1].sum(axis=0) / ((j1 - j0) * dt)
            a = res.wander_angle[j0]
            vt = res.vel_t[j0]
            v_n = np.array([np.cos(a) * vt[0] - np.sin(a) * vt[1], np.sin(a) * vt[0] + np.cos(a) * vt[1], vt[2]])
            F, Qc = error_dynamics(self.layout, self.s.model, float(res.lat[j0]), float(res.alt[j0]), v_n, f_n,
                                   c_bn_steps[0], w_b, f_b, self.s.clock_psd)
            self.kf.predict(discretize(F, Qc, (j1 - j0) * dt, self.structure))
        self.omega_b = dth_c[-1] / dt
        self.f_b = dv_c[-1] / dt
        a, vt = res.wander_angle, res.vel_t
        self.vel_history = (times, np.stack([np.cos(a) * vt[:, 0] - np.sin(a) * vt[:, 1],
                                             np.sin(a) * vt[:, 0] + np.cos(a) * vt[:, 1], vt[:, 2]], axis=1))
        if self.layout.clock:  # nominal receiver clock: b(t + T) = b(t) + d T
            new.clk = np.concatenate([[nav.clk[0] + nav.clk[1] * span, nav.clk[1]], nav.clk[2:]])
        self.nav = new

    def step(self, t: float, aiding: list) -> None:
        """Propagate to t, apply every aiding source, feed back and record."""
        self._propagate_to(t)
        self._aided = []
        nav_minus = self.nav.copy()
        for a in aiding:
            a.apply(self, t)
        x = self.kf.x.copy()
        self.kf.mark(t)
        if np.any(x != 0):
            self.nav = apply_correction(self.nav, x, self.layout)
            for a in aiding:  # states a source keeps itself (the odometer scale factor)
                if hasattr(a, "feedback"):
                    a.feedback(x, self)
        self.kf.reset_states(np.arange(self.layout.n))
        self.epochs.append(Epoch(t, nav_minus, self.nav.copy(), self.kf.P.copy(), self.omega_b.copy(),
                                 self.f_b.copy(), list(self._aided)))

    def run(self, times: np.ndarray, aiding: list, progress=None) -> None:
        """Process every epoch time (> the current time) in order."""
        if self._kernel is not None:  # the standard sources: the whole loop compiled
            from navsofe.ins import compiled_loop

            codes = compiled_loop.source_codes(aiding)
            if codes is not None:
                with threadpool_limits(1):
                    compiled_loop.run(self, times, aiding, codes, progress)
                return
        for a in aiding:  # sources that can precompute what depends only on the epoch times
            if hasattr(a, "prepare"):
                a.prepare(np.asarray(times, dtype=float))
        with threadpool_limits(1):
            for i, t in enumerate(times):
                if t <= self.nav.t + 1e-9:
                    continue
                self.step(float(t), aiding)
                if progress is not None:
                    progress(i, len(times))

    def velocity_at(self, t: float) -> np.ndarray:
        """Nominal ENU velocity at t within the last propagation interval (linear between IMU steps;
        held at the ends outside it)."""
        tt, v = self.vel_history
        if t <= tt[0]:
            return v[0].copy()
        if t >= tt[-1]:
            return v[-1].copy()
        i = int(np.searchsorted(tt, t, side="right")) - 1  # tt[i] <= t < tt[i + 1], as np.interp
        w = (t - tt[i]) / (tt[i + 1] - tt[i])
        return v[i] + w * (v[i + 1] - v[i])

    def smoothed_corrections(self) -> tuple[np.ndarray, np.ndarray]:
        """RTS smoothed corrections x_k|N (N, n), relative to the pre-update states
        ``epochs[k].nav_minus``, and covariances P_k|N (N, n, n) (module docstring)."""
        if not self.s.smoother:
            raise RuntimeError("the engine was built with smoother=False")
        with threadpool_limits(1):
            sm = rts_smooth(self.kf.history)
        return sm.x, sm.P

    def smooth(self) -> list[tuple[NavState, np.ndarray]]:
        """RTS smoothed (state, covariance) at every epoch (module docstring)."""
        xs, Ps = self.smoothed_corrections()
        return [(apply_correction(ep.nav_minus, x, self.layout), P) for ep, x, P in zip(self.epochs, xs, Ps, strict=True)]

