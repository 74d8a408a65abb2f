"""No quadratic work in the recorded-data path: a record twice as long costs about twice as much.

The whole path -- alignment, the filter with GNSS fixes, ZUPT and NHC, the smoother, the
solution Dataset and the evaluation against the reference -- runs on a synthetic ground run
and on one with twice the samples. Work is counted, not timed: every Python and C function
call (``sys.setprofile``), and the IMU samples read (``ImuData.work``: whole-record passes such
as the cumulative sums that ``static_mask`` once recomputed at every GNSS epoch count every
sample). Both must grow like the record, not like its square.
"""

import sys

import numpy as np
from synthetic_runs import ground_run, settings

from navsofe.analysis.evaluation import evaluate
from navsofe.ins.pipeline import process
from navsofe.ins.settings import ConstraintSettings, OutageSettings


def _work(straight: float) -> tuple[int, int, int]:
    """(IMU samples, function calls, IMU samples read) of one processed run."""
    segments = [{"type": "hold", "duration": 15.0}, {"type": "accelerate", "to_speed": 8.0, "rate": 1.0},
                {"type": "straight", "duration": straight}, {"type": "decelerate", "to_speed": 0.0, "rate": 1.0},
                {"type": "hold", "duration": 5.0}]
    truth, data = ground_run(segments, gnss_rate=5.0)
    s = settings(constraints=ConstraintSettings(nhc=True, zupt=True),
                 outages=OutageSettings(enabled=True, start=20.0, duration=5.0, period=15.0, stop_before_end=10.0))
    calls = 0

    def count(frame, event, arg):
        nonlocal calls
        if event in ("call", "c_call"):
            calls += 1

    sys.setprofile(count)
    try:
        res = process(data, s)
        ref = res.reference
        evaluate(res.solution, ref["t"], ref["lat"], ref["lon"], ref["alt"], np.zeros(3), res.outages, "_smoothed")
    finally:
        sys.setprofile(None)
    return data.imu.sizes["sample"], calls, res.engine.imu.work


def test_twice_the_record_is_about_twice_the_work():
    _work(20.0)  # first-call costs (lazy imports, compiled kernels from the cache) are not the run's work
    n1, calls1, read1 = _work(20.0)
    n2, calls2, read2 = _work(76.0)
    growth = n2 / n1
    assert 1.8 < growth < 2.2
    # fixed costs (imports inside the run, alignment) make the growth a little smaller, never larger
    assert calls2 / calls1 < 1.15 * growth, (calls1, calls2)
    assert read2 / read1 < 1.15 * growth, (read1, read2)
    assert read2 / n2 < 20  # a bounded number of reads per sample
