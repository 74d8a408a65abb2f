"""Coarse alignment on synthetic static data: levelling, gyrocompassing, bias calibration."""

import numpy as np
import pytest

from navsofe import earth, frames
from navsofe.ins.alignment import (
    gyrocompass,
    heading_from_velocity,
    level,
    levelling_covariance,
    static_alignment,
)
from navsofe.ins.errorstate import StateLayout, initial_covariance
from navsofe.ins.imu_model import ImuErrorModel, TriadModel


def _static(roll, pitch, heading, lat, alt, n=3000, fs=100.0, bg=None, ba=None, noise=(0, 0), seed=0):
    bg = np.zeros(3) if bg is None else bg
    ba = np.zeros(3) if ba is None else ba
    c_nb = frames.dcm_body_from_nav(roll, pitch, heading)  # C_n^b
    f_b = c_nb @ np.array([0.0, 0.0, earth.normal_gravity(lat, alt)])
    w_b = c_nb @ earth.earth_rate_nav(lat)
    rng = np.random.default_rng(seed)
    g = w_b + bg + rng.normal(size=(n, 3)) * noise[0] * np.sqrt(fs)
    a = f_b + ba + rng.normal(size=(n, 3)) * noise[1] * np.sqrt(fs)
    return g, a


@pytest.mark.parametrize("roll,pitch", [(0.0, 0.0), (0.05, -0.1), (-0.4, 0.3), (2.5, 0.2)])
def test_level_gives_true_roll_pitch(roll, pitch):
    g, a = _static(roll, pitch, 1.0, 0.7, 1600.0, noise=(1e-4, 1e-3))
    r, p = level(a.mean(axis=0))
    assert abs(r - roll) < 1e-4 and abs(p - pitch) < 1e-4


def test_static_alignment_calibrates_vertical_accel_and_gyro_bias():
    lat, alt = 0.7, 1600.0
    bg = np.array([1e-3, -2e-3, 3e-3])
    ba_up = 0.13
    roll, pitch = 0.02, -0.03
    c_nb = frames.dcm_body_from_nav(roll, pitch, 0.5)
    up_b = c_nb @ np.array([0, 0, 1.0])
    g, a = _static(roll, pitch, 0.5, lat, alt, bg=bg, ba=ba_up * up_b)
    sa = static_alignment(g, a, lat, alt, 100.0, 1e-3, 1e-4, 0.0)
    assert abs(sa.roll - roll) < 1e-6 and abs(sa.pitch - pitch) < 1e-6
    assert np.allclose(sa.accel_bias, ba_up * up_b, atol=1e-6)
    # only the vertical Earth rate is removed: residual at most Omega cos L
    assert np.linalg.norm(sa.gyro_bias - bg) <= earth.OMEGA * np.cos(lat) + 1e-9


def test_gyrocompass_tactical_grade():
    lat, alt = 0.7, 100.0
    for heading in (0.3, 2.0, 4.5):
        g, a = _static(0.01, -0.02, heading, lat, alt, n=60000, noise=(1e-7, 1e-5), seed=4)
        sa = static_alignment(g, a, lat, alt, 100.0, 1e-5, 1e-7, 0.0, gyrocompassing=True)
        d = (sa.heading - heading + np.pi) % (2 * np.pi) - np.pi
        assert abs(d) < 3 * sa.sigma_heading + 1e-3
        assert abs(gyrocompass(g.mean(axis=0), sa.roll, sa.pitch) - sa.heading) < 1e-12


def test_heading_from_velocity_and_levelling_correlation():
    assert abs(heading_from_velocity(np.array([1.0, 0.0, 0.0])) - np.pi / 2) < 1e-12
    assert abs(heading_from_velocity(np.array([0.0, -1.0, 0.0])) - np.pi) < 1e-12
    lay = StateLayout()
    model = ImuErrorModel(TriadModel(1e-3, 1e-3), TriadModel(1e-2, 0.1))
    P0 = initial_covariance(lay, model, np.ones(3), np.ones(3), np.full(3, 1e-4))
    c_bn = frames.dcm_body_from_nav(0.0, 0.0, 0.7).T
    P = levelling_covariance(P0, c_bn, 9.8)
    # a tilt error absorbing a bias leaves the apparent specific force unchanged: the
    # combination f^n x psi + C b_a (horizontal) has (almost) zero variance
    J = np.zeros((2, lay.n))
    F = np.zeros((3, lay.n))
    F[:, 6:9] = frames.skew(-np.array([0, 0, 9.8]))
    F[:, 12:15] = c_bn
    J = F[:2]
    var = np.diagonal(J @ P @ J.T)
    assert np.all(var < 1e-6) and np.all(np.diagonal(P)[6:8] > 0.1**2 / 9.8**2 * 0.9)
