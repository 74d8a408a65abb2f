"""LN-93 model: states, units, P0/Q conversions, F sparsity and eigen-structure, factory."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from navsofe import earth
from navsofe.errors import ScenarioError
from navsofe.models.ln93 import NAMES, SUBVECTORS, build, state_space, static_trajectory
from navsofe.models.ln93 import parameters as par
from navsofe.models.ln93.model import vertical_gains
from navsofe.models.registry import model_factory

LAT_STATIC = math.radians(32 + 46.6 / 60)
DEG_H = math.pi / 180 / 3600
ASEC = math.pi / 180 / 3600
UG = 1e-6 * 9.80665
FT = 0.3048


def test_states_in_seed_order():
    sp = state_space()
    assert len(sp) == 93 and len(set(NAMES)) == 93
    assert [s.stop - s.start for s in SUBVECTORS.values()] == [13, 16, 18, 22, 6, 18]  # §3.1.1
    spots = {1: "dtheta_x", 4: "dphi_x", 7: "dV_x", 10: "dh", 11: "dh_L", 12: "dS3", 13: "dS4",
             14: "b_xc", 20: "dg_x", 23: "dh_c", 24: "b_xt", 30: "b_x", 36: "chi_1", 42: "D_xxx",
             48: "nabla_bx", 57: "f_xx", 66: "mu_1", 69: "sigma_3", 70: "nabla_xq", 73: "b_xq",
             76: "F_xyx", 93: "F_zyz"}
    for k, name in spots.items():
        assert NAMES[k - 1] == name
    assert sp.names[0] == "ins.dtheta_x"
    assert set(sp.units) <= {"rad", "m", "m/s", "m/s^2", "m/s^3", "rad/s", "rad/s^2", "1", "s/rad", "s^2/m"}
    assert len(sp.select("ins.compliance")) == 18 and len(sp.select("ins.gyro_bias")) == 18


def test_initial_covariance_conversions():
    s = np.sqrt(np.diag(build(None, {"latitude_deg": 30}).initial_covariance()))
    f = np.sqrt(np.diag(build(None, {"latitude_deg": 30, "p0": "fighter"}).initial_covariance()))
    assert s[3] == pytest.approx(1800 * ASEC) and s[0] == 0.0
    assert s[13] == 0.0 and f[13] == pytest.approx(0.002 * DEG_H)
    assert s[16] == pytest.approx(2 * UG)
    assert f[19] == pytest.approx(5 * ASEC * 32.08744 * FT) and f[21] == 0.0
    assert f[22] == pytest.approx(100.0 * FT) and s[22] == 0.0
    assert s[23] == pytest.approx(1e-4 * DEG_H / 3600)
    assert s[26] == pytest.approx(UG / 3600) and s[28] == 0.0 and f[28] > 0
    assert s[29] == pytest.approx(0.003 * DEG_H)
    assert s[32] == pytest.approx(5e-6)
    assert s[37] == 0.0 and f[37] == pytest.approx(1.5 * ASEC)
    assert s[41] == pytest.approx(0.5 * DEG_H)  # (deg/h)/(rad/s)^2 -> s/rad
    assert s[44] == pytest.approx(1e-6) and s[45] == 0.0
    assert s[47] == pytest.approx(15 * UG) and s[49] == 0.0
    assert f[50] == pytest.approx(1.2e-4) and f[53] == pytest.approx(2.5e-5)
    assert f[56] == pytest.approx(3 * UG / 9.80665**2)
    assert f[68] == pytest.approx(4 * ASEC)
    assert s[69] == pytest.approx(6 * UG) and s[71] == 0.0
    assert s[72] == pytest.approx(0.003 * DEG_H)
    assert s[75] == 0.0 and s[79] == pytest.approx(0.3 * ASEC / 9.80665) and s[83] == 0.0


def test_process_noise():
    d = build(None, {"latitude_deg": 45})
    _, Q = d.matrices(0.0)
    q = np.diag(Q)
    assert np.count_nonzero(Q - np.diag(q)) == 0
    assert q[3] == pytest.approx((0.09 * DEG_H) ** 2)
    assert q[6] == pytest.approx((10 * UG) ** 2)
    assert q[13] == pytest.approx(2 / 600 * (0.002 * DEG_H) ** 2)
    assert q[16] == pytest.approx(2 / 300 * (2 * UG) ** 2)
    assert q[22] == pytest.approx(2 / 600 * (100.0 * FT) ** 2)
    assert q[19] == 0.0  # β_δg = |V|/121522.3 = 0 when static
    assert np.count_nonzero(q) == 13


def _flight_dataset(n=5):
    """A short, arbitrary manoeuvring trajectory: every F term non-zero."""
    t = np.linspace(0, 4, n)
    v = np.array([150.0, -80.0, 12.0]) + 5 * t[:, None]
    return xr.Dataset(
        {
            "lat": ("time", 0.7 + 1e-5 * t), "lon": ("time", 0.1 + 1e-5 * t), "alt": ("time", 3000 + 12 * t),
            "wander_angle": ("time", 0.3 + 0 * t), "vel_t": (("time", "axis"), v),
            "roll": ("time", 0.4 + 0.1 * t), "pitch": ("time", 0.1 + 0 * t), "yaw": ("time", 1.0 + 0.05 * t),
            "omega_ib_b": (("time", "axis"), np.array([0.1, -0.05, 0.2]) + 0 * t[:, None]),
            "f_b": (("time", "axis"), np.array([3.0, 1.5, -15.0]) + 0 * t[:, None]),
            "gravity": ("time", 9.80 + 0 * t),
        },
        coords={"time": t, "axis": ["x", "y", "z"]},
    )


# Non-zero pattern of Appendix C (1-based), besides the diagonal of F22 and F55.
def _allowed() -> np.ndarray:
    m = np.zeros((93, 93), dtype=bool)
    f11 = {1: [3, 8], 2: [3, 7], 3: [1, 2], 4: [2, 3, 5, 6, 8], 5: [1, 3, 4, 6, 7], 6: [1, 2, 4, 5],
           7: [1, 2, 3, 5, 6, 7, 8, 9], 8: [1, 2, 3, 4, 6, 7, 8, 9], 9: [1, 2, 3, 4, 5, 7, 8, 10, 11, 12, 13],
           10: [9, 11, 13], 11: [10, 11], 12: [11, 13], 13: [10, 11, 13]}
    for r, cols in f11.items():
        m[r - 1, [c - 1 for c in cols]] = True
    gyro = [14, 15, 16, 24, 25, 26] + list(range(30, 48)) + [73, 74, 75] + list(range(76, 94))
    acc = [17, 18, 19, 27, 28, 29] + list(range(48, 70)) + [70, 71, 72]
    m[np.ix_([3, 4, 5], [c - 1 for c in gyro])] = True
    m[np.ix_([6, 7, 8], [c - 1 for c in acc])] = True
    m[6, 19] = m[7, 20] = m[8, 21] = True
    m[[8, 9, 11, 12], 22] = True
    for k in list(range(14, 24)) + list(range(70, 76)):
        m[k - 1, k - 1] = True
    return m


def test_f_sparsity_matches_appendix_c():
    d = build(_flight_dataset(), {"p0": "fighter"})
    F, _ = d.matrices(2.0)
    allowed = _allowed()
    assert not np.any((F != 0) & ~allowed)
    assert np.count_nonzero(F) == np.count_nonzero(allowed)  # every Appendix C term is live here
    # rows below δx1 are diagonal only (engine closed form), at every time
    for t in (0.0, 1.3, 4.0):
        F, _ = d.matrices(t)
        off = F[13:] - np.diag(np.diag(F))[13:]
        assert np.count_nonzero(off) == 0
    assert d.coupled_states() == list(range(13))


def test_static_model_is_sparse_and_static():
    d = build(None, {"latitude_deg": 32 + 46.6 / 60})
    assert d.static and not d.time_invariant  # F12 trends C_ij t
    F0, _ = d.matrices(0.0)
    F1, _ = d.matrices(100.0)
    diff = np.argwhere(F0 != F1)
    assert set(map(int, diff[:, 1])) <= {23, 24, 25, 26, 27, 28}
    assert F1[3, 23] == pytest.approx(100.0 * F1[3, 29])  # C11 t vs C11
    assert F0[2, 0] == 0.0 and F0[6, 4] != 0.0


def test_static_eigenvalues_schuler_foucault_earth_rate():
    """Horizontal modes ±j(ω_s ± Ω sin L) and ±jΩ (REFERENCE_NUMBERS.md §2)."""
    d = build(static_trajectory(LAT_STATIC), {})
    F, _ = d.matrices(0.0)
    ev = np.linalg.eigvals(F[:13, :13])
    w = np.sort(ev.imag[ev.imag > 1e-6])
    g = float(earth.normal_gravity(LAT_STATIC))
    crx = (1 - par.FLATTENING * math.sin(LAT_STATIC) ** 2) / par.A
    ws = math.sqrt(g * crx)
    assert w[0] == pytest.approx(par.OMEGA, rel=1e-9)
    assert 0.5 * (w[1] + w[2]) == pytest.approx(ws, rel=2e-3)
    assert 2 * math.pi / (0.5 * (w[1] + w[2])) / 60 == pytest.approx(84.4, abs=0.2)
    assert 0.5 * (w[2] - w[1]) == pytest.approx(par.OMEGA * math.sin(LAT_STATIC), rel=1e-3)
    assert np.all(ev.real < 1e-12)  # baro-damped vertical loop, undamped horizontal


def test_pyins_published_eigenvalues():
    """pyins examples/error_dynamics.ipynb (REFERENCE_NUMBERS.md §1): 90 m/s east, 30°N.

    Published: ±1.28520666e-3 j, ±1.19589040e-3 j (Schuler split by Foucault) in the local
    level frame. The mean Schuler frequency is frame invariant and must agree; the split is
    Ω sin L + ρ_z there and Ω sin L in the wander frame (ρ_z = 0), so ours is smaller by
    ρ_z = v tan L / R_E.
    """
    lat, v = math.radians(30), 90.0
    g = float(earth.normal_gravity(lat, 0.0))
    om = earth.OMEGA * np.array([0, math.cos(lat), math.sin(lat)])
    rho = np.array([0, v / earth.transverse_radius(lat), 0.0])
    vel = np.array([v, 0, 0])
    f_t = np.cross(2 * om + rho, vel) + [0, 0, g]
    one = np.ones(1)
    ds = xr.Dataset(
        {"lat": ("time", lat * one), "lon": ("time", 0.5 * one), "vel_t": (("time", "axis"), vel[None]),
         "yaw": ("time", math.pi / 2 * one), "omega_ib_b": (("time", "axis"), np.zeros((1, 3))),
         "f_t": (("time", "axis"), f_t[None]), "gravity": ("time", g * one)},
        coords={"time": [0.0], "axis": ["x", "y", "z"]},
    )
    F, _ = build(ds, {}).matrices(0.0)
    h = list(range(8))  # δθ, δφ, δV_x, δV_y: the vertical channel removed, as in pyins
    w = np.sort(np.linalg.eigvals(F[np.ix_(h, h)]).imag)
    w = w[w > 1e-6]
    published = (1.28520666e-3, 1.19589040e-3)
    assert 0.5 * (w[1] + w[2]) == pytest.approx(0.5 * sum(published), rel=5e-4)
    rho_z = v * math.tan(lat) / float(earth.transverse_radius(lat))
    assert 0.5 * (w[2] - w[1]) == pytest.approx(0.5 * (published[0] - published[1]) - rho_z, rel=5e-3)


def test_vertical_gains_delta0_algorithm():
    k = vertical_gains(np.array([0.0]), np.array([0.0]))
    assert k[0] == pytest.approx([0.03, 2 * 32.08744 * FT / par.A + 4e-4, 2e-6, 0.0])
    t = np.arange(0.0, 20.0)
    k = vertical_gains(t, np.full(20, 100.0 * FT))  # 100 ft/s
    # Δ0: 38, 46, ..., 102 (9 cycles), then oscillates around Δ = 100: 94, 102, 94, ...
    d0 = np.sqrt(100.0**2 * (1 - k[:, 3]) / k[:, 3])
    assert d0[:9] == pytest.approx(np.arange(38, 110, 8))
    assert d0[9:13] == pytest.approx([94, 102, 94, 102])
    lam1 = 100 * (1 + (100 / d0) ** 2)
    assert k[:, 0] == pytest.approx(3 / lam1)


def test_derived_outputs_rotate_to_navigation_frame():
    ds = static_trajectory(math.radians(40), wander_angle=math.radians(30))
    d = build(ds, {})
    out = {n: (u, r) for n, u, r in d.derived_outputs(0.0)}
    assert set(out) >= {"lat_error", "lon_error", "alt_error", "vel_east_error", "vel_north_error",
                        "vel_up_error", "tilt_east", "tilt_north", "azimuth_error"}
    x = np.zeros(93)
    x[6], x[7] = 1.0, 0.0  # δV along true x, 30° left of east
    assert out["vel_east_error"][1] @ x == pytest.approx(math.cos(math.radians(30)) / FT)
    assert out["vel_north_error"][1] @ x == pytest.approx(0.5 / FT)
    x[:] = 0
    x[0] = 1e-6  # δθ about true x: rotation about (cos30 E, sin30 N)
    r_e = par.A * (1 - par.FLATTENING * math.sin(math.radians(40)) ** 2) / FT
    assert out["lat_error"][1] @ x == pytest.approx(-r_e * 1e-6 * math.cos(math.radians(30)))
    assert out["lon_error"][1] @ x == pytest.approx(r_e * 1e-6 * 0.5)
    x[:] = 0
    x[4] = ASEC
    assert out["tilt_east"][1] @ x == pytest.approx(-0.5) and out["tilt_east"][0] == "arcsec"
    assert out["alt_error"][0] == "ft" and out["vel_up_error"][0] == "ft/s"


def test_factory_and_errors():
    assert model_factory("ln93") is build
    with pytest.raises(ScenarioError, match="'p0'"):
        build(None, {"latitude_deg": 10, "p0": "bomber"})
    with pytest.raises(ScenarioError, match="'colour'"):
        build(None, {"latitude_deg": 10, "colour": 1})
    with pytest.raises(ScenarioError, match="trajectory"):
        build(None, {})
    with pytest.raises(ScenarioError, match="vertical_cycle"):
        build(None, {"latitude_deg": 10, "vertical_cycle": -1})


def test_matrices_is_cheap():
    import time

    d = build(_flight_dataset(400), {"p0": "fighter"})
    t0 = time.perf_counter()
    for k in range(2000):
        d.matrices(0.001 * k)
    assert (time.perf_counter() - t0) / 2000 < 1e-3


def test_cached_matrices_equal_a_fresh_fill():
    """matrices(t) reuses F at t = 0 for the current terms and sets only the trend columns
    C_ij t; it must equal Appendix C filled from scratch at every t, and Qc must be
    read-only (the discretiser compares it by identity)."""
    from navsofe.models.ln93.model import _fill_f

    d = build(_flight_dataset(400), {"p0": "fighter"})
    for t in np.linspace(0.0, 500.0, 37):
        F, Qc = d.matrices(float(t))
        assert np.array_equal(F, _fill_f(d.terms_at(float(t)), float(t)))
        assert not Qc.flags.writeable


def test_entries_at_equal_matrices_along_a_flight():
    """The vectorised F/Qc (what the engine discretises a window of steps from) is the
    step-by-step one, bit for bit, inside, on and outside the trajectory's time grid."""
    import navsofe

    dyn = navsofe.load_scenario("ln93-fighter").truth.dynamics
    t = np.concatenate([[-5.0, 0.0, 0.5], np.arange(1.25, 7700.0, 97.3), [dyn.t[-1], 1e6]])
    e = dyn.entries_at(t)
    for i, ti in enumerate(t):
        F, Q = dyn.matrices(float(ti))
        F2, Q2 = e.dense(i, 93)
        assert np.array_equal(F, F2) and np.array_equal(Q, Q2), ti
