"""Vectorised F/Qc entries (entries_at) of the cascade's INS filter models equal their
matrices(t): the reduced LN-93 filter (models.generic.ReducedFilter, with Q scaled and added)
and its Markov-augmented form (models.cascade.AugmentedMarkov)."""

from __future__ import annotations

import numpy as np

from navsofe.models.cascade import AugmentedMarkov
from navsofe.models.generic import ReducedFilter
from navsofe.models.ln93 import build


def test_reduced_and_augmented_entries_equal_their_matrices():
    truth = build(None, {"latitude_deg": 45})
    n = len(truth.states)
    keep = np.arange(0, n, 2)
    q_add = np.zeros(len(keep))
    q_add[[0, 3]] = [1e-8, 2e-6]  # one where Qc has a diagonal entry, one where it may not
    red = ReducedFilter(truth, keep, q_scale=np.linspace(1.0, 2.0, len(keep)), q_add=q_add)
    aug = AugmentedMarkov(red, [("p", "m", 300.0, 4.0), ("v", "m/s", 100.0, 0.1)])
    times = np.array([0.5, 700.25, 1800.0])
    for model in (red, aug):
        e = model.entries_at(times)
        for i, t in enumerate(times):
            F, Q = model.matrices(float(t))
            F2, Q2 = e.dense(i, len(model.states))
            assert np.array_equal(F, F2) and np.array_equal(Q, Q2)


def test_nominal_ecef_many_equals_ecef_on_a_flight():
    """The vectorised nominal (the geometry prefetch and the receiver's forcing use it) gives
    the bits of the per-time one."""
    import navsofe
    from navsofe.scenarios.cascade import build_chain

    rcv = build_chain(navsofe.load_scenario("gps-ins-cascaded-fighter")).first.filter.system.dynamics
    times = np.array([0.0, 545.5, 1234.0, 3000.25, 7679.0])
    nom = rcv.nominal
    nom._ecef_cache.clear()
    one = [nom.ecef(t) for t in times]  # per time, fresh
    states = [rcv.nominal_state(t) for t in times]
    nom._ecef_cache.clear()
    r, v = nom.ecef_many(times)  # computed anew, vectorised
    nom._ecef_cache.clear()
    S = rcv.nominal_states(times)
    for k in range(len(times)):
        assert np.array_equal(r[k], one[k][0]) and np.array_equal(v[k], one[k][1])
        assert np.array_equal(S[k], states[k])
