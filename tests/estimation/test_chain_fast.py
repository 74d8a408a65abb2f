"""The compiled chain covariance (navsofe.estimation.chain_fast) against the NumPy reference
path on every output: a small chain, a shortened fighter cascade (the vehicle moving, the
receiver's nominal forcing on), and a shortened static cascade with a GPS outage and a
satellite change (channel resets in the truth), Markov INS design."""

from __future__ import annotations

import numpy as np
import pytest

from navsofe._numba import HAVE_NUMBA
from navsofe.config import read_toml
from navsofe.estimation.chain import run_chain_covariance
from navsofe.scenarios.cascade import build_chain
from navsofe.scenarios.loader import build_scenario, resolve_scenario_path

#: the INS filter's navigation outputs (derived sigma_* / sigma_filter_* / mean_*), its own
#: sigmas and residual sigmas: relative to the largest value of each series (measured <= 3e-9)
RTOL_INS = 1e-7
#: the receiver's outputs (receiver_*) and the true sigmas of states tied to them (the Markov
#: states of its output errors): the truth's clock-bias prior (sigma 9.1e6 m against a few
#: metres after the first updates) puts ~eps * 1e13 of round-off into the joint covariance, and
#: the two paths, which order the same products differently, differ by up to 1.0e-5 relative
#: (measured on the outage case; the receiver's own covariance agrees to 1e-12)
RTOL_RECEIVER = 5e-5


def _close(a, b, rtol, what):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, what
    assert np.array_equal(np.isnan(a), np.isnan(b)), what
    ok = ~np.isnan(a)
    if not ok.any():
        return
    scale = np.max(np.abs(a[ok]))
    err = np.max(np.abs(a[ok] - b[ok]))
    assert err <= rtol * scale + 1e-300, (what, err / max(scale, 1e-300))


def _compare(chain, rtol_ins=RTOL_INS, rtol_rcv=RTOL_RECEIVER, path="auto"):
    """The reference path against ``path`` ("auto": the compiled path when numba is there; the
    no-numba CI leg runs the compiled steps as plain NumPy on the small chain only)."""
    ref = run_chain_covariance(chain, path="reference")
    fast = run_chain_covariance(chain, path=path)
    for k in ("sigma_filter", "residual_sigma", "residual_sigma_true"):
        _close(getattr(ref, k), getattr(fast, k), rtol_ins, k)
    for k in ("sigma_true", "mean"):  # per state, Markov states included
        for j in range(ref.sigma_true.shape[1]):
            _close(getattr(ref, k)[:, j], getattr(fast, k)[:, j], rtol_rcv, f"{k}[{ref.state_names[j]}]")
    assert ref.scalar_components == fast.scalar_components
    assert set(ref.derived) == set(fast.derived) and set(ref.first_derived) == set(fast.first_derived)
    for name, (_u, s, f) in ref.derived.items():
        _close(s, fast.derived[name][1], rtol_ins, f"sigma_{name}")
        _close(f, fast.derived[name][2], rtol_ins, f"sigma_filter_{name}")
        _close(ref.derived_mean[name], fast.derived_mean[name], rtol_ins, f"mean_{name}")
    for name, (_u, s, f, m) in ref.first_derived.items():
        for i, (x, what) in enumerate(((s, "sigma"), (f, "sigma_filter"), (m, "mean")), start=1):
            _close(x, fast.first_derived[name][i], rtol_rcv, f"receiver_{what}_{name}")
    return ref, fast


#: the windowed driver against the step-by-step one (the same kernels, the same order of
#: operations: measured equal to the bit; a margin for BLAS paths)
RTOL_STEPWISE = 1e-12


def _equals_stepwise(chain, fast):
    """The windowed compiled driver (``fast``, from run_chain_covariance) equals the step-by-step
    compiled driver (:func:`~navsofe.estimation.chain_fast.run_stepwise`) on every output."""
    from navsofe.estimation.chain import _Chain
    from navsofe.estimation.chain_fast import run_stepwise
    from navsofe.estimation.problem import blas_single_thread

    with blas_single_thread():
        ref = run_stepwise(_Chain(chain), None)
    r = RTOL_STEPWISE
    for k in ("sigma_true", "sigma_filter", "mean", "residual_sigma", "residual_sigma_true"):
        _close(getattr(ref, k), getattr(fast, k), r, k)
    for name, (_u, s, f) in ref.derived.items():
        _close(s, fast.derived[name][1], r, f"sigma_{name}")
        _close(f, fast.derived[name][2], r, f"sigma_filter_{name}")
    for name, (_u, s, f, m) in ref.first_derived.items():
        for i, (x, what) in enumerate(((s, "sigma"), (f, "sigma_filter"), (m, "mean")), start=1):
            _close(x, fast.first_derived[name][i], r, f"receiver_{what}_{name}")


