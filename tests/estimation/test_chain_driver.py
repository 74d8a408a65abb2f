"""The compiled chain's time line run by segments (navsofe.estimation.chain_driver) against the
same chain step by step from Python (chain_fast.run_steps), on every output, and the INS
filter's declared R (ReceiverOutput.noise_form) against its callback (filter_noise)."""

from __future__ import annotations

import numpy as np
import pytest
from tests.estimation.test_chain_fast import _close, _spec

from navsofe._numba import HAVE_NUMBA
from navsofe.estimation.chain import _Chain
from navsofe.estimation.chain_fast import run_fast
from navsofe.estimation.problem import blas_single_thread
from navsofe.scenarios.cascade import build_chain
from navsofe.scenarios.loader import build_scenario

#: every output of the two runs, relative to each series' largest value (measured <= 2e-13 on
#: these reduced runs; the full shipped runs: <= 2.8e-13, and 7e-12 on a velocity sigma of
#: gps-ins-cascaded-fighter-outage, the round-off of the whitening amplified by the clock prior)
RTOL = 1e-11


def _chain(name, align, nav, **ins):
    spec = _spec(name, align, nav)
    spec["cascade"]["ins"].update(ins)
    return build_chain(build_scenario(spec, source=name))


def _both(chain, progress=None):
    with blas_single_thread():
        seg = run_fast(_Chain(chain), progress)
        ref = run_fast(_Chain(chain), None, steps=True)
    return ref, seg


def _equal(ref, seg):
    assert ref.scalar_components == seg.scalar_components and ref.scalar_types == seg.scalar_types
    np.testing.assert_array_equal(ref.scalar_times, seg.scalar_times)
    assert ref.nonpositive_innovations == seg.nonpositive_innovations
    for k in ("sigma_filter", "sigma_true", "mean"):
        for j in range(ref.sigma_true.shape[1]):
            _close(getattr(ref, k)[:, j], getattr(seg, k)[:, j], RTOL, f"{k}[{ref.state_names[j]}]")
    for k in ("residual_sigma", "residual_sigma_true"):
        _close(getattr(ref, k), getattr(seg, k), RTOL, k)
    assert list(ref.derived) == list(seg.derived) and list(ref.first_derived) == list(seg.first_derived)
    for name, (_u, s, f) in ref.derived.items():
        _close(s, seg.derived[name][1], RTOL, f"sigma_{name}")
        _close(f, seg.derived[name][2], RTOL, f"sigma_filter_{name}")
        _close(ref.derived_mean[name], seg.derived_mean[name], RTOL, f"mean_{name}")
    for name, v in ref.first_derived.items():
        for i in (1, 2, 3):
            _close(v[i], seg.first_derived[name][i], RTOL, f"receiver_{i}_{name}")


def test_small_chain_segments():
    """Measurements whose R only their callback gives (Python between the segments), a step plan
    without discretisation windows (time-invariant models: one table per step length)."""
    from tests.estimation.test_chain import _chain as small

    from navsofe.estimation.chain_driver import step_plan
    from navsofe.estimation.chain_fast import _step_plan

    calls = []
    ref, seg = _both(small(), calls.append)
    _equal(ref, seg)
    assert calls[-1] == ref.times[-1]
    c = _Chain(small())
    plan, counts = step_plan(c)
    assert plan == [list(s) for s in _step_plan(c)] and int(counts.sum()) == len(plan)  # the same numbers


#: the kernels as plain Python on the 115-state truth take minutes (the small chain runs there)
needs_numba = pytest.mark.skipif(
    not HAVE_NUMBA, reason="NAVSOFE_NO_NUMBA=1: the 115-state cascades' kernels as plain Python take minutes; "
                           "test_small_chain_segments runs the same driver there")


@needs_numba
@pytest.mark.parametrize("name, align, nav, ins", [
    ("gps-ins-cascaded-fighter", "120 s", "480 s", {}),  # moving: the windows vary, the nominal forcing on
    ("gps-ins-cascaded-static-1s", "120 s", "200 s", {}),
    ("gps-ins-cascaded-static-markov", "120 s", "200 s", {}),
    ("gps-ins-cascaded-static", "120 s", "200 s", {"R": "fixed"}),  # a diagonal R: rows not whitened
])
def test_segments_equal_the_step_by_step_loop(name, align, nav, ins):
    calls = []
    ref, seg = _both(_chain(name, align, nav, **ins), calls.append)
    _equal(ref, seg)
    assert calls and calls[-1] == ref.times[-1] and calls == sorted(calls)


@needs_numba
def test_outage_and_satellite_change_segments():
    spec = _spec("gps-ins-cascaded-static-outage", "180 s", "720 s")  # a satellite change at 862 s
    for m in spec["measurements"]:
        if "outages" in m:
            m["outages"] = [["600 s", "660 s"]]
    spec["cascade"]["ins"]["outages"] = [["600 s", "660 s"]]
    chain = build_chain(build_scenario(spec, source="gps-ins-cascaded-static-outage"))
    _equal(*_both(chain))


@pytest.mark.parametrize("mode", ["receiver", "fixed"])
def test_declared_noise_equals_the_callback(mode):
    chain = _chain("gps-ins-cascaded-static-inflated", "120 s", "60 s", R=mode)
    rng = np.random.default_rng(3)
    X = rng.standard_normal((8, 8))
    P = X @ X.T + np.diag(rng.uniform(1.0, 100.0, 8))
    done = 0
    for m in chain.second.measurements:
        if m.noise_form is None:
            continue
        times = m.schedule.times_in(chain.first.t0, chain.first.t_end)[:5].tolist()
        s, G, R0 = m.noise_form(times)
        for k, t in enumerate(times):
            Q = s * (G[k] @ P @ G[k].T)
            np.testing.assert_allclose(0.5 * (Q + Q.T) + R0[k], m.filter_noise(t, P), rtol=1e-14, atol=1e-300)
            done += 1
    assert done
