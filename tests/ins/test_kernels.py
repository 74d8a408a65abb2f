"""The compiled per-epoch kernels of the recorded-data filter against their NumPy definitions.

navsofe.ins._kernels does in one call what IntegrationEngine._propagate_numpy does with
errorstate.error_dynamics, estimation.discretize and the NumPy strapdown; the compiled U-D
vector update (estimation._kernels.ud_sequence) replaces SequentialFilter's Python loop. Without
numba the kernels run as plain Python here (slowly, on small inputs), so these checks run in
both legs of CI.
"""

import numpy as np
import pytest
from ins_helpers import imu_from_trajectory, nav_from_truth

from navsofe.estimation import _kernels as est_kernels
from navsofe.estimation.discretize import van_loan
from navsofe.estimation.sequential import SequentialFilter
from navsofe.ins import _kernels
from navsofe.ins.errorstate import StateLayout, error_dynamics, initial_covariance
from navsofe.ins.imu_model import ImuErrorModel, TriadModel
from navsofe.ins.integration import EngineSettings, IntegrationEngine
from navsofe.trajectory.generator import level_turn_trajectory

MODEL = ImuErrorModel(TriadModel(np.array([2e-4, 3e-4, 1e-4]), 1e-3, bias_rw=1e-6, scale_sigma=1e-3),
                      TriadModel(np.array([2e-3, 1e-3, 3e-3]), 0.05, bias_model="markov", bias_markov_sigma=0.02,
                                 bias_tau=300.0, scale_sigma=1e-3))


@pytest.mark.parametrize("layout", [StateLayout(), StateLayout(scale_factors=True),
                                    StateLayout(clock=True), StateLayout(scale_factors=True, clock=True)])
