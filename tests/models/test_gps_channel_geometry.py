"""The GPS channels' geometry of many epochs at once (:mod:`navsofe.models.gps.channel_geometry`)
against the same quantities epoch by epoch: the nominal rows, the channel plan, the receiver and
satellite positions and velocities, the time line's components; bit for bit against the
per-epoch cache it replaced (the same groups of epochs), to round-off against a lone epoch."""

from __future__ import annotations

import numpy as np
import pytest

import navsofe
from navsofe.models.gps.channel_geometry import ChannelGeometry


@pytest.fixture(scope="module")
def fighter():
    problem = navsofe.load_scenario("gps-ins-fighter").problem()
    pr = next(m for m in problem.truth.measurements if type(m).__name__ == "Pseudorange")
    return problem, pr


def test_nominal_rows_of_many_times_are_the_rows_time_by_time(fighter):
    _problem, pr = fighter
    nom = pr.gps.nominal
    times = np.concatenate([[nom.start - 5.0, nom.start], np.linspace(nom.start, nom.end, 997),
                            nom.t[100:110], [nom.end, nom.end + 3.0]])
    many = nom.at_many(times)
    single = np.array([nom.at(float(t)) for t in times])
    assert np.array_equal(many, single)
    r, v = nom.ecef_of_rows(many)
    r1, v1 = nom.ecef_many(times)
    assert np.array_equal(r, r1) and np.array_equal(v, v1)


def test_channel_plan_of_many_times(fighter):
    _problem, pr = fighter
    gps = pr.gps
    times = np.arange(0.0, 2000.0, 0.5)
    assert np.array_equal(gps.channel_satellites_many(times), np.array([gps.channel_satellites(t) for t in times]))


def _per_epoch_prefetch(m, t):
    """The per-epoch cache this module replaced: the schedule's next 256 epochs from t, one by one."""
    nom, gps = m.gps.nominal, m.gps
    times = [float(x) for x in m.schedule.times_in(t, min(nom.end, t + m.schedule.period * 255)) if x >= t - 1e-9]
    times[0] = t
    sats = np.array([gps.channel_satellites(x) for x in times])
    rows = [nom.at(x) for x in times]
    r_all, v_all = nom.ecef_many(times)
    s_all, sd_all = gps.satellites_many(np.array(times), sats, np.array(r_all))
    out = {}
    for k, x in enumerate(times):
        ch = np.nonzero(sats[k] >= 0)[0]
        out[x] = (ch, rows[k], r_all[k], v_all[k], s_all[k, ch], sd_all[k, ch])
    return out


