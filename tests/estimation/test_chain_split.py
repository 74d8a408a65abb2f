"""The split chain covariance (navsofe.estimation.chain_split) against the joint compiled chain
and the NumPy reference on every output: a small chain with both groups and a state of the
second filter in the first filter's group (Tr != 0), and a shortened
cascade (static, Markov INS design, a GPS outage and a satellite change). The split's kernels are
compiled at its first use (it is not the default path)."""

from __future__ import annotations

import numpy as np
import pytest
from tests.estimation.test_chain import _First
from tests.estimation.test_chain_fast import _spec

from navsofe._numba import HAVE_NUMBA
from navsofe.estimation.chain import (
    FilterChain,
    LinkedMeasurement,
    SecondFilter,
    run_chain_covariance,
)
from navsofe.estimation.problem import FilterDesign, Problem
from navsofe.estimation.system import Schedule, State, StateSpace, System
from navsofe.models.base import LinearMeasurement, LinearTimeInvariant
from navsofe.scenarios.cascade import build_chain
from navsofe.scenarios.loader import build_scenario


class _Second3(LinearTimeInvariant):
    def derived_outputs(self, t):
        return [("a", "m", np.array([1.0, 0.0, 0.0])), ("a_plus_m", "m", np.array([1.0, 0.0, 1.0]))]


#: split against joint, every output relative to its series' largest value (measured <= 2e-12
#: on the static cascades, <= 2.6e-10 on the fighter's: the receiver's mean clock-bias error)
RTOL_JOINT = 1e-9


def _series(r) -> dict:
    """Every output of a ChainResult as name -> series."""
    d = {"sigma_filter": r.sigma_filter, "residual_sigma": r.residual_sigma,
         "residual_sigma_true": r.residual_sigma_true}
    for j, n in enumerate(r.state_names):
        d[f"sigma_true[{n}]"], d[f"mean[{n}]"] = r.sigma_true[:, j], r.mean[:, j]
    for k, (_u, s, f) in r.derived.items():
        d[f"sigma_{k}"], d[f"sigma_filter_{k}"], d[f"mean_{k}"] = s, f, r.derived_mean[k]
    for k, (_u, s, f, m) in r.first_derived.items():
        d[f"receiver_sigma_{k}"], d[f"receiver_sigma_filter_{k}"], d[f"receiver_mean_{k}"] = s, f, m
    return d


def _agree(a, b, rtol):
    sa, sb = _series(a), _series(b)
    assert set(sa) == set(sb) and a.scalar_components == b.scalar_components
    for k, x in sa.items():
        x, y = np.asarray(x, float), np.asarray(sb[k], float)
        assert x.shape == y.shape and np.array_equal(np.isnan(x), np.isnan(y)), k
        ok = ~np.isnan(x)
        if ok.any():
            err = np.max(np.abs(x[ok] - y[ok]), initial=0.0)
            assert err <= rtol * np.max(np.abs(x[ok])) + 1e-300, (k, err)


def _split_chain(t_end=120.0):
    """Truth [p, v, c] seen by the first filter and an independent block [a, b]; the second
    filter estimates a, b and the first filter's position output error (m: Tr != 0, the first
    filter's group); its measurements: a - x1_p (R from the first filter's covariance: rows on
    both groups) and b (on the second group only)."""
    Ft = np.zeros((5, 5))
    Ft[:3, :3] = [[0, 1, 0], [0, -0.01, 0], [0, 0, -0.05]]
    Ft[3:, 3:] = [[-0.02, 1.0], [0, -0.1]]
    Qt = np.diag([0.0, 0.02, 0.5, 1e-3, 0.02])
    truth = System(LinearTimeInvariant(StateSpace([State(n, "m") for n in "pvcab"], "t"), Ft, Qt,
                                       np.diag([4.0, 0.04, 5.0, 2.0, 0.1])),
                   [LinearMeasurement("z1", np.array([[1.0, 0, 1, 0, 0]]), 1.0, Schedule(period=1.0))])
    f1 = System(_First(StateSpace([State("p", "m"), State("v", "m/s")], "r"), np.array([[0, 1], [0, 0.0]]),
                       np.diag([0.0, 0.04]), np.diag([9.0, 0.1])),
                [LinearMeasurement("z1", np.array([[1.0, 0]]), 1.0, Schedule(period=1.0))])
    prob = Problem(truth, FilterDesign(f1, np.array([[1.0, 0, 0, 0, 0], [0, 1, 0, 0, 0]])), 0.0, t_end, 1.0, 10.0)
    la = LinkedMeasurement("out", Schedule(period=5.0), lambda t: ["p"],
                           lambda t: (np.array([[0, 0, 0, 1.0, 0]]), np.array([[-1.0, 0]]), np.array([[0.01]])),
                           lambda t, p1: (np.array([[1.0, 0, -1.0]]), np.array([[p1[0, 0] + 0.01]])))
    lb = LinkedMeasurement("aux", Schedule(period=2.0, start=1.0), lambda t: ["b"],
                           lambda t: (np.array([[0, 0, 0, 0, 1.0]]), np.zeros((1, 2)), np.array([[0.1]])),
                           lambda t, p1: (np.array([[0, 1.0, 0]]), np.array([[0.1]])))
    F2 = np.array([[-0.02, 1.0, 0], [0, -0.1, 0], [0, 0, -1 / 30.0]])
    Tx = np.zeros((3, 5))
    Tx[0, 3] = Tx[1, 4] = 1.0
    Tx[2, 0] = -1.0
    Tr = np.array([[0.0, 0], [0, 0], [1, 0]])
    sec = SecondFilter(_Second3(StateSpace([State(n, "m") for n in ("ia", "ib", "m")], "i"), F2,
                               np.diag([1e-3, 0.02, 0.1]), np.diag([4.0, 0.2, 2.0])), Tx, Tr, [la, lb])
    return FilterChain(prob, sec)


