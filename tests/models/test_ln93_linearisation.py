"""Independent check of the LN-93 F: nonlinear navigator error growth vs exp(F t) δx0.

Truth and a corrupted navigator (tests/models/ln93_nonlinear.py) run through 600 s with
small initial errors in all 13 δx1 states and every one of the 80 sensor states set to a
1σ-sized draw from the fighter P0 (SI units throughout); the δx1 errors read off the two solutions are compared
with the linear model propagated along the same nominal trajectory, at every 2 s from 60 s
to 600 s. Tolerance: 2% of the state's peak magnitude over that window (the measured
disagreement is <= 0.5%; see docs/ln93-model.md), with an absolute floor only for δS4,
which decays with a 1 s time constant (k4 = 0 in level flight) and is ~1e-15 m by 60 s.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import ln93_nonlinear as nl  # noqa: E402

from navsofe.models.ln93 import build  # noqa: E402
from navsofe.models.ln93 import parameters as par  # noqa: E402

FLOOR = np.zeros(13)
FLOOR[12] = 1e-9  # δS4 [m]
V_FLIGHT = 250.0  # m/s
G_STD = 9.80665


def _betas(speed: float) -> np.ndarray:
    b = np.zeros(93)
    b[13:16], b[16:19], b[19:22], b[22] = 1 / 600, 1 / 300, speed / (121522.3 * 0.3048), 1 / 600
    b[69:72], b[72:75] = 1 / 60, 1 / 600
    return b


def _dx0(profile: str) -> np.ndarray:
    """``all``: every state; ``theta``: position angles only (large, 1e-4 rad), so that the
    weak δθ couplings (Ω x δθ into δφ, Coriolis into δV) carry the whole response."""
    if profile == "theta":
        dx0 = np.zeros(93)
        dx0[:3] = [1e-4, -1.5e-4, 2e-4]
        return dx0
    rng = np.random.default_rng(1)
    dx0 = rng.standard_normal(93) * par.initial_sigma("fighter")
    dx0[:13] = [1e-6, -2e-6, 3e-6, 1e-4, -1.5e-4, 2e-4, 0.03, -0.06, 0.015, 1.5, 1.0, 3e-5, 0.3]
    return dx0


def _linear(dyn, ts: np.ndarray, dx0: np.ndarray, modify=None) -> np.ndarray:
    """RK4 of dδx/dt = F(t) δx with step 2h, F taken at the trajectory samples."""

    def F(t):
        f = dyn.matrices(t)[0]
        if modify is not None:
            f = f.copy()
            modify(f, dyn.terms_at(t))
        return f

    x = dx0.copy()
    out = [x[:13].copy()]
    for k in range(0, len(ts) - 2, 2):
        H = ts[k + 2] - ts[k]
        F0, F1, F2 = F(ts[k]), F(ts[k + 1]), F(ts[k + 2])
        a = F0 @ x
        b = F1 @ (x + H / 2 * a)
        c = F1 @ (x + H / 2 * b)
        d = F2 @ (x + H * c)
        x = x + H / 6 * (a + 2 * b + 2 * c + d)
        out.append(x[:13].copy())
    return np.array(out)


CASES = {
    # name: (lat, velocity (true frame, ft/s), yaw, roll, turn rate, RK4 step)
    "static": (math.radians(32 + 46.6 / 60), np.zeros(3), 0.3, 0.0, 0.0, 1.0),
    "straight_45N": (math.radians(45), V_FLIGHT * np.array([math.sin(0.7), math.cos(0.7), 0]), 0.7, 0.0, 0.0, 0.5),
    # counter-clockwise (left) turn about the true vertical: left wing down
    "turn_4g_45N": (math.radians(45), V_FLIGHT * np.array([math.sin(0.7), math.cos(0.7), 0]), 0.7,
                    -math.acos(0.25), G_STD * math.sqrt(15.0) / V_FLIGHT, 0.1),
}
_cache: dict[str, tuple] = {}


def _run(name: str, profile: str = "all"):
    key = (name, profile)
    if key not in _cache:
        lat, v, yaw, roll, turn, h = CASES[name]
        pair = nl.Pair(lat, 0.0, 0.0, 300.0, v, roll, 0.0, yaw, nl.Motion(turn))
        dx0 = _dx0(profile)
        ts, truth, wb, fb, errs = nl.run(pair, dx0, _betas(float(np.linalg.norm(v))), 600.0, h)
        dyn = build(nl.trajectory_dataset(ts, truth, wb, fb), {"p0": "fighter"})
        _cache[key] = (ts, truth, fb, errs, dyn, dx0)
    return _cache[key]


def _gravity_latitude_term(F: np.ndarray, v: np.ndarray) -> None:
    """Add the term Litton's F leaves out: dδV_z/dt = -dG/dL δL, G of eq 3.11, δL = -δθ_E."""
    lat, alpha = v[34], v[35]
    k = par.G0 * par.GRAVITY_K_L * math.sin(2 * lat)
    F[8, 0] += k * math.cos(alpha)
    F[8, 1] -= k * math.sin(alpha)