def test_tables_equal_the_per_epoch_geometry(fighter):
    _problem, pr = fighter
    table = ChannelGeometry(pr.gps)
    times = [float(t) for t in pr.schedule.times_in(480.0, 1100.0)]  # a satellite change at 862 s
    rows = table.rows_of(times, pr.schedule)
    assert np.all(rows >= 0)
    ref: dict = {}
    for t in times:  # the old cache, filled in the same order
        if t not in ref:
            ref.update(_per_epoch_prefetch(pr, t))
    for t, k in zip(times, rows.tolist(), strict=True):
        got, want = table.epoch(k), ref[t]
        for a, b in zip(got, want, strict=True):
            assert np.array_equal(a, b), t
    for t in times[::97]:  # a lone epoch: one Kepler batch of its own
        lone = pr._geometry_one.__func__(pr, t)
        for a, b in zip(table.epoch(table.find(t, pr.schedule)), lone, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
    assert table.find(480.5, pr.schedule) is None  # not an epoch of the schedule


def test_components_of_many_times(fighter):
    problem, _pr = fighter
    for m in problem.truth.measurements:
        if hasattr(m, "components_at"):
            times = [float(t) for t in m.schedule.times_in(800.0, 900.0)] + [850.5]
            assert m.components_at(times) == [m.components(t) for t in times]


def test_compact_rows_equal_the_assembled_rows():
    """The rows of many epochs on the columns they touch (``compact_rows``, ``stacked_columns``)
    equal, bit for bit, every channel's full row assembled as before (``_assemble``), and the
    cascade receiver's rows on them equal its dense stacked rows."""
    from navsofe.models.gps.geometry import ins_indicated_nominal_many
    from navsofe.scenarios.cascade import build_chain

    chain = build_chain(navsofe.load_scenario("gps-ins-cascaded-fighter"))
    for mt, mf in chain.first.active_measurements():
        m = mt.parent
        times = [float(t) for t in m.schedule.times_in(840.0, 900.0)]  # a satellite change at 862 s
        cols, V, active = m.compact_rows(times)
        geo = [m.geometry(t) for t in times]
        nch = m.gps.n_channels
        s, sd = np.zeros((len(times), nch, 3)), np.zeros((len(times), nch, 3))
        idle = np.ones((len(times), nch), dtype=bool)
        for k, (ch, _row, _r, _v, sk, sdk) in enumerate(geo):
            s[k, ch], sd[k, ch], idle[k, ch] = sk, sdk, False
        r_ins, v_ins, J_r, J_v = ins_indicated_nominal_many(np.array([g[1] for g in geo]))
        s[idle] = (2.0 * r_ins[:, None, :] + 1.0).repeat(nch, axis=1)[idle]
        H_ins, hs = m._geometric_rows(s, sd, r_ins, v_ins, J_r, J_v, 0.0, None)
        H = m._assemble(H_ins, hs, np.arange(nch), (len(times),), times[0])
        assert np.array_equal(active, ~idle)
        assert not np.any(np.delete(H, cols, axis=-1)) and np.array_equal(H[..., cols], V)
        for w in (mt, mf):
            c, rows, counts = w.stacked_columns(times)
            dense, counts2 = w.stacked_jacobians(times)
            assert np.array_equal(counts, counts2) and not np.any(np.delete(dense, c, axis=1))
            assert np.array_equal(dense[:, c], rows)


def test_receiver_pinv_of_repeated_rows_is_each_rows_own(fighter):
    """The receiver rows' pseudo-inverses of [J_r; J_v], computed once per distinct nominal row
    (a vehicle at rest repeats one), equal each epoch's own, bit for bit."""
    from navsofe.models.cascade import _indicated_pinv
    from navsofe.models.gps.geometry import ins_indicated_nominal_many

    nom = fighter[1].gps.nominal
    times = np.concatenate([np.arange(100.0, 110.0), np.arange(600.0, 640.0, 3.0), [105.0, 603.0]])
    got = _indicated_pinv(nom, times)
    _r, _v, J_r, J_v = ins_indicated_nominal_many(nom.at_many(times))
    want = np.linalg.pinv(np.concatenate([J_r, J_v], axis=1))
    assert np.array_equal(got, want)


def test_tables_start_anew_beyond_their_capacity_with_the_same_values(fighter):
    _problem, pr = fighter
    times = [float(t) for t in pr.schedule.times_in(10.0, 7000.0)]
    full = ChannelGeometry(pr.gps)
    small = ChannelGeometry(pr.gps)
    small.CAPACITY = 100
    rows_full = full.rows_of(times, pr.schedule)
    rows_small = small.rows_of(times, pr.schedule)  # one walk: past its capacity, still valid
    assert len(small.index) > small.CAPACITY
    for a, b in zip(full.tables(), small.tables(), strict=True):
        assert np.array_equal(a[rows_full], b[rows_small], equal_nan=True)
    again = small.rows_of(times[:50], pr.schedule)  # past the capacity: the tables start anew
    assert len(small.index) <= 2 * small.PREFETCH
    for a, b in zip(full.tables(), small.tables(), strict=True):
        assert np.array_equal(a[rows_full[:50]], b[again], equal_nan=True)
