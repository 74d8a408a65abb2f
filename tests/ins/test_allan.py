"""Allan deviation against theory: white noise (ARW) and a random walk (RRW), and the fit."""

import numpy as np

from navsofe.ins.allan import allan_deviation, fit_allan
from navsofe.ins.imu_model import allan_static, model_from_allan


def test_white_noise_matches_n_over_sqrt_tau():
    fs, n_dens = 100.0, 0.01  # density [unit/sqrt(Hz)]
    rng = np.random.default_rng(1)
    y = rng.normal(size=200_000) * n_dens * np.sqrt(fs)
    taus, ad = allan_deviation(y, fs)
    theory = n_dens / np.sqrt(taus)
    m = taus < 50
    assert np.all(np.abs(ad[m] / theory[m] - 1) < 0.1)
    fit = fit_allan(taus, ad, len(y), fs)
    assert abs(fit.white / n_dens - 1) < 0.03
    assert fit.rate_random_walk < 0.1 * n_dens  # no spurious random walk


def test_random_walk_matches_k_sqrt_tau_over_3():
    fs, k = 100.0, 1e-3  # rate random walk density [unit/s/sqrt(Hz)]
    rng = np.random.default_rng(2)
    y = np.cumsum(rng.normal(size=200_000)) * k / np.sqrt(fs)
    taus, ad = allan_deviation(y, fs)
    theory = k * np.sqrt(taus / 3)
    m = (taus > 0.5) & (taus < 100)
    assert np.all(np.abs(ad[m] / theory[m] - 1) < 0.25)
    fit = fit_allan(taus, ad, len(y), fs)
    assert abs(fit.rate_random_walk / k - 1) < 0.2


def test_mixed_and_multi_axis_fit():
    fs = 100.0
    rng = np.random.default_rng(3)
    n = 100_000
    white = np.array([0.01, 0.02, 0.005])
    y = rng.normal(size=(n, 3)) * white * np.sqrt(fs) + np.cumsum(rng.normal(size=(n, 3)), axis=0) * 1e-5 / np.sqrt(fs)
    taus, ad = allan_deviation(y, fs)
    assert ad.shape == (len(taus), 3)
    fits = [fit_allan(taus, ad[:, i], n, fs) for i in range(3)]
    assert np.allclose([f.white for f in fits], white, rtol=0.05)
    g, a, per = allan_static(y, y * 2, fs)
    assert len(per["gyro"]) == 3
    model = model_from_allan(g, a, bias="random_walk")
    assert model.gyro.noise_density == g.white and model.accel.bias_model == "random_walk"