def test_small_chain_splits_and_equals_the_joint_and_the_reference():
    from navsofe.estimation.chain import _Chain
    from navsofe.estimation.chain_fast import _FirstRows
    from navsofe.estimation.chain_split import split_layout

    chain = _split_chain()
    c = _Chain(chain)
    lay = split_layout(c, _FirstRows(c))
    names = np.array(chain.first.truth.dynamics.states.names)[c.prep.st.order]
    assert sorted(names[lay.xF]) == ["t.c", "t.p", "t.v"] and sorted(names[lay.xL]) == ["t.a", "t.b"]
    assert len(lay.e2F) == 1 and len(lay.e2L) == 2  # the output-error state goes with the first filter
    split = run_chain_covariance(chain, path="split")
    assert "split" in split.form
    _agree(run_chain_covariance(chain, path="compiled"), split, 1e-12)
    _agree(run_chain_covariance(chain, path="reference"), split, 1e-12)


def _cascade(name, align, nav, outage=None):
    spec = _spec(name, align, nav)
    if outage is not None:
        for m in spec["measurements"]:
            if "outages" in m:
                m["outages"] = [outage]
        spec["cascade"]["ins"]["outages"] = [outage]
    return build_chain(build_scenario(spec, source=name))


def test_cascades_split_equal_the_joint_chain():
    # the outage run of tests/estimation/test_chain_fast.py (there: against the reference; the
    # shortened fighter of that file, measured: 2.6e-10, the receiver's mean clock-bias error);
    # without numba (both paths plain Python, ~30 ms a step) a 40 s static cascade, one INS update
    chains = ((_cascade("gps-ins-cascaded-static-outage", "180 s", "720 s", ["600 s", "660 s"]),)
              if HAVE_NUMBA else (_cascade("gps-ins-cascaded-static", "30 s", "10 s"),))
    for chain in chains:
        split = run_chain_covariance(chain, path="split")
        assert "split" in split.form
        _agree(run_chain_covariance(chain, path="compiled"), split, RTOL_JOINT)


def test_no_split_without_a_second_group():
    from tests.estimation.test_chain import _chain

    res = run_chain_covariance(_chain(20.0), path="split")  # every truth state reaches the first filter
    assert "split" not in res.form


@pytest.mark.skipif(not HAVE_NUMBA, reason="the planned windows exist on the compiled path only (chain_fast._plans: no numba, the step-by-step path)")
def test_affine_window_equals_every_step_discretised():
    # a vehicle at rest: only the LN-93 trend columns of F_cd move (as t) along a window of the
    # static cascade's truth and INS filter; two discretisations give all 64 steps
    from navsofe.estimation.batch_discretize import blocks_from_entries, discretize_blocks
    from navsofe.estimation.chain import _Chain
    from navsofe.estimation.chain_fast import _affine_quiet, _plans, _step_plan

    c = _Chain(_cascade("gps-ins-cascaded-static", "120 s", "300 s"))
    planned = [p for p in _plans(c, _step_plan(c)) if p is not None]
    assert len(planned) == 2  # the truth and the INS filter
    for p in planned:
        steps = p.plan[100:164]
        h = np.ascontiguousarray(steps[:, 1])
        blocks = blocks_from_entries(p.dynamics.entries_at(steps[:, 0] + 0.5 * h), p.structure)
        fast, ref = _affine_quiet(*blocks, h), discretize_blocks(*blocks, h)
        assert fast is not None and np.any(ref.phi_cd[0] != ref.phi_cd[-1])
        for name in ("phi_cc", "phi_cd", "lam", "qd_cc", "qd_cd", "qd_dd"):
            a, b = getattr(fast, name), getattr(ref, name)
            assert np.max(np.abs(a - b)) <= 1e-13 * np.max(np.abs(b)), name
