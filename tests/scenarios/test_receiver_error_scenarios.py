"""The shipped scenarios of the receiver error models beyond the seed (docs/gps-ins.md §10-§13):
each loads with its model, and where the filter lacks a truth error (SA; the seed's noiseless
clock against a TCXO) the covariance analysis shows the true sigma above the filter's."""

from __future__ import annotations

import pytest

import navsofe

CASES = {
    "gps-ins-static-clock-tcxo": (121, 121),
    "gps-ins-static-clock-tcxo-seedfilter": (121, 115),
    "gps-ins-static-iono-tropo": (119, 119),
    "gps-ins-static-iono-klobuchar": (119, 119),
    "gps-ins-static-sa": (123, 115),
    "gps-ins-static-multipath": (119, 119),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_scenario_loads_with_its_model(name):
    sc = navsofe.load_scenario(name)
    assert (len(sc.truth.states), len(sc.filter.system.states)) == CASES[name]
    gps = sc.truth.dynamics.parts[1]
    if "clock" in name:
        assert gps.clock is not None and gps.clock.h0 == 2e-19
    if "iono" in name:
        assert gps.atmosphere == "iono-tropo"
        assert gps.iono_sigma == (4.5 if "klobuchar" in name else 1.0)
    assert gps.selective_availability == name.endswith("-sa")
    assert gps.multipath == name.endswith("-multipath")


@pytest.mark.parametrize("name", ["gps-ins-static-sa", "gps-ins-static-clock-tcxo-seedfilter"])
def test_unmodelled_errors_show_in_the_true_sigma(name):
    sc = navsofe.load_scenario(name)
    sc.t_end = 480.0 + 600.0
    cov = navsofe.run(sc, mode="covariance", progress=False)
    ratio = cov["sigma_lat_error"].values[-1] / cov["sigma_filter_lat_error"].values[-1]
    assert ratio > 2.0, ratio