def _compare(name: str, modify=None, profile: str = "all", floor=FLOOR) -> np.ndarray:
    ts, _truth, _fb, errs, dyn, dx0 = _run(name, profile)
    lin = _linear(dyn, ts, dx0, modify)
    t2 = ts[::2][: len(lin)]
    nlv = errs[::2][: len(lin)]
    m = t2 >= 60.0
    peak = np.max(np.abs(lin[m]), axis=0)
    diff = np.max(np.abs(lin[m] - nlv[m]), axis=0)
    return diff / (0.02 * peak + floor)  # <= 1 passes


@pytest.mark.parametrize("name", list(CASES))
def test_linear_model_matches_nonlinear_navigator(name):
    ratio = _compare(name)
    bad = {dn: round(float(r), 3) for dn, r in zip(build(None, {"latitude_deg": 0}).states.names, ratio, strict=False) if r > 1}
    assert not bad, f"{name}: states outside 2% (ratio to tolerance): {bad}"


@pytest.mark.parametrize("name", list(CASES))
def test_position_angle_couplings(name):
    """Large δθ only: δθ, δφ and horizontal δV (states 1-8) follow F as printed (resolved).

    The vertical states are then driven by dG/dL δL alone (eq 3.11's latitude term, about
    0.5 μg per 1e-4 rad), which Litton's F omits; with it added they match as well.
    """
    ratio = _compare(name, profile="theta")
    assert np.all(ratio[:8] <= 1.0), ratio[:8]
    assert np.any(ratio[8:12] > 1.0) or name != "static"
    # Remaining omitted terms: the position dependence of C_RX, C_RY in the centripetal term
    # C_RX V_x^2 + C_RY V_y^2 forces δV_z by ~2 f V^2 |δθ| / a; through the baro loop
    # (k2 - 2 g0/a = 4/λ1^2) that is δh ~ forcing λ1^2 / 4. Floors: 4x these estimates.
    speed = float(np.linalg.norm(CASES[name][1]))
    forcing = 2 * par.FLATTENING * speed**2 * 2.7e-4 / par.A
    floor = FLOOR.copy()
    floor[8] = 4 * forcing * 100.0  # δV_z ~ forcing x loop time constant (100 s)
    floor[9] = floor[10] = 4 * forcing * 100.0**2 / 4
    floor[11] = 4 * forcing
    ratio = _compare(name, _gravity_latitude_term, profile="theta", floor=floor)
    assert np.all(ratio <= 1.0), ratio


def test_turn_is_a_4g_level_turn():
    ts, truth, fb, _errs, _dyn, _dx0 = _run("turn_4g_45N")
    load = np.linalg.norm(fb, axis=1) / G_STD
    assert load == pytest.approx(4.0, rel=5e-3)
    assert np.max(np.abs(truth[:, 9] - 300.0)) < 1e-3  # level (m)
    assert abs(fb[:, 1]).max() < 0.01 * G_STD  # coordinated: no side force


# The seed's literal (OCR) Table C.1 entries that the physics resolution replaced; with any
# of them the linear model must visibly disagree with the nonlinear navigator.
def _literal(entries):
    def modify(F, v):
        Ax, Ay, Az = v[16:19]
        Ox, Oy, Oz = v[22:25]
        wx = Ox + v[25]
        vals = {"(7,5) -A_x": (6, 4, -Ax), "(8,4) A_x": (7, 3, Ax), "(4,5) ω_itx": (3, 4, wx),
                "(5,1) Ω_x": (4, 0, Ox), "(4,2) -Ω_x": (3, 1, -Ox)}
        r, c, val = vals[entries]
        F[r, c] = val

    return modify


@pytest.mark.parametrize("entry", ["(7,5) -A_x", "(8,4) A_x", "(4,5) ω_itx", "(5,1) Ω_x", "(4,2) -Ω_x"])
def test_seed_literal_entries_are_rejected(entry):
    profile = "theta" if "Ω" in entry else "all"
    assert np.max(_compare("static", _literal(entry), profile)) > 1.0