@pytest.mark.parametrize("h", [0.05, 0.01, 3.0])
def test_error_dynamics_and_discretisation_equal_the_numpy_definitions(layout, h):
    """F, Qc as errorstate.error_dynamics; Phi, Qd as the dense Van Loan exponential (3 s:
    ||F h|| > 1, the squaring branch)."""
    rng = np.random.default_rng(5)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    from navsofe.trajectory.strapdown import dcm_from_quat

    c_bn = dcm_from_quat(q)
    lat, alt = 0.8, 350.0
    v, f, w, fb = rng.normal(size=3) * 20, rng.normal(size=3) * 4 + [0, 0, 9.8], rng.normal(size=3), rng.normal(size=3)
    F0, Q0 = error_dynamics(layout, MODEL, lat, alt, v, f, c_bn, w, fb, (4.0, 0.1))
    n = layout.n
    F, Q = np.zeros((n, n)), np.zeros((n, n))
    lam_g, q_g = MODEL.gyro.bias_dynamics()
    lam_a, q_a = MODEL.accel.bias_dynamics()
    _kernels.error_dynamics_into(F, Q, lat, alt, v[0], v[1], v[2], f, c_bn, w, fb, layout.scale_factors,
                                 layout.clk.start if layout.clock else -1, lam_g, q_g, lam_a, q_a,
                                 np.asarray(MODEL.gyro.noise_density) ** 2, np.asarray(MODEL.accel.noise_density) ** 2,
                                 4.0, 0.1)
    np.testing.assert_allclose(F, F0, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(Q, Q0, rtol=1e-12, atol=1e-30)
    assert np.array_equal(F == 0, F0 == 0) and np.array_equal(Q == 0, Q0 == 0)
    Phi, Qd = np.empty((n, n)), np.empty((n, n))
    _kernels.discretise(F, Q, h, Phi, Qd)
    Phi0, Qd0 = van_loan(F0, Q0, h)
    assert np.max(np.abs(Phi - Phi0)) < 1e-13 * np.max(np.abs(Phi0))
    assert np.max(np.abs(Qd - Qd0)) < 1e-12 * np.max(np.abs(Qd0))
    assert np.array_equal(Qd, Qd.T)


def test_compiled_epoch_equals_the_numpy_propagation():
    """Three epochs of a turning flight with scale-factor states: state, P and the epoch's Phi."""
    ds = level_turn_trajectory(0.7, -1.8, 1600.0, 60.0, 4.0, load_factor=1.5, rate=4.0, imu_rate=100.0)
    imu = imu_from_trajectory(ds, np.full(3, 1e-3), np.full(3, 0.02), (1e-4, 1e-3), seed=2)
    lay = StateLayout(scale_factors=True)
    P0 = initial_covariance(lay, MODEL, np.full(3, 0.5), np.full(3, 0.1), np.full(3, 1e-3))
    nav0 = nav_from_truth(ds, 1)
    nav0.bg, nav0.sa = np.full(3, 1e-4), np.full(3, 2e-4)
    engines = [IntegrationEngine(EngineSettings(lay, MODEL, 0.01, 0.05), imu, nav0, P0) for _ in range(2)]
    engines[1]._kernel = None  # the NumPy path
    for t in ds["time"].values[2:5]:
        for eng in engines:
            eng._propagate_to(float(t))
        a, b = (eng.nav for eng in engines)
        assert a.t == pytest.approx(b.t, abs=1e-12)
        assert abs(a.lat - b.lat) * 6.4e6 < 1e-7 and abs(a.lon - b.lon) * 6.4e6 < 1e-7 and abs(a.alt - b.alt) < 1e-7
        np.testing.assert_allclose(a.vel_t, b.vel_t, atol=1e-9)
        np.testing.assert_allclose(a.quat, b.quat, atol=1e-13)
        Pa, Pb = (eng.kf.P for eng in engines)
        sd = np.sqrt(np.diagonal(Pb))
        np.testing.assert_allclose(Pa / np.outer(sd, sd), Pb / np.outer(sd, sd), atol=1e-11)
        np.testing.assert_allclose(*(eng.kf._phi_acc for eng in engines), rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(*(eng.omega_b for eng in engines), rtol=1e-12)
        np.testing.assert_allclose(*(eng.vel_history[1] for eng in engines), atol=1e-9)
        for eng in engines:
            eng.kf.mark(float(t))


@pytest.mark.parametrize("full_r", [False, True])
@pytest.mark.parametrize("gate", [None, 1.0])
def test_compiled_vector_update_equals_the_python_loop(full_r, gate, monkeypatch):
    """SequentialFilter.update: one compiled call (whitening, gating, Bierman) against the
    Python loop of decorrelate + update_scalar; a 1-sigma gate rejects some scalars."""
    rng = np.random.default_rng(11)
    n, m = 15, 3
    A = rng.normal(size=(n, n))
    P0 = A @ A.T + np.eye(n)
    H = rng.normal(size=(m, n))
    R = np.diag([0.5, 1.0, 2.0])
    if full_r:
        R = R + 0.2 * (np.ones((m, m)) - np.eye(m))
    res = np.array([0.5, 300.0, -2.0])  # the second beyond a 1-sigma gate
    out = []
    for compiled in (True, False):
        monkeypatch.setattr(est_kernels, "HAVE_NUMBA", compiled and est_kernels.HAVE_NUMBA)
        kf = SequentialFilter(np.full(n, 0.1), P0)
        if compiled and not hasattr(est_kernels, "ud_sequence"):  # plain Python kernel without numba
            pytest.skip("numba absent: the kernel is only defined when compiled")
        r = kf.update(H, res, R, threshold=gate)
        out.append((kf.x, kf.P, [(s.residual, s.sigma, s.accepted) for s in r]))
    (xa, Pa, ra), (xb, Pb, rb) = out
    np.testing.assert_allclose(xa, xb, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Pa, Pb, rtol=1e-11, atol=1e-13)
    assert [a for *_, a in ra] == [a for *_, a in rb]
    if gate is not None:
        assert not all(a for *_, a in ra)  # the gate rejected something
    np.testing.assert_allclose(np.array(ra)[:, :2], np.array(rb)[:, :2], rtol=1e-12)
