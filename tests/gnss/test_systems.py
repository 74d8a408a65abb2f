"""Galileo, BeiDou (MEO and GEO) and GLONASS broadcast orbits against independent computations.

No shipped file has SP3 orbits of these systems, so each orbit is checked against a second
method: a record with no harmonic terms is a two-body orbit, which is integrated numerically in
the inertial frame (scipy, DOP853) from the state the broadcast algorithm gives at t_oe and
rotated into the Earth-fixed frame; the GLONASS integrator against a high-order integration of
the same equations and its force model against the gradient of the J2 potential; a BeiDou GEO
record must stay geostationary. The decoded walk ephemerides are checked end to end by SPP.
"""

import numpy as np
import pytest
import xarray as xr
from scipy.integrate import solve_ivp

from navsofe.gnss.glonass import (
    AE_PZ90,
    J2_PZ90,
    MU_PZ90,
    OMEGA_PZ90,
    GlonassEphemeris,
    glonass_acceleration,
    integrate_glonass,
)
from navsofe.gnss.systems import BDT_OFFSET, BeidouEphemeris, GalileoEphemeris, MultiEphemeris
from navsofe.gpstime import gps_seconds_to_datetime64
from navsofe.io.navrecords import NAV_FIELDS, nav_records

WEEK = 2381
TOE = 410400.0


def _record(sv, **kw):
    v = dict.fromkeys(NAV_FIELDS, 0.0)
    v.update(sqrtA=np.sqrt(29_600e3), Eccentricity=0.01, Io=np.deg2rad(56.0), Omega0=1.0, omega=0.5, M0=0.3,
             Toe=TOE, GPSWeek=WEEK, FitIntvl=4.0, SVclockBias=1e-4, SVclockDrift=1e-11)
    v.update(kw)
    toc = gps_seconds_to_datetime64(WEEK * 604800.0 + v["Toe"])
    return nav_records([sv], [toc], [[v[f] for f in NAV_FIELDS]])


def _two_body_ecef(src, sv, t0, ts, mu, we, geo=False):
    """ECEF positions at ts by integrating two-body motion in the inertial frame aligned with ECEF at t0."""
    st = src.state([sv], [t0])
    r0 = st.pos[0]
    v0 = st.vel[0] + np.cross([0.0, 0.0, we], r0)  # inertial velocity

    def f(_t, y):
        r = y[:3]
        return np.concatenate([y[3:], -mu * r / np.linalg.norm(r) ** 3])

    sol = solve_ivp(f, (0.0, ts[-1] - t0), np.concatenate([r0, v0]), method="DOP853", rtol=1e-12, atol=1e-6,
                    t_eval=ts - t0, dense_output=False)
    out = []
    for k, dt in enumerate(sol.t):
        th = we * dt
        c, s = np.cos(th), np.sin(th)
        x, y, z = sol.y[:3, k]
        out.append([c * x + s * y, -s * x + c * y, z])
    return np.array(out)


@pytest.mark.parametrize("kind", ["E", "C", "Cgeo"])
def test_keplerian_orbit_equals_numerical_two_body(kind):
    if kind == "E":
        src, mu, we, sv = GalileoEphemeris(_record("E11")), 3.986004418e14, 7.2921151467e-5, "E11"
        t0 = WEEK * 604800.0 + TOE
    elif kind == "C":
        src, mu, we, sv = BeidouEphemeris(_record("C21")), 3.986004418e14, 7.292115e-5, "C21"
        t0 = WEEK * 604800.0 + TOE + BDT_OFFSET
    else:
        rec = _record("C03", sqrtA=np.sqrt(42_164e3), Eccentricity=1e-4, Io=np.deg2rad(5.0) + 1e-3, OmegaDot=0.0)
        src, mu, we, sv = BeidouEphemeris(rec), 3.986004418e14, 7.292115e-5, "C03"
        t0 = WEEK * 604800.0 + TOE + BDT_OFFSET
    ts = t0 + np.array([0.0, 600.0, 1800.0, 3600.0, 7200.0])
    ref = _two_body_ecef(src, sv, t0, ts, mu, we)
    got = src.state([sv] * len(ts), ts).pos
    assert np.max(np.linalg.norm(got - ref, axis=1)) < 0.05
    # velocity: the analytic derivative against a central difference
    h = 0.5
    p = src.state([sv] * 2, [ts[2] - h, ts[2] + h]).pos
    assert np.allclose(src.state([sv], [ts[2]]).vel[0], (p[1] - p[0]) / (2 * h), atol=1e-4)


def test_beidou_geo_stays_geostationary():
    """A GEO record (i = 5 deg in the ICD's rotated frame, ascending node on its -X axis) is
    geostationary once the ICD's R_X(-5 deg) is applied: the latitude stays near zero and the
    longitude fixed (without the rotation, or with its sign reversed, the latitude swings by 5 or 10 deg)."""
    we = 7.292115e-5
    rec = _record("C03", sqrtA=np.sqrt((3.986004418e14 / we**2) ** (1 / 3)), Eccentricity=0.0,
                  Io=np.deg2rad(5.0), Omega0=we * TOE + np.pi, OmegaDot=0.0, omega=0.0, M0=2.0)
    src = BeidouEphemeris(rec)
    t = WEEK * 604800.0 + TOE + BDT_OFFSET + np.linspace(-7200.0, 7200.0, 9)
    p = src.state(["C03"] * len(t), t).pos
    lat = np.degrees(np.arcsin(p[:, 2] / np.linalg.norm(p, axis=1)))
    lon = np.degrees(np.arctan2(p[:, 1], p[:, 0]))
    assert np.max(np.abs(lat)) < 0.01 and np.ptp(lon) < 0.01


