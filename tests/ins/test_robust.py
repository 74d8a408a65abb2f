"""Robust gating of the filters' GNSS updates (navsofe.ins.robust) on a synthetic run with outliers."""

import numpy as np
import pytest
from synthetic_runs import ground_run, horizontal_error, settings

from navsofe.ins.pipeline import ProcessInput, process
from navsofe.ins.robust import innovation_exclusion
from navsofe.ins.settings import GnssSettings

SEGMENTS = [{"type": "hold", "duration": 12.0}, {"type": "accelerate", "to_speed": 8.0, "rate": 1.0},
            {"type": "straight", "duration": 20.0}]


def test_innovation_exclusion_finds_the_outlier():
    rng = np.random.default_rng(0)
    S = np.diag(rng.uniform(0.5, 2.0, 8))
    nu = rng.normal(size=8) * np.sqrt(np.diag(S))
    assert innovation_exclusion(nu, S).all()
    nu[3] += 40.0
    keep = innovation_exclusion(nu, S)
    assert not keep[3] and keep.sum() == 7


@pytest.fixture(scope="module")
def outliers():
    truth, data = ground_run(SEGMENTS, sd=0.05)
    fx = data.fixes.copy(deep=True)
    lat = fx["lat"].values.copy()
    bad = [20, 25, 30]
    lat[bad] += 15.0 / 6.37e6  # 15 m north jumps at three epochs (300 sigma)
    fx["lat"] = ("time", lat)
    return truth, ProcessInput(data.imu, fx), bad


@pytest.mark.parametrize("gating", ["fde", "huber"])
def test_outlying_fixes_are_excluded_or_damped(outliers, gating):
    truth, data, bad = outliers
    plain = process(data, settings()).solution
    rob = process(data, settings(gnss=GnssSettings(gating=gating))).solution
    e0, e1 = horizontal_error(truth, plain, ""), horizontal_error(truth, rob, "")
    assert e0.max() > 5.0  # the plain filter follows the jumps
    assert e1.max() < (0.5 if gating == "fde" else 0.3 * e0.max())
    if gating == "fde":
        m = (rob["innov_kind"].values == "gnss_pos") & (rob["innov_accepted"].values == 0)
        assert m.sum() >= len(bad)
