"""Generic models: a composite's vectorised F/Qc equal its step-by-step matrices."""

import numpy as np

import navsofe


def test_composite_entries_at_equal_matrices():
    """gps-ins-fighter's truth (LN-93 + GPS error states, block-diagonal): entries_at from the
    parts' own, bit for bit equal to matrices(t) (what the engine discretises a window from)."""
    dyn = navsofe.load_scenario("gps-ins-fighter").truth.dynamics
    n = len(dyn.states)
    t = np.array([0.0, 0.5, 481.5, 3000.25, 7679.5])
    e = dyn.entries_at(t)
    for i, ti in enumerate(t):
        F, Q = dyn.matrices(float(ti))
        F2, Q2 = e.dense(i, n)
        assert np.array_equal(F, F2) and np.array_equal(Q, Q2), ti
