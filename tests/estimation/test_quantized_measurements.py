"""Quantised measurements in the Monte Carlo engine (seed §4.4.3: single-precision pseudoranges
made every residual a multiple of four): the residual is the stored measurement minus the
stored prediction, Q(z) − Q(ẑ), for every scalar of an epoch (the later ones with the
prediction corrected for the earlier updates)."""

from __future__ import annotations

import numpy as np

from navsofe.estimation.montecarlo import combine_blocks, run_block
from navsofe.estimation.problem import FilterDesign, Prepared, Problem
from navsofe.estimation.system import Schedule, State, StateSpace, System
from navsofe.models.base import LinearMeasurement, LinearTimeInvariant

OFFSET = 12345.678  # the large part of the stored value: the quantisation grid is not at 0


class Stored(LinearMeasurement):
    """z = H x + v stored on a grid of ``step`` (OFFSET + z rounded)."""

    def __init__(self, *a, step: float | None = None, **kw) -> None:
        super().__init__(*a, **kw)
        self.step = step

    @property
    def quantized(self) -> bool:
        return self.step is not None

    def quantize(self, values, t, j):
        return np.round((OFFSET + values) / self.step) * self.step - OFFSET


def _problem(step, linearization="nominal"):
    st = StateSpace([State("a", "m"), State("b", "m")])
    dyn = LinearTimeInvariant(st, np.array([[0.0, 1.0], [0.0, -0.1]]), np.diag([0.0, 0.5]), np.diag([100.0, 1.0]))
    meas = Stored("z", np.array([[1.0, 0.0], [1.0, 2.0]]), np.diag([4.0, 9.0]), Schedule(period=1.0), step=step)
    system = System(dyn, [meas])
    return Problem(system, FilterDesign(system, np.eye(2), matched=True, linearization=linearization), 0.0, 100.0, 1.0, 1.0)


def _residuals(step, linearization="nominal", runs=1):
    prob = _problem(step, linearization)
    prep = Prepared(prob)
    res = combine_blocks(prep, [run_block(prob, 3, range(runs), 0, prep)])
    return res.residual_mean


def test_residuals_are_multiples_of_the_step_for_every_scalar():
    for lin in ("nominal", "estimate"):
        r = _residuals(0.5, lin)
        assert len(r) == 200
        np.testing.assert_allclose(r / 0.5, np.round(r / 0.5), atol=1e-9)
        assert np.count_nonzero(np.round(r / 0.5)) > 150


def test_quantisation_noise_is_the_uniform_rounding_of_both_values():
    """Against the exact run (same seed, same noise): the first residual differs by the two
    rounding errors only; over the run the difference has the spread of two independent uniform
    roundings, sqrt(2 q^2/12), plus what the changed estimates feed back (small for q << sigma)."""
    exact = _residuals(None, runs=400)
    q = 0.5
    quant = _residuals(q, runs=400)
    d = quant - exact
    assert np.all(np.abs(d[:2]) <= q + 1e-12)
    assert not np.array_equal(d, 0.0)
    # one run: the residual difference of each scalar; with 400 runs the mean's spread shrinks by 20
    one = _residuals(q, runs=1) - _residuals(None, runs=1)
    assert 0.6 * np.sqrt(q**2 / 6) < one.std() < 1.6 * np.sqrt(q**2 / 6)
    assert abs(d.std()) < 3 * np.sqrt(q**2 / 6) / np.sqrt(400) + 0.05


def test_a_fine_step_changes_nothing_measurable():
    np.testing.assert_allclose(_residuals(1e-9), _residuals(None), atol=1e-8)
