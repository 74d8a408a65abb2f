"""The GPS measurements' rows of many epochs at once (``jacobians_at``, vectorised over time)
against ``jacobian(None, t)`` epoch by epoch: pseudorange and delta-range of the fighter
(moving, a satellite change), of receivers with SA, a flicker clock and channel biases (the
extra unit columns), the delta-range's difference model and the elevation-mapped states (both
served epoch by epoch), and the cascade receiver's true and modelled rows (a batched
pseudo-inverse) and noise diagonals."""

from __future__ import annotations

import numpy as np
import pytest

import navsofe
from navsofe.models.gps.geometry import ins_indicated_nominal, ins_indicated_nominal_many
from navsofe.scenarios.cascade import build_chain


def _times(m, t0, t1):
    return [float(t) for t in m.schedule.times_in(t0, t1) if m.components(float(t))]


def _same(batch, single):
    assert len(batch) == len(single)
    for a, b in zip(batch, single, strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(b))))


@pytest.mark.parametrize("name, span", [("gps-ins-static-sa", (0.0, 300.0)),
                                        ("gps-ins-static-clock-tcxo", (0.0, 120.0)),
                                        ("gps-ins-static-biasdrift", (850.0, 880.0)),
                                        ("gps-ins-static-iono-tropo", (0.0, 60.0))])
def test_rows_of_many_epochs_equal_the_rows_epoch_by_epoch(name, span):
    problem = navsofe.load_scenario(name).problem()
    seen = set()
    for m in problem.truth.measurements:
        if not hasattr(m, "jacobians_at"):
            continue
        times = _times(m, *span)
        _same(m.jacobians_at(times), [m._jacobian(None, t) for t in times])
        _same(m.diagonal_noise_at(times), [np.diagonal(m.noise(t)) for t in times])
        seen.add((type(m).__name__, m.batch_rows))
    assert {n for n, _b in seen} == {"Pseudorange", "DeltaRange"}
    if name == "gps-ins-static-iono-tropo":
        assert ("Pseudorange", False) in seen  # mapped states: epoch by epoch


def test_difference_delta_range_is_served_epoch_by_epoch():
    from navsofe.config import read_toml
    from navsofe.scenarios.loader import build_scenario, resolve_scenario_path

    spec = read_toml(resolve_scenario_path("gps-ins-static"))
    for m in spec["measurements"]:
        if m.get("type") == "delta_range":
            m["model"] = "difference"
    problem = build_scenario(spec, source="gps-ins-static").problem()
    (dr,) = [m for m in problem.truth.measurements if type(m).__name__ == "DeltaRange"]
    assert not dr.batch_rows and dr.padded_jacobians([10.0]) is None
    times = _times(dr, 0.0, 60.0)
    _same(dr.jacobians_at(times), [dr._jacobian(None, t) for t in times])


def test_receiver_rows_of_many_epochs_equal_the_rows_epoch_by_epoch():
    chain = build_chain(navsofe.load_scenario("gps-ins-cascaded-fighter"))
    p = chain.first
    for mt, mf in p.active_measurements():
        times = _times(mt, 500.0, 1000.0)  # the fighter moving; a satellite change at 862 s
        _same(mt.parent.jacobians_at(times), [mt.parent._jacobian(None, t) for t in times])
        for m in (mt, mf, mt.parent):
            single = [m.jacobian(None, t) for t in times]
            _same(m.jacobians_at(times), single)
            _same(m.diagonal_noise_at(times), [np.diagonal(m.noise(t)) for t in times])
            rows, counts = m.stacked_jacobians(times)
            _same([rows], [np.concatenate(single)])
            assert counts.tolist() == [len(h) for h in single]
            _same([m.stacked_noise(times)], [np.concatenate([np.diagonal(m.noise(t)) for t in times])])


def test_indicated_jacobians_of_many_rows():
    rows = np.array([[0.5, 0.1, 1000.0, 0.3, 200.0, -30.0, 5.0], [-1.2, 3.0, 10.0, -2.0, 0.0, 250.0, -10.0]])
    many = ins_indicated_nominal_many(rows)
    for k, row in enumerate(rows):
        for a, b in zip(many, ins_indicated_nominal(row), strict=True):
            np.testing.assert_allclose(a[k], b, rtol=1e-14, atol=1e-9)
