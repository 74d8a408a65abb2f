"""Which covariance path runs: the named choice, what the result records, the refusals, and the
count of non-positive innovation variances (warned and recorded on every path)."""

import copy
import subprocess
import sys
import warnings

import numpy as np
import pytest

import navsofe
from navsofe.errors import UserError
from navsofe.estimation import _kernels
from navsofe.estimation.covariance import (
    NonPositiveInnovationWarning,
    _run_covariance,
    choose_path,
    run_covariance,
)
from navsofe.estimation.montecarlo import run_block
from navsofe.estimation.problem import FilterDesign, Problem
from navsofe.estimation.system import Schedule, State, StateSpace, System
from navsofe.models.base import LinearMeasurement, LinearTimeInvariant
from navsofe.scenarios.loader import build_scenario

needs_numba = pytest.mark.skipif(not _kernels.HAVE_NUMBA, reason="NAVSOFE_NO_NUMBA=1: no compiled paths")


def _problem(update="ud", path="auto", r=0.5, matched=True):
    """Position/velocity random walk with a position measurement every 2 s."""
    states = StateSpace([State("pos", "m"), State("vel", "m/s")])
    F = np.array([[0.0, 1.0], [0.0, 0.0]])
    Q = np.diag([0.0, 1e-2])
    dyn = LinearTimeInvariant(states, F, Q, np.diag([4.0, 1.0]))
    system = System(dyn, [LinearMeasurement("p", np.array([[1.0, 0.0]]), r, Schedule(period=2.0))])
    design = FilterDesign(system, np.eye(2), matched=matched, update=update, path=path)
    return Problem(system, design, 0.0, 40.0, 1.0, 4.0, name="pv")


@needs_numba
@pytest.mark.parametrize(("update", "expected"), [("ud", "ud-carried"), ("joseph", "covariance-form")])
def test_auto_runs_the_compiled_path_of_the_update(update, expected):
    prob = _problem(update)
    assert choose_path(prob) == expected
    res = run_covariance(prob)
    assert res.path == expected and res.handover_time is None and res.nonpositive_innovations == 0
    explicit = copy.deepcopy(prob)
    explicit.filter.path = expected
    assert np.array_equal(run_covariance(explicit).sigma_filter, res.sigma_filter)


def test_auto_runs_the_event_loop_for_a_mismatched_joseph_filter_or_a_restart_run():
    assert choose_path(_problem(matched=False)) == ("ud-carried" if _kernels.HAVE_NUMBA else "event-loop")
    assert choose_path(_problem("joseph", matched=False)) == "event-loop"
    prob = _problem()
    prob.keep_truth = True
    assert choose_path(prob) == "event-loop"
    assert run_covariance(prob).path == "event-loop"


def test_the_event_loop_is_a_public_choice_and_agrees():
    prob = _problem(path="event-loop")
    res = run_covariance(prob)
    assert res.path == "event-loop" and res.form == "event loop"
    ref = _run_covariance(_problem(), path="event-loop")
    assert np.array_equal(res.sigma_filter, ref.sigma_filter)
    assert np.allclose(run_covariance(_problem()).sigma_filter, res.sigma_filter, rtol=1e-12)


@pytest.mark.parametrize(("kw", "message"), [
    ({"update": "joseph", "path": "ud-carried"}, "runs update = 'ud'"),
    ({"update": "ud", "path": "covariance-form"}, "runs update = 'joseph'"),
    ({"update": "joseph", "path": "covariance-form", "matched": False}, "needs a matched filter"),
    ({"path": "fast"}, "filter path must be one of"),
])
def test_a_path_that_cannot_run_is_refused(kw, message):
    with pytest.raises(UserError, match=message):
        run_covariance(_problem(**kw))


def test_a_compiled_path_cannot_keep_the_truth_covariance():
    prob = _problem(path="ud-carried")
    prob.keep_truth = True
    with pytest.raises(UserError, match="restart"):
        run_covariance(prob)


