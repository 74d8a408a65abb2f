"""Units: parse quantities written as text ("1800 arcsec", "0.003 deg/h", "1026 ft^2") to SI.

A quantity is ``"<number> <unit expression>"``. A unit expression is a product/quotient of
units with integer or half-integer powers: ``ft^2/s``, ``deg/sqrt(h)``, ``m/s/sqrt(Hz)``,
``ug``, ``ppm``. :func:`to_si` returns the value in SI units (m, s, rad, kg) and
:func:`convert` converts between two compatible expressions.
"""

from __future__ import annotations

import math
import re

from navsofe.errors import ScenarioError

# name -> (factor to SI, dimension vector (m, s, rad))
_BASE: dict[str, tuple[float, tuple[float, float, float]]] = {
    "m": (1.0, (1, 0, 0)),
    "km": (1e3, (1, 0, 0)),
    "cm": (1e-2, (1, 0, 0)),
    "mm": (1e-3, (1, 0, 0)),
    "ft": (0.3048, (1, 0, 0)),
    "nmi": (1852.0, (1, 0, 0)),
    "s": (1.0, (0, 1, 0)),
    "sec": (1.0, (0, 1, 0)),
    "ms": (1e-3, (0, 1, 0)),
    "min": (60.0, (0, 1, 0)),
    "h": (3600.0, (0, 1, 0)),
    "hr": (3600.0, (0, 1, 0)),
    "Hz": (1.0, (0, -1, 0)),
    "rad": (1.0, (0, 0, 1)),
    "mrad": (1e-3, (0, 0, 1)),
    "urad": (1e-6, (0, 0, 1)),
    "deg": (math.pi / 180.0, (0, 0, 1)),
    "arcmin": (math.pi / 180.0 / 60.0, (0, 0, 1)),
    "arcsec": (math.pi / 180.0 / 3600.0, (0, 0, 1)),
    "g": (9.80665, (1, -2, 0)),
    "mg": (9.80665e-3, (1, -2, 0)),
    "ug": (9.80665e-6, (1, -2, 0)),
    "Gal": (1e-2, (1, -2, 0)),
    "mGal": (1e-5, (1, -2, 0)),
    "ppm": (1e-6, (0, 0, 0)),
    "1": (1.0, (0, 0, 0)),
    "%": (1e-2, (0, 0, 0)),
    "kn": (1852.0 / 3600.0, (1, -1, 0)),
    "knot": (1852.0 / 3600.0, (1, -1, 0)),
}

_QTY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


def _parse_unit(expr: str) -> tuple[float, tuple[float, float, float]]:
    expr = expr.strip().replace("**", "^").replace("·", "*").replace("µ", "u")
    if expr in ("", "1"):
        return 1.0, (0.0, 0.0, 0.0)
    factor = 1.0
    dims = [0.0, 0.0, 0.0]
    # tokens: separators * and /, with optional sqrt(...)
    tokens = re.findall(r"([*/]?)\s*(sqrt\(\s*[A-Za-z%]+\s*\)|[A-Za-z%1]+)(\^-?\d+(?:\.\d+)?)?", expr)
    rebuilt = "".join(f"{op}{u}{p}" for op, u, p in tokens)
    if rebuilt.replace(" ", "") != expr.replace(" ", ""):
        raise ValueError(f"cannot read unit {expr!r}")
    for op, unit, power in tokens:
        p = float(power[1:]) if power else 1.0
        if unit.startswith("sqrt("):
            unit = unit[5:-1].strip()
            p *= 0.5
        if unit not in _BASE:
            raise ValueError(f"unknown unit {unit!r} in {expr!r}")
        if op == "/":
            p = -p
        f, d = _BASE[unit]
        factor *= f**p
        for i in range(3):
            dims[i] += d[i] * p
    return factor, tuple(dims)


def dimension(expr: str) -> tuple[float, float, float]:
    """Dimension exponents (length, time, angle) of a unit expression."""
    return _parse_unit(expr)[1]


def power_per_second(unit: str) -> tuple[float, float, float]:
    """Dimension of a spectral density for a state in ``unit``: unit^2 / s."""
    d = dimension(unit)
    return (2 * d[0], 2 * d[1] - 1, 2 * d[2])


def to_si(value: str | float | int, expected: str | tuple | None = None, where: str = "") -> float:
    """Value of a quantity in SI. Numbers pass through unchanged (taken as SI).

    ``expected``: a unit expression whose dimension the quantity must have (angles count
    as a dimension, so "deg/h" is accepted where "rad/s" is expected, "ft" where "m" is).
    ``where``: "file: key" for the error message.
    """
    if isinstance(value, bool):
        raise ScenarioError(f"{where}: expected a quantity{_exp(expected)}, got {value!r}")
    if isinstance(value, int | float):
        return float(value)
    if not isinstance(value, str):
        raise ScenarioError(f"{where}: expected a quantity{_exp(expected)}, got {value!r}")
    m = _QTY.match(value)
    if not m:
        raise ScenarioError(f"{where}: expected '<number> <unit>'{_exp(expected)}, got {value!r}")
    number = float(m.group(1))
    try:
        factor, dims = _parse_unit(m.group(2))
    except ValueError as exc:
        raise ScenarioError(f"{where}: {exc}{_exp(expected)}") from None
    if expected is not None and not m.group(2).strip():
        want = expected if isinstance(expected, tuple) else _parse_unit(expected)[1]
        if any(abs(x) > 1e-12 for x in want):
            raise ScenarioError(f"{where}: missing unit in {value!r}{_exp(expected)}")
    if expected is not None and m.group(2).strip():
        want = expected if isinstance(expected, tuple) else _parse_unit(expected)[1]
        if not all(abs(a - b) < 1e-12 for a, b in zip(dims, want, strict=True)):
            raise ScenarioError(f"{where}: wrong unit in {value!r}{_exp(expected)}")
    si = number * factor
    if not math.isfinite(si):  # "1e400 m": the text is a number, its value overflows
        raise ScenarioError(f"{where}: expected a finite number, got {value!r}")
    return si


def convert(value: float, from_unit: str, to_unit: str) -> float:
    """Convert ``value`` from one unit expression to another of the same dimension."""
    f1, d1 = _parse_unit(from_unit)
    f2, d2 = _parse_unit(to_unit)
    if not all(abs(a - b) < 1e-12 for a, b in zip(d1, d2, strict=True)):
        raise ValueError(f"cannot convert {from_unit!r} to {to_unit!r}")
    return value * f1 / f2


def _exp(expected) -> str:
    if isinstance(expected, tuple):
        names = ("m", "s", "rad")
        txt = " ".join(f"{n}^{p:g}" for n, p in zip(names, expected, strict=True) if p)
        return f" (expected a quantity in {txt or 'a dimensionless unit'})"
    return f" (expected a quantity in {expected})" if expected else ""
