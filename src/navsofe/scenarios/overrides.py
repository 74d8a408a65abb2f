"""Scenario overrides by TOML path: ``filter.models[1].options.atm_tau = "50 s"``.

A key names one scalar of a scenario file by its path through the tables
(docs/user-guide.md, "Parameter sweeps"):

* segments are separated by dots: ``time.step``, ``run.seed``;
* an array of tables is indexed from 0: ``filter.models[1]`` is the second ``[[filter.models]]``
  entry, ``truth.models[0].options.p0`` an option of the first truth model;
* ``[NAME]`` (not a number) picks the entry whose ``name`` is NAME:
  ``measurements[pseudorange].R`` is the ``R`` of the ``[[measurements]]`` table named
  ``pseudorange``;
* a segment with dots in it is quoted: ``filter.sigma0."gps.clock_bias"``.

The last segment may be a key the file does not have yet (``filter.R.pseudorange`` adds a
filter-only R); tables on the way that do not exist are created. Whether the key means
anything is the scenario loader's business: building the scenario refuses unknown keys.

Values are written as in the scenario file: a quantity with its unit (``"50 s"``), a bare
number, ``true``/``false``, or a word (``joseph``). :func:`parse_values` reads the
comma-separated list of ``--set KEY=V1,V2,...``; a unit after the last value applies to
the bare numbers before it (``50,100,200 s``).
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from typing import Any

from navsofe.errors import UserError
from navsofe.units import _QTY, _parse_unit

_SEGMENT = re.compile(r'\s*(?:"([^"]*)"|([A-Za-z0-9_\-]+))((?:\[[^\]]+\])*)\s*')
_INDEX = re.compile(r"\[([^\]]+)\]")


class OverrideError(UserError):
    """A bad sweep key or value (one line naming the key)."""


@dataclass(frozen=True)
class Step:
    """One step of a key's path: a table key, or an entry of an array of tables."""

    key: str | None = None  # a table key
    index: int | None = None  # an array entry by position
    name: str | None = None  # an array entry by its ``name``

    def __str__(self) -> str:
        if self.key is not None:
            return f'."{self.key}"' if "." in self.key else f".{self.key}"
        return f"[{self.index}]" if self.index is not None else f"[{self.name}]"


def parse_key(key: str) -> list[Step]:
    """The path of ``key`` (``a.b[1].c``) as steps; a malformed key raises :class:`OverrideError`."""
    steps: list[Step] = []
    pos = 0
    text = key.strip()
    if not text:
        raise OverrideError("empty sweep key")
    while pos < len(text):
        m = _SEGMENT.match(text, pos)
        if not m or m.end() == pos:
            raise OverrideError(f"{key}: not a TOML path (write table.key, table[1].key or table.\"a.b\")")
        steps.append(Step(key=m.group(1) if m.group(1) is not None else m.group(2)))
        for idx in _INDEX.findall(m.group(3)):
            idx = idx.strip()
            if re.fullmatch(r"\d+", idx):
                steps.append(Step(index=int(idx)))
            else:
                steps.append(Step(name=idx.strip("\"'")))
        pos = m.end()
        if pos < len(text):
            if text[pos] != ".":
                raise OverrideError(f"{key}: not a TOML path (unexpected {text[pos]!r})")
            pos += 1
            if pos == len(text):
                raise OverrideError(f"{key}: not a TOML path (ends with a dot)")
    if steps[-1].key is None:
        raise OverrideError(f"{key}: names a table of an array, not a scalar (add .KEY)")
    return steps


def set_value(spec: dict, key: str, value: Any) -> dict:
    """A copy of the parsed scenario ``spec`` with the scalar at ``key`` set to ``value``."""
    out = copy.deepcopy(spec)
    steps = parse_key(key)
    node: Any = out
    for i, st in enumerate(steps[:-1]):
        nxt = steps[i + 1]
        where = key if i == len(steps) - 2 else "".join(str(s) for s in steps[:i + 1]).lstrip(".")
        if st.key is not None:
            if not isinstance(node, dict):
                raise OverrideError(f"{key}: {where} is not a table")
            if st.key not in node:
                if nxt.key is None:
                    raise OverrideError(f"{key}: the scenario has no array of tables {where!r}")
                node[st.key] = {}
            node = node[st.key]
        else:
            if not isinstance(node, list) or not all(isinstance(x, dict) for x in node):
                raise OverrideError(f"{key}: {''.join(str(s) for s in steps[:i]).lstrip('.')} is not an array "
                                    "of tables")
            if st.index is not None:
                if st.index >= len(node):
                    raise OverrideError(f"{key}: index {st.index} out of range (the array has {len(node)} "
                                        "entries, counted from 0)")
                node = node[st.index]
            else:
                hits = [x for x in node if str(x.get("name")) == st.name]
                if len(hits) != 1:
                    names = ", ".join(str(x.get("name")) for x in node if "name" in x) or "none"
                    raise OverrideError(f"{key}: no single entry named {st.name!r} (names: {names})")
                node = hits[0]
    last = steps[-1].key
    if not isinstance(node, dict):
        parent = "".join(str(s) for s in steps[:-1]).lstrip(".")
        raise OverrideError(f"{key}: {parent} is not a table")
    old = node.get(last)
    if isinstance(old, dict) or (isinstance(old, list) and old and isinstance(old[0], dict)):
        raise OverrideError(f"{key}: names a table, not a scalar")
    node[last] = value
    return out


