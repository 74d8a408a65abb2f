"""The chain's planned windows (navsofe.estimation.chain_fast._Planned) computed ahead in the
background thread equal those computed one window at a time, bit for bit: the cascaded
fighter's truth (block form) and its INS filter (a ReducedFilter of the LN-93 model, whose
entries are pure like its parent's: dense Phi, Qd), over 8 steps of the flight in windows of 4
(without numba, where the chain plans no windows, the shortened static cascade, cheaper to set up)."""

from __future__ import annotations

import numpy as np

from navsofe._numba import HAVE_NUMBA
from navsofe.estimation.chain import _Chain
from navsofe.estimation.chain_fast import _Planned


def test_windows_computed_ahead_are_the_same(monkeypatch):
    from tests.estimation.test_chain_kernels import _chain

    name, t0 = ("fighter", 600.0) if HAVE_NUMBA else ("static", 300.0)  # the fighter moves from about 540 s
    c = _Chain(_chain(name))
    truth = c.prep.problem.truth.dynamics
    assert truth.pure_entries and c.d2.pure_entries
    plan = np.array([(t, 1.0) for t in np.arange(t0, t0 + 8.0)])
    for dyn, st, dense in ((truth, c.prep.st, False), (c.d2, c.s2, True)):
        got = {}
        for env in ("1", "2"):
            monkeypatch.setenv("NAVSOFE_KERNEL_THREADS", env)
            pl = _Planned(dyn, st, plan, dense, window=4)
            items, ahead = [], 0
            for k in range(len(plan)):
                items.append(pl(k))
                ahead += pl._ahead is not None
            assert (ahead > 0) == (env == "2")
            got[env] = items
        for a, b in zip(got["1"], got["2"], strict=True):
            assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