def test_monte_carlo_refuses_a_compiled_path():
    prob = _problem(path="ud-carried")
    with pytest.raises(UserError, match="not a Monte Carlo path"):
        run_block(prob, 1, range(2))
    run_block(_problem(path="event-loop"), 1, range(2))  # the event loop is


@pytest.mark.parametrize("path", ["ud-carried", "covariance-form", "event-loop"])
def test_non_positive_innovation_variances_are_warned_and_counted(path):
    """R = -10 m^2 against a 4 m^2 position variance: h P h^T + r < 0 at the first update."""
    if path != "event-loop" and not _kernels.HAVE_NUMBA:
        pytest.skip("no compiled paths")
    update = "joseph" if path == "covariance-form" else "ud"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run_covariance(_problem(update, path, r=-10.0))
    assert res.path == path
    assert res.nonpositive_innovations >= 1
    hits = [w for w in caught if issubclass(w.category, NonPositiveInnovationWarning)]
    assert len(hits) == 1 and "non-positive innovation variance" in str(hits[0].message)


def test_a_sound_run_warns_nothing():
    with warnings.catch_warnings():
        warnings.simplefilter("error", NonPositiveInnovationWarning)
        assert run_covariance(_problem()).nonpositive_innovations == 0


SPEC = {
    "scenario": {"name": "paths"},
    "time": {"duration": "60 s", "step": "1 s", "output_interval": "10 s"},
    "truth": {"model": "lti", "options": {"states": [
        {"name": "pos", "unit": "m", "sigma0": "5 m"},
        {"name": "vel", "unit": "m/s", "kind": "random_walk", "q": "0.01 m^2/s^3", "sigma0": "1 m/s"}],
        "F": {"pos": {"vel": 1.0}}}},
    "measurements": [{"name": "p", "type": "state", "period": "2 s", "states": "pos", "R": "2 m^2"}],
}


def test_the_dataset_records_the_path_and_the_count():
    spec = copy.deepcopy(SPEC)
    spec["filter"] = {"path": "event-loop"}
    ds = navsofe.run(build_scenario(spec), mode="covariance", progress=False)
    assert ds.attrs["filter_path"] == "event-loop"
    assert ds.attrs["covariance_path"] == "event-loop"
    assert ds.attrs["nonpositive_innovations"] == 0
    assert "covariance_handover_s" not in ds.attrs
    ds = navsofe.run(build_scenario(SPEC), mode="covariance", progress=False)
    assert ds.attrs["filter_path"] == "auto"
    assert ds.attrs["covariance_path"] == ("ud-carried" if _kernels.HAVE_NUMBA else "event-loop")


@needs_numba
def test_a_hand_over_is_recorded():
    """The 10 h static LN-93 run hands over (tests/estimation/test_compiled_covariance.py)."""
    sc = navsofe.load_scenario("ln93-static-nav")
    res = run_covariance(sc.problem())
    assert res.path == "ud-carried"
    assert res.handover_time is not None and f"until t = {res.handover_time:.9g} s" in res.form


def test_a_bad_path_in_a_scenario_file_is_one_line(tmp_path):
    spec = copy.deepcopy(SPEC)
    spec["filter"] = {"path": "quick"}
    with pytest.raises(UserError, match=r"path.*expected 'auto', 'ud-carried'"):
        build_scenario(spec)
    toml = tmp_path / "s.toml"
    toml.write_text('[scenario]\nname = "t"\n[time]\nduration = "10 s"\n[truth]\nmodel = "demo_vehicle"\n'
                    '[filter]\nupdate = "joseph"\npath = "ud-carried"\n')
    out = subprocess.run([sys.executable, "-m", "navsofe.cli.main", "run", str(toml), "--mode", "covariance",
                          "--no-progress", "--out", str(tmp_path / "o.nc")], capture_output=True, text=True)
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and "runs update = 'ud'" in out.stderr
