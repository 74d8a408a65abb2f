"""Quantity parsing and unit checking."""

import math

import pytest

from navsofe.errors import ScenarioError
from navsofe.units import convert, power_per_second, to_si


@pytest.mark.parametrize("text, expected, si", [
    ("1800 arcsec", "rad", math.radians(0.5)),
    ("0.003 deg/h", "rad/s", math.radians(0.003) / 3600),
    ("1026 ft^2", "m^2", 1026 * 0.3048**2),
    ("0.5 ft^2/s", None, 0.5 * 0.3048**2),
    ("25 ug", "m/s^2", 25 * 9.80665e-6),
    ("0.03 m/s/sqrt(h)", None, 0.03 / 60.0),
    ("10 min", "s", 600.0),
    ("1e-4 m^2/s^3", power_per_second("m/s"), 1e-4),
    (12.5, "m", 12.5),
])
def test_to_si(text, expected, si):
    assert math.isclose(to_si(text, expected), si, rel_tol=1e-12)


@pytest.mark.parametrize("bad", ["12", "m 12", "3 furlong", "3 m^", "true"])
def test_bad_quantities(bad):
    with pytest.raises(ScenarioError):
        to_si(bad, "m", "f.toml [x]")


def test_wrong_dimension_names_key():
    with pytest.raises(ScenarioError, match=r"f.toml \[x\].*wrong unit.*expected a quantity in rad/s"):
        to_si("3 m/s", "rad/s", "f.toml [x]")


def test_convert():
    assert math.isclose(convert(1.0, "nmi", "ft"), 1852 / 0.3048)
    with pytest.raises(ValueError):
        convert(1.0, "m", "s")
