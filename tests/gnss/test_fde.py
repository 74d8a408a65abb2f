"""Fault detection and exclusion (navsofe.gnss.fde) in SPP on synthetic epochs with known faults."""

import numpy as np
import pytest
from fde_helpers import CLOCK, RX, synthetic_epoch

from navsofe.gnss.fde import (
    Fit,
    chi2_threshold,
    detect,
    huber_inflation,
    huber_weights,
    standardized_residuals,
)
from navsofe.gnss.spp import SppOptions, solve_epoch

T = 1.3e9
FAULTS = {2: 18.0, 5: 30.0, 9: 45.0, 13: 70.0, 17: 110.0}


def _opts(**kw):
    base = dict(weighting="sigma", troposphere="none", ionosphere="none", elevation_mask=0.0, fde_test="chi2",
                doppler=False, apply_tgd=False)
    base.update(kw)
    return SppOptions(**base)


def test_standardized_residuals_against_brute_force():
    rng = np.random.default_rng(0)
    G = np.hstack([rng.normal(size=(8, 3)), np.ones((8, 1))])
    w = rng.uniform(0.5, 2.0, 8)
    v = rng.normal(size=8)
    W = np.diag(w)
    qv = np.linalg.inv(W) - G @ np.linalg.inv(G.T @ W @ G) @ G.T
    assert np.allclose(standardized_residuals(v, G, w), np.abs(v) / np.sqrt(np.diag(qv)))
    fit = Fit(np.arange(8), np.zeros(4), v, G, w, True)
    assert detect(fit, "chi2", p_fa=1e-3) == (np.sum(w * v**2) > chi2_threshold(4, 1e-3))
    assert chi2_threshold(4, 1e-3) == pytest.approx(18.467, abs=1e-3)  # tabulated chi2(4) at 0.999
    assert np.allclose(huber_weights([0.5, -3.0], 1.5), [1.0, 0.5])
    assert np.allclose(huber_inflation([1.0, 6.0], 3.0), [1.0, 2.0])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_iterative_exclusion_removes_every_fault_of_five_in_twenty(seed):
    svs, pr, sig, src = synthetic_epoch(20, FAULTS, seed=seed)
    sol = solve_epoch(T, svs, pr, src, _opts(), sigma=sig)
    assert sol.valid
    assert sorted(sol.excluded) == sorted(svs[list(FAULTS)])
    assert sol.solves == 6  # bounded work: one linear re-solve per exclusion, one relinearisation
    assert np.linalg.norm(sol.x[:3] - RX) < 3.0 and abs(sol.x[3] - CLOCK) < 3.0
    # without exclusion the faults pull the solution off by metres
    bad = solve_epoch(T, svs, pr, src, _opts(raim=False), sigma=sig)
    assert np.linalg.norm(bad.x[:3] - RX) > 5.0


def test_no_fault_no_exclusion_and_exhaustive_agrees_on_one_fault():
    svs, pr, sig, src = synthetic_epoch(12, {}, seed=5)
    assert solve_epoch(T, svs, pr, src, _opts(), sigma=sig).excluded == []
    svs, pr, sig, src = synthetic_epoch(12, {4: 40.0}, seed=5)
    it = solve_epoch(T, svs, pr, src, _opts(), sigma=sig)
    ex = solve_epoch(T, svs, pr, src, _opts(fde="exhaustive"), sigma=sig)
    assert it.excluded == ex.excluded == [svs[4]]
    assert np.allclose(it.x, ex.x, atol=1e-6)


def test_exhaustive_search_stops_at_its_limit():
    svs, pr, sig, src = synthetic_epoch(20, FAULTS, seed=1)
    sol = solve_epoch(T, svs, pr, src, _opts(fde="exhaustive", max_subsets=300), sigma=sig)
    assert sol.solves == 300 and not sol.valid


def test_huber_irls_bounds_the_fault_effect():
    svs, pr, sig, src = synthetic_epoch(20, {3: 60.0}, seed=2)
    plain = solve_epoch(T, svs, pr, src, _opts(raim=False), sigma=sig)
    rob = solve_epoch(T, svs, pr, src, _opts(raim=False, robust=True), sigma=sig)
    assert np.linalg.norm(rob.x[:3] - RX) < 0.3 * np.linalg.norm(plain.x[:3] - RX)


def test_cn0_and_elevation_weights():
    from navsofe.gnss.spp import measurement_weights

    o = SppOptions(weighting="cn0", sigma_a=0.3, sigma_b=0.3, cn0_ref=45.0)
    w = measurement_weights(np.zeros(2), o, cn0=np.array([45.0, 35.0]))
    assert np.allclose(1.0 / w, [0.18, 0.09 + 0.9])
    e = measurement_weights(np.deg2rad(np.array([90.0, 30.0])), SppOptions())
    assert np.allclose(1.0 / e, [0.18, 0.09 + 0.36])


def test_per_system_clocks():
    svs, pr, sig, src = synthetic_epoch(16, {}, seed=3, systems="GREC", isb=(50.0, -20.0, 300.0))
    sol = solve_epoch(T, svs, pr, src, _opts(), sigma=sig)
    assert sol.clock_systems == "GREC" and sol.x.shape == (7,)
    assert np.allclose(sol.x[3:] - CLOCK, [0.0, 50.0, -20.0, 300.0], atol=2.0)
    assert np.linalg.norm(sol.x[:3] - RX) < 3.0


def test_spp_cli_fde_options(shared_data, tmp_path, capsys):
    from navsofe.cli.main import main

    d = shared_data / "RTKLIB-test-rinex-GEONET-2005"
    args = ["spp", str(d / "07590920.05o"), "--nav", str(d / "07590920.05n")]
    assert main(args + ["--weighting", "cn0", "--out", str(tmp_path / "a.nc")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "C/N0" in err[0]
    assert main(args + ["--p-fa", "2", "--out", str(tmp_path / "a.nc")]) == 2
    assert main(args + ["--fde", "exhaustive", "--fde-test", "chi2", "--robust", "--out", str(tmp_path / "a.nc")]) == 0
    import xarray as xr

    ds = xr.open_dataset(tmp_path / "a.nc", engine="h5netcdf")
    assert ds.attrs["fde"] == "exhaustive" and ds.attrs["fde_test"] == "chi2" and int(ds["valid"].sum()) > 100