def _scalar(text: str) -> Any:
    """One value as the scenario file would hold it."""
    t = text.strip()
    if not t:
        raise ValueError("empty value")
    if len(t) >= 2 and t[0] == t[-1] and t[0] in "\"'":
        return t[1:-1]
    if t in ("true", "false"):
        return t == "true"
    if re.fullmatch(r"[-+]?\d+", t):
        return int(t)
    try:
        v = float(t)
    except ValueError:
        return t  # a quantity with its unit ("50 s") or a word ("joseph")
    if not math.isfinite(v):
        raise ValueError(f"not a finite number: {t!r}")
    return v


def parse_values(key: str, text: str) -> list[Any]:
    """The values of ``--set KEY=V1,V2,...`` (a unit after the last one applies to bare numbers)."""
    items = [s for s in (x.strip() for x in text.split(","))]
    if not items or any(not s for s in items):
        raise OverrideError(f"{key}: expected comma-separated values, got {text!r}")
    try:
        vals = [_scalar(s) for s in items]
    except ValueError as exc:
        raise OverrideError(f"{key}: {exc}") from None
    m = _QTY.match(items[-1]) if isinstance(vals[-1], str) else None
    if m and m.group(2) and len(vals) > 1 and all(isinstance(v, int | float) and not isinstance(v, bool)
                                                  for v in vals[:-1]):
        unit = m.group(2)
        vals = [f"{v} {unit}" for v in vals[:-1]] + [vals[-1]]
    if len({repr(v) for v in vals}) != len(vals):
        raise OverrideError(f"{key}: a value is given twice in {text!r}")
    return vals


def parse_assignment(text: str) -> tuple[str, list[Any]]:
    """``KEY=V1,V2,...`` as (key, values)."""
    if "=" not in text:
        raise OverrideError(f"--set {text!r}: expected KEY=V1,V2,...")
    key, vals = text.split("=", 1)
    key = key.strip()
    parse_key(key)
    return key, parse_values(key, vals)


_DIM_NAMES = ("m", "s", "rad")


def si_unit(dims: tuple[float, float, float]) -> str:
    """The SI unit of a dimension vector (m, s, rad): ``m^2``, ``m/s``, ``1``."""
    num = [f"{n}^{p:g}" if p != 1 else n for n, p in zip(_DIM_NAMES, dims, strict=True) if p > 0]
    den = [f"{n}^{-p:g}" if p != -1 else n for n, p in zip(_DIM_NAMES, dims, strict=True) if p < 0]
    top = " ".join(num) or "1"
    return top + "".join(f"/{d}" for d in den)


def coordinate(key: str, values: list[Any]) -> tuple[list, str]:
    """The coordinate of a swept key: (values in SI, their unit) when every value is a number or a
    quantity of one dimension; otherwise the values as text and unit ""."""
    si, dims = [], set()
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float | str):
            return [str(v) for v in values], ""
        if isinstance(v, int | float):
            si.append(float(v))
            dims.add(None)
            continue
        m = _QTY.match(v)
        if not m:
            return [str(x) for x in values], ""
        try:
            factor, d = _parse_unit(m.group(2))
        except ValueError:
            return [str(x) for x in values], ""
        si.append(float(m.group(1)) * factor)
        dims.add(tuple(float(x) for x in d) if m.group(2).strip() else None)
    unitful = {d for d in dims if d is not None}
    if len(unitful) > 1:
        raise OverrideError(f"{key}: the values have different dimensions")
    unit = si_unit(unitful.pop()) if unitful else "1"
    return si, unit


def dimension_name(key: str) -> str:
    """A netCDF-friendly name of a key: ``filter.models[1].options.atm_tau`` ->
    ``filter_models_1_options_atm_tau``."""
    return re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9_]", "_", key)).strip("_")