def test_small_chain_equals_the_reference():
    from tests.estimation.test_chain import _chain

    _compare(_chain(), 1e-12, 1e-12, path="compiled")


def _spec(name, align, nav):
    spec = read_toml(resolve_scenario_path(name))
    spec["stages"][0]["duration"] = align
    spec["stages"][1]["duration"] = nav
    spec["cascade"]["ins"]["start"] = align
    return spec


def test_fighter_cascade_equals_the_reference():
    # the fighter starts moving at about 540 s: 120 s alignment, then 540 s
    spec = _spec("gps-ins-cascaded-fighter", "120 s", "540 s")
    chain = build_chain(build_scenario(spec, source="gps-ins-cascaded-fighter"))
    ref, fast = _compare(chain)
    assert np.max(np.abs(ref.first_derived["east_error"][3])) > 0  # the receiver's motion lag is on
    if HAVE_NUMBA:
        _equals_stepwise(chain, fast)


def test_static_cascade_windows_equal_the_steps():
    # INS updates every 10 s: windows of ten receiver epochs between the Python events (without
    # numba both drivers run as NumPy: the small chain)
    from tests.estimation.test_chain import _chain

    chain = (build_chain(build_scenario(_spec("gps-ins-cascaded-static", "120 s", "300 s"),
                                        source="gps-ins-cascaded-static")) if HAVE_NUMBA else _chain())
    _equals_stepwise(chain, run_chain_covariance(chain, path="compiled"))


def test_outage_and_satellite_change_equal_the_reference():
    spec = _spec("gps-ins-cascaded-static-outage", "180 s", "720 s")  # satellite change at 862 s
    for m in spec["measurements"]:
        if "outages" in m:
            m["outages"] = [["600 s", "660 s"]]
    spec["cascade"]["ins"]["outages"] = [["600 s", "660 s"]]
    chain = build_chain(build_scenario(spec, source="gps-ins-cascaded-static-outage"))
    truth = chain.first.truth.dynamics
    assert any(truth.reset(t) for t in truth.reset_times() if 0 < t <= 900), "no satellite change in the run"
    ref, fast = _compare(chain)
    assert ("compiled" in fast.form) == HAVE_NUMBA and "compiled" not in ref.form
    _rows_table_equals_first_rows(chain)
    _second_rows_equal_second_rows(chain)
    if HAVE_NUMBA:
        _equals_stepwise(chain, fast)


def _second_rows_equal_second_rows(chain):
    """The INS filter's receiver-output rows of all epochs formed together (R per epoch) equal
    ``_Chain.second_rows`` epoch by epoch, at the receiver covariance of the run's start."""
    from navsofe.estimation.chain import _Chain
    from navsofe.estimation.chain_fast import _SecondRows

    c = _Chain(chain)
    table = _SecondRows(c)
    assert table.tab, "no batched second-filter rows"
    P1 = c.prep.filter_initial()
    for j, t in list(table.tab)[::7]:
        for a, b in zip(table.rows(j, t, P1), c.second_rows(j, t, P1)[:4], strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(b))))


def _rows_table_equals_first_rows(chain):
    """The first filter's rows of all epochs at once (vectorised over time) equal
    ``_Chain.first_rows`` epoch by epoch."""
    from navsofe.estimation.chain import _Chain
    from navsofe.estimation.chain_fast import _FirstRows

    c = _Chain(chain)
    table = _FirstRows(c)
    assert len(table.span) == sum(len(ev.updates) for _t, ev, _u in c.events if ev is not None)
    for i, t in table.span:
        for a, b in zip(table.rows(i, t), c.first_rows(i, t), strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(b))))


def test_unknown_path_is_refused():
    from tests.estimation.test_chain import _chain

    with pytest.raises(ValueError, match="path"):
        run_chain_covariance(_chain(20.0), path="fast")
