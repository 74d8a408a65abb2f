"""Sequential filter and RTS smoother against a batch (all-at-once) Gaussian solution."""

import numpy as np

from navsofe.estimation.discretize import Structure, discretize
from navsofe.estimation.sequential import SequentialFilter, rts_smooth


def test_rts_smoother_equals_batch_solution():
    rng = np.random.default_rng(4)
    # position/velocity with velocity random walk, position measured every step
    F = np.array([[0.0, 1.0], [0.0, 0.0]])
    Qc = np.diag([0.0, 0.04])
    dt, N, r = 1.0, 40, 0.5
    tr = discretize(F, Qc, dt, Structure.dense(2))
    Phi, Qd = tr.phi(), tr.qd()
    P0 = np.diag([4.0, 1.0])
    H = np.array([[1.0, 0.0]])
    x = rng.multivariate_normal(np.zeros(2), P0)
    zs = []
    for _k in range(N):
        x = Phi @ x + rng.multivariate_normal(np.zeros(2), Qd)
        zs.append(H @ x + rng.normal(0, np.sqrt(r), 1))
    for method in ("ud", "joseph"):
        kf = SequentialFilter(np.zeros(2), P0, method=method, record=True)
        for k in range(N):
            kf.predict(tr)
            kf.update(H, zs[k] - H @ kf.x, np.array([[r]]))
            kf.mark(float(k + 1))
        sm = rts_smooth(kf.history)
        # batch: states x_1..x_N; prior x_1 ~ N(0, Phi P0 Phi' + Qd); dynamics x_{k+1} = Phi x_k + w
        n = 2 * N
        A_rows, b = [], []
        P1 = Phi @ P0 @ Phi.T + Qd
        Li = np.linalg.cholesky(np.linalg.inv(P1))
        row = np.zeros((2, n))
        row[:, 0:2] = Li.T
        A_rows.append(row)
        b.append(np.zeros(2))
        Lq = np.linalg.cholesky(np.linalg.inv(Qd))
        for k in range(N - 1):
            row = np.zeros((2, n))
            row[:, 2 * k + 2 : 2 * k + 4] = Lq.T
            row[:, 2 * k : 2 * k + 2] = -Lq.T @ Phi
            A_rows.append(row)
            b.append(np.zeros(2))
        for k in range(N):
            row = np.zeros((1, n))
            row[0, 2 * k] = 1.0 / np.sqrt(r)
            A_rows.append(row)
            b.append(np.atleast_1d(zs[k] / np.sqrt(r)))
        A = np.vstack(A_rows)
        bb = np.concatenate(b)
        xb, *_ = np.linalg.lstsq(A, bb, rcond=None)
        cov = np.linalg.inv(A.T @ A)
        assert np.allclose(sm.x.reshape(-1), xb, atol=1e-9)
        sd = np.sqrt(np.diag(cov)).reshape(N, 2)
        assert np.allclose(np.sqrt(np.diagonal(sm.P, axis1=1, axis2=2)), sd, rtol=1e-8)
        # the last smoothed state is the filtered one
        assert np.allclose(sm.x[-1], kf.x)


def test_residual_monitor_rejects_outlier():
    kf = SequentialFilter(np.zeros(1), np.eye(1))
    res = kf.update_scalar(np.array([1.0]), 50.0, 1.0, threshold=5.0)
    assert not res.accepted and np.isclose(res.sigma, np.sqrt(2.0))
    assert kf.x[0] == 0.0
    res = kf.update_scalar(np.array([1.0]), 1.0, 1.0, threshold=5.0)
    assert res.accepted and np.isclose(kf.x[0], 0.5)
