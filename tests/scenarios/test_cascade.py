"""The cascade (receiver navigation filter -> INS filter, seed §1.2-1.3) on a shortened
gps-ins-cascaded-static: the naive design is over-confident, the Markov one is not; its
covariance agrees with its Monte Carlo; bad [cascade] settings are one-line exit-2 errors."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import navsofe
from navsofe.config import read_toml
from navsofe.errors import ScenarioError
from navsofe.scenarios.loader import build_scenario, resolve_scenario_path

MARKOV = {"markov": True, "markov_tau": "500 s", "markov_position_sigma": "4 m",
          "markov_velocity_sigma": "0.02 m/s",
          "q_add": {"ins.dphi_z": "1e-10 rad^2/s", "ins.dphi_x": "1e-12 rad^2/s", "ins.dphi_y": "1e-12 rad^2/s",
                    "ins.dV_*": "1e-6 m^2/s^3"}}


def _short(ins: dict | None = None, align="180 s", nav="180 s", **top):
    spec = read_toml(resolve_scenario_path("gps-ins-cascaded-static"))
    spec["stages"][0]["duration"] = align
    spec["stages"][1]["duration"] = nav
    spec["cascade"]["ins"]["start"] = align
    spec["cascade"]["ins"].update(ins or {})
    for k, v in top.items():
        spec["cascade"][k] = v
    return build_scenario(spec, source="gps-ins-cascaded-static")


def _worst(ds, name, after):
    sel = ds.time.values > after
    return float(np.max(ds[f"sigma_{name}"].values[sel] / ds[f"sigma_filter_{name}"].values[sel]))


def test_naive_cascade_is_over_confident_and_the_markov_one_is_not():
    naive = navsofe.run(_short(), progress=False)
    markov = navsofe.run(_short(MARKOV), progress=False)
    for name in ("lat_error", "lon_error"):
        w_naive, w_markov = _worst(naive, name, 180.0), _worst(markov, name, 180.0)
        # measured (navsofe 836b8ab+, this shortened run): naive 2.2-2.3, Markov 0.94-0.97
        assert w_naive > 1.8, (name, w_naive)
        assert w_markov <= 1.0, (name, w_markov)
    # the receiver's own outputs: true and claimed sigmas recorded; it ignores its correlated errors
    assert naive["receiver_sigma_up_error"].values[-1] > naive["receiver_sigma_filter_up_error"].values[-1]
    assert naive.attrs["state_count_ins"] == 29 and markov.attrs["state_count_ins"] == 35
    assert naive.attrs["state_count_receiver"] == 8
    assert naive.attrs["filter_path"] == "filter-chain" and naive.attrs["filter_matched"] == 0
    assert np.all(naive["mean_lat_error"].values == 0.0)  # a vehicle at rest: no motion lag


def test_cascade_covariance_agrees_with_its_monte_carlo():
    """chi2 99 % band of the ensemble variance at >= 95 % of the points (derived outputs of both filters)."""
    from scipy.stats import chi2

    sc = _short(align="60 s", nav="120 s")
    cov = navsofe.run(sc, progress=False)
    N = 200
    mc = navsofe.run(sc, mode="montecarlo", runs=N, batch=100, seed=5, progress=False)
    lo, hi = chi2.ppf(0.005, N - 1) / (N - 1), chi2.ppf(0.995, N - 1) / (N - 1)
    ok = []
    for pre in ("", "receiver_"):
        names = [v[len(pre) + 4:] for v in mc.data_vars if v.startswith(f"{pre}std_")]
        for n in names:
            s = cov[f"{pre}sigma_{n}"].values[1:]
            r = mc[f"{pre}std_{n}"].values[1:] ** 2 / np.maximum(s, 1e-300) ** 2
            ok.extend(((r >= lo) & (r <= hi))[s > 0].tolist())
    assert len(ok) > 100 and np.mean(ok) >= 0.95, np.mean(ok)


@pytest.fixture(scope="module")
def base_scenario():
    return navsofe.load_scenario("gps-ins-cascaded-static")


@pytest.mark.parametrize("change, message", [
    ({"ins": {"interval": "-1 s"}}, "interval"),
    ({"ins": {"states": ["gps.clock_bias"]}}, "no LN-93 state matches"),
    ({"ins": {"R": "sometimes"}}, "R"),
    ({"ins": {"markov": True, "markov_tau": "0 s"}}, "markov_tau"),
    ({"receiver_measurements": ["baro"]}, "not a GPS channel measurement"),
    ({"receiver_measurements": ["nothing"]}, "no measurement named"),
    ({"receiver": {"accel_psd": "-1 m^2/s^3"}}, "accel_psd"),
    ({"ins": {"outages": [["100 s"]]}}, "outages"),
    ({"bogus": 1}, "bogus"),
])
def test_bad_cascade_settings_are_one_line_errors(base_scenario, change, message):
    from navsofe.scenarios.cascade import build_chain

    sc = copy.copy(base_scenario)
    sc.spec = copy.deepcopy(base_scenario.spec)
    for k, v in change.items():
        if isinstance(v, dict):
            sc.spec["cascade"].setdefault(k, {}).update(v)
        else:
            sc.spec["cascade"][k] = v
    with pytest.raises(ScenarioError, match=message) as err:
        build_chain(sc)
    assert "\n" not in str(err.value)


def test_bad_cascade_file_exits_2(tmp_path, capsys):
    from navsofe.cli.main import main

    text = resolve_scenario_path("gps-ins-cascaded-static").read_text().replace(
        'interval = "10 s"\nstart', 'interval = "0 s"\nstart')
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    assert main(["run", str(bad), "--out", str(tmp_path / "o.nc")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "interval" in err and err.startswith("navsofe: error:")
