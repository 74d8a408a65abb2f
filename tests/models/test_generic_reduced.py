"""The reduced and combination filters' vectorised entries_at and cached Qc (models/generic.py,
models/combination.py) equal their matrices() at every time, and their measurements are
constant exactly when H E(t) cannot change."""

from __future__ import annotations

import numpy as np
import pytest

from navsofe.estimation.system import Dynamics
from navsofe.scenarios.loader import load_scenario


@pytest.mark.parametrize("name", ["gps-ins-fighter-compact"])  # its ReducedFilter base too
def test_entries_at_equals_matrices(name):
    fd = load_scenario(name).problem().filter.system.dynamics
    times = np.array([0.0, 700.0, 1500.5, 3000.0])
    fast, ref = fd.entries_at(times), Dynamics.entries_at(fd, times)
    n = len(fd.states)
    for i, t in enumerate(times):
        F, Q = fd.matrices(float(t))
        Fa, Qa = fast.dense(i, n)
        Fb, Qb = ref.dense(i, n)
        np.testing.assert_array_equal(Fa, Fb)
        np.testing.assert_array_equal(Qa, Qb)
        np.testing.assert_array_equal(F, Fb)
        np.testing.assert_array_equal(Q, Qb)


def test_constant_measurements_have_constant_rows():
    p = load_scenario("gps-ins-static-reduced-los").problem()
    for m in p.filter.system.measurements:
        H0, H1 = m.jacobian(None, 10.0), m.jacobian(None, 1500.0)
        if m.constant:
            np.testing.assert_array_equal(H0, H1)
    assert [m.constant for m in p.filter.system.measurements] == [True, True, False, False, True]