def _glonass_record(tb):
    ds = xr.Dataset(coords={"record": [0]})
    vals = dict(sv="R05", t_toe=tb, x=10_697_116.0, y=21_058_292.0, z=2_253_418.0, vx=-257.8, vy=-282.5, vz=3_548.9,
                ax=1e-6, ay=-2e-6, az=-3e-6, tau_n=-2e-5, gamma_n=1e-12, channel=1, health=0)
    for k, v in vals.items():
        ds[k] = ("record", np.array([v]))
    return ds


def test_glonass_force_model_is_the_j2_potential_in_the_rotating_frame():
    r = np.array([[10_697_116.0, 21_058_292.0, 2_253_418.0]])
    v = np.array([[-257.8, -282.5, 3_548.9]])

    def potential(p):
        rr = np.linalg.norm(p)
        s = p[2] / rr
        return MU_PZ90 / rr * (1.0 - J2_PZ90 * (AE_PZ90 / rr) ** 2 * (3 * s * s - 1) / 2)

    g = np.zeros(3)
    for i in range(3):
        d = np.zeros(3)
        d[i] = 1.0
        g[i] = (potential(r[0] + d) - potential(r[0] - d)) / 2.0
    w = np.array([0.0, 0.0, OMEGA_PZ90])
    expected = g - np.cross(w, np.cross(w, r[0])) - 2 * np.cross(w, v[0])
    assert np.allclose(glonass_acceleration(r, v, np.zeros((1, 3)))[0], expected, rtol=1e-7, atol=1e-9)


def test_glonass_rk4_against_a_high_order_integration():
    tb = WEEK * 604800.0 + 3600.0
    src = GlonassEphemeris(_glonass_record(tb))
    acc = np.array([[1e-6, -2e-6, -3e-6]])
    r0 = np.array([[10_697_116.0, 21_058_292.0, 2_253_418.0]])
    v0 = np.array([[-257.8, -282.5, 3_548.9]])

    def f(_t, y):
        return np.concatenate([y[3:], glonass_acceleration(y[None, :3], y[None, 3:], acc)[0]])

    for dt in (-900.0, 300.0, 900.0):
        ref = solve_ivp(f, (0.0, dt), np.concatenate([r0[0], v0[0]]), method="DOP853", rtol=1e-12, atol=1e-6).y[:, -1]
        st = src.state(["R05"], [tb + dt])
        assert np.linalg.norm(st.pos[0] - ref[:3]) < 0.01 and np.linalg.norm(st.vel[0] - ref[3:]) < 1e-5
        assert st.clock[0] == pytest.approx(-2e-5 + 1e-12 * dt)
    p, _ = integrate_glonass(r0, v0, acc, np.array([0.0]))
    assert np.array_equal(p, r0)
    assert not src.state(["R05"], [tb + 4000.0]).valid[0]
    multi = MultiEphemeris({"R": src, "E": GalileoEphemeris(_record("E11"))})
    assert multi.glonass_channel(["R05", "E11"])[0] == 1 and multi.systems == "RE"


def test_rinex3_nav_reader_round_trip(tmp_path):
    from navsofe.io.rinex_nav3 import read_rinex3_nav

    def f(x):
        return f"{x:19.12E}".replace("E", "D")

    g = [2.0e-5, 1.0e-12, 0.0, 33.0, 10.5, 4.2e-9, 0.3, 1e-6, 0.01, 2e-6, 5153.7, TOE, 1e-7, 1.0, -1e-7, 0.96,
         200.0, 0.5, -8e-9, 1e-10, 1.0, WEEK, 0.0, 2.0, 0.0, -1e-8, 33.0, 403200.0, 4.0]
    lines = ["     3.04           N: GNSS NAV DATA    M: MIXED            RINEX VERSION / TYPE",
             "    18                                                      LEAP SECONDS",
             "                                                            END OF HEADER"]

    def rec(head, vals, nl):
        out = [head + "".join(f(v) for v in vals[:3])]
        for k in range(nl):
            out.append("    " + "".join(f(v) for v in vals[3 + 4 * k: 7 + 4 * k]))
        return out

    lines += rec("G05 2025 08 28 18 00 00", g, 7)
    lines += rec("E11 2025 08 28 18 00 00", g, 7)
    glo = [-2e-5, 1e-12, 410400.0, 10697.116, -0.2578, 1e-9, 0.0, 21058.292, -0.2825, -2e-9, 1.0, 2253.418, 3.5489,
           -3e-9, 0.0]
    lines += rec("R05 2025 08 28 17 59 42", glo + [0.0], 3)
    p = tmp_path / "mixed.rnx"
    p.write_text("\n".join(lines) + "\n")
    t = read_rinex3_nav(p)
    assert set(t) == {"G", "E", "R"}
    assert t["G"]["sqrtA"].values[0] == pytest.approx(5153.7) and t["G"]["Toe"].values[0] == TOE
    assert t["R"]["x"].values[0] == pytest.approx(10_697_116.0) and t["R"]["channel"].values[0] == 1
    # GLONASS epoch: UTC 17:59:42 + 18 s = 18:00:00 GPST
    assert str(t["R"]["toc"].values[0])[:19] == "2025-08-28T18:00:00"
    import georinex

    gr = georinex.load(p, use={"G"})
    assert float(gr["sqrtA"].squeeze()) == pytest.approx(t["G"]["sqrtA"].values[0])
    bad = tmp_path / "bad.rnx"
    bad.write_text("\n".join(lines[:5]) + "\n")
    from navsofe.errors import DataFormatError

    with pytest.raises(DataFormatError, match="bad.rnx: line"):
        read_rinex3_nav(bad)
