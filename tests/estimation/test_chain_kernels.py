"""The compiled chain steps (navsofe.estimation._chain_kernels) against the numbers the
compiled chain gave before they were restructured (main at f795b95, stored in
data/chain_f795b95.npz: ``python -m tests.estimation.test_chain_kernels`` wrote it there), on
shortened cascades: static, fighter (the vehicle moving), the Markov design and the outage
with a satellite change. Every output series agrees to 1e-12 of its largest value (the loops
sum the same products in the same order as before and skip exact zeros: equal bit for bit when
they landed; the tolerance leaves room for reordered sums elsewhere, 9e-14 since). Without numba the reference path (chain.py's NumPy loop) is held to the tolerances of
test_chain_fast instead, on the Markov case (test_chain_fast compares it on the others)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from navsofe._numba import HAVE_NUMBA
from navsofe.estimation.chain import run_chain_covariance

DATA = Path(__file__).parent / "data" / "chain_f795b95.npz"

#: (scenario, alignment, navigation, outage): shortened runs of the shipped cascades
CASES = {
    "static": ("gps-ins-cascaded-static", "120 s", "300 s", None),
    "fighter": ("gps-ins-cascaded-fighter", "120 s", "540 s", None),
    "markov": ("gps-ins-cascaded-static-markov", "120 s", "300 s", None),
    "outage": ("gps-ins-cascaded-static-outage", "180 s", "720 s", ["600 s", "660 s"]),  # satellite change at 862 s
}

#: the compiled path against the stored compiled numbers (relative to each series' largest value)
RTOL = 1e-12


def _chain(name: str):
    from tests.estimation.test_chain_split import _cascade

    return _cascade(*CASES[name])


def _series(res) -> dict[str, np.ndarray]:
    """Every output of a chain result as named arrays."""
    out = {k: np.asarray(getattr(res, k), float) for k in ("sigma_true", "sigma_filter", "mean", "residual_sigma",
                                                             "residual_sigma_true")}
    for name, (_u, s, f) in res.derived.items():
        out[f"sigma_{name}"], out[f"sigma_filter_{name}"] = s, f
        out[f"mean_{name}"] = res.derived_mean[name]
    for name, (_u, s, f, m) in res.first_derived.items():
        out[f"receiver_sigma_{name}"], out[f"receiver_sigma_filter_{name}"], out[f"receiver_mean_{name}"] = s, f, m
    return {k: np.asarray(v, float) for k, v in out.items()}


def _worst(a: np.ndarray, b: np.ndarray) -> float:
    """The largest difference of two series (per column for 2-D) over its largest value."""
    a2, b2 = np.atleast_2d(a.T).T, np.atleast_2d(b.T).T
    assert a2.shape == b2.shape and np.array_equal(np.isnan(a2), np.isnan(b2))
    worst = 0.0
    for j in range(a2.shape[1]):
        ok = ~np.isnan(a2[:, j])
        if ok.any():
            scale = np.max(np.abs(a2[ok, j]))
            err = np.max(np.abs(a2[ok, j] - b2[ok, j]))
            worst = max(worst, err / scale if scale > 0 else err)
    return worst


@pytest.mark.parametrize("name", list(CASES) if HAVE_NUMBA else ["markov"])  # the NumPy path: test_chain_fast's
def test_compiled_chain_equals_the_stored_compiled_numbers(name):
    stored = np.load(DATA)
    res = _series(run_chain_covariance(_chain(name), path="auto"))
    keys = sorted(k[len(name) + 1:] for k in stored.files if k.startswith(name + "/"))
    assert keys == sorted(res), name
    for k in keys:
        ins = not k.startswith("receiver_") and k not in ("sigma_true", "mean")
        rtol = RTOL if HAVE_NUMBA else (1e-7 if ins else 5e-5)  # the reference path: test_chain_fast's
        assert _worst(stored[f"{name}/{k}"], res[k]) <= rtol, (name, k, _worst(stored[f"{name}/{k}"], res[k]))


if __name__ == "__main__":  # write the stored numbers (the compiled path of the code at hand)
    arrays = {}
    for case in CASES:
        for key, v in _series(run_chain_covariance(_chain(case), path="compiled")).items():
            arrays[f"{case}/{key}"] = v
    np.savez_compressed(DATA, **arrays)
    print(DATA, len(arrays))
