"""Configuration files (TOML): find them, parse them, read their tables with one-line errors.

Scenarios (:mod:`navsofe.scenarios.loader`), flight profiles (:mod:`navsofe.trajectory.profile`)
and processing configurations (:mod:`navsofe.scenarios.processing`) are all read through here:

* :func:`resolve_file` -- a path, or the name of a file shipped in a library folder;
* :func:`read_toml` -- the parsed mapping, or one line naming the file and the TOML error;
* :class:`ConfigSource` -- the file being read: how its messages name a place in it, which
  error class they raise, and its folder (relative paths);
* :class:`Table` -- one table of it: the unknown-key check and typed getters (quantities with
  units converted to SI by :func:`navsofe.units.to_si`, plain numbers, integers, booleans,
  choices, strings, file paths), each error naming the file, the table and the key.

Every number read from a file passes through :meth:`Table._number`, the one place where a
value is checked for being a number at all (today: finite; NaN and inf are refused). Numbers
that models read from their ``options`` tables do not pass through a :class:`Table`; for them
:func:`read_toml` walks the whole parsed file (:func:`check_numbers`: no NaN or inf anywhere,
integers within int64), and :func:`navsofe.units.to_si` refuses a quantity whose value
overflows (``"1e400 m"``), so no path from a file to a model bypasses the finite check.

This module imports only :mod:`navsofe.errors` and :mod:`navsofe.units` (NumPy only when a list
of quantities is read), so any package (trajectory/, ins/, scenarios/) may use it without
pointing upwards, and ``navsofe scenarios`` lists the shipped files without the numerical stack.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from navsofe.errors import ScenarioError, UserError
from navsofe.units import to_si

if TYPE_CHECKING:
    import numpy as np

__all__ = ["REQUIRED", "Style", "BRACKETS", "NAMED", "TABLE_KEY", "resolve_file", "read_toml", "ConfigSource",
           "Table", "check_numbers"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: Default of a getter whose key must be present.
REQUIRED: Any = _Required()


@dataclass(frozen=True)
class Style:
    """How a message names a place: ``table`` and ``key`` are format strings of ``source``,
    ``table`` (a table path such as ``time`` or ``segment 2 (turn)``) and ``key``."""

    table: str
    key: str


#: Scenarios (docs/user-guide.md): ``FILE [table.key]: message``.
BRACKETS = Style("{source} [{table}]", "{source} [{table}.{key}]")
#: Profiles (docs/profgen.md): ``FILE: segment 2 (turn): key 'bank': message``.
NAMED = Style("{source}: {table}", "{source}: {table}: key '{key}'")
#: Processing configurations (docs/real-data.md): ``FILE: [gnss] sigma_scale: message``.
TABLE_KEY = Style("{source}: [{table}]", "{source}: [{table}] {key}")
#: Model and measurement options (:mod:`navsofe.models`): ``FILE [truth.options]: option 'atm_tau': message``.
OPTIONS = Style("{source} [{table}]", "{source} [{table}]: option '{key}'")


def resolve_file(name_or_path: str | Path, library: Path, what: str,
                 error: type[UserError] = ScenarioError) -> Path:
    """A TOML file: ``name_or_path`` itself when it ends in ``.toml`` or exists, else
    ``library/<name>.toml``; ``what`` names the kind of file in the messages."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise error(f"{p}: no such {what} file")
        return p
    cand = library / f"{name_or_path}.toml"
    if cand.exists():
        return cand
    names = ", ".join(sorted(x.stem for x in library.glob("*.toml"))) or "none"
    raise error(f"{name_or_path}: no such {what} file, and not a shipped {what} (shipped: {names})")


#: The largest configuration file read [bytes] (environment ``NAVSOFE_MAX_CONFIG_BYTES``
#: overrides it). The shipped files are under 5 kB; TOML parsing takes seconds per MB, so a
#: file holding a multi-million-element array is refused at once instead of parsed for minutes.
MAX_CONFIG_BYTES = 1 << 20


def max_config_bytes() -> int:
    """The largest configuration file :func:`read_toml` reads.

    Returns
    -------
    int
        The environment's ``NAVSOFE_MAX_CONFIG_BYTES`` when set, else :data:`MAX_CONFIG_BYTES` [bytes].
    """
    value = os.environ.get("NAVSOFE_MAX_CONFIG_BYTES", "")
    return int(value) if value.strip().isdigit() else MAX_CONFIG_BYTES


def read_toml(path: str | Path, error: type[UserError] = ScenarioError, style: Style = BRACKETS) -> dict:
    """The parsed TOML file; an unreadable, oversized (:func:`max_config_bytes`), non-UTF-8,
    too deeply nested or invalid file raises ``error`` naming it (and the line), and so does a
    number that is not finite (:func:`check_numbers`; ``style`` names its key)."""
    limit = max_config_bytes()
    try:
        with open(path, "rb") as fh:
            raw = fh.read(limit + 1)
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from None
    if len(raw) > limit:
        raise error(f"{path}: larger than the {limit} bytes a configuration file may have "
                    "(set NAVSOFE_MAX_CONFIG_BYTES to allow more)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not a UTF-8 text file (byte 0x{raw[exc.start]:02x} at offset {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: invalid TOML: {exc}") from None
    except RecursionError:
        raise error(f"{path}: invalid TOML: arrays or tables nested too deeply") from None
    check_numbers(data, path, error, style)
    return data


#: Integers in a file must fit in int64 (a 400-digit TOML integer is valid TOML).
INT_LIMIT = 2**63


def check_numbers(data: Any, source: str | Path, error: type[UserError] = ScenarioError,
                  style: Style = BRACKETS) -> None:
    """Every number anywhere in a parsed file is finite (no ``nan``, ``inf``) and every integer fits
    in int64, else one line naming the file and the key (``FILE [truth.options.R]: ...``).

    The walk is iterative (a deeply nested file cannot exhaust the stack) and reports the first
    offending key in file order; list elements are named ``key[i]``.
    """
    ctx = ConfigSource(source, style=style, error=error)
    stack: list[tuple[str, str | None, Any]] = [("", None, data)]  # (table, key in it, value)
    while stack:
        table, key, v = stack.pop()
        if isinstance(v, dict):
            sub = table if key is None else (f"{table}.{key}" if table else key)
            stack.extend(reversed([(sub, str(k), x) for k, x in v.items()]))
        elif isinstance(v, list):
            stack.extend(reversed([(table, f"{key}[{i}]", x) for i, x in enumerate(v)]))
        elif isinstance(v, float) and not math.isfinite(v):
            raise ctx.error(f"expected a finite number, got {v!r}", table, key)
        elif isinstance(v, int) and not isinstance(v, bool) and abs(v) >= INT_LIMIT:
            raise ctx.error("integer out of range (|value| must be < 2^63)", table, key)


class ConfigSource:
    """A configuration being read: its name in messages (a path, or ``<scenario>``), their
    :class:`Style` and error class, and the folder that relative paths start from."""

    def __init__(self, source: str | Path, *, style: Style = BRACKETS, error: type[UserError] = ScenarioError) -> None:
        self.source = str(source)
        self.style = style
        self.error_type = error

    @property
    def folder(self) -> Path:
        return Path(self.source).parent

    def where(self, table: str = "", key: str | None = None) -> str:
        """The place as the messages name it: the file, a table of it, or a key of a table."""
        if key is not None and table:
            return self.style.key.format(source=self.source, table=table, key=key)
        if key is not None:
            table = key
        if table:
            return self.style.table.format(source=self.source, table=table)
        return self.source

    def error(self, msg: str, table: str = "", key: str | None = None) -> UserError:
        """``<where>: <msg>`` as an exception of the source's error class; its ``located``
        attribute says that the message already names its place (a caller adds nothing)."""
        exc = self.error_type(f"{self.where(table, key)}: {msg}")
        exc.located = True
        return exc

    def table(self, data: Any, name: str, allowed: Iterable[str] | None = None, *,
              unlisted: Iterable[str] = (), noun: str = "key",
              defaults: Sequence[Mapping] = ()) -> Table:
        """``data`` (a table of this file, called ``name`` in messages) as a :class:`Table`."""
        return Table(self, data, name, allowed, unlisted=unlisted, noun=noun, defaults=defaults)

    def subtable(self, spec: Mapping, name: str, allowed: Iterable[str] | None = None, **kw) -> Table:
        """The table ``spec[name]`` (empty when absent)."""
        return self.table(spec.get(name, {}), name, allowed, **kw)

    def relative(self, value: str | Path) -> Path:
        """A path from the file: relative ones start at the file's folder."""
        p = Path(value)
        return p if p.is_absolute() else self.folder / p


class Table(Mapping):
    """One table of a configuration: a read-only mapping of its raw values, the unknown-key check,
    and typed getters whose errors name the file, the table and the key.

    ``allowed``: the keys it may have (listed in the unknown-key message); ``unlisted``: further
    keys it may have that the message does not list; ``noun``: what a key is called there
    ("key", "table", "top-level key"). ``defaults``: mappings looked up, in order, for a key the
    table lacks (a ``None`` there is no default).
    """

    def __init__(self, source: ConfigSource, data: Any, name: str, allowed: Iterable[str] | None = None, *,
                 unlisted: Iterable[str] = (), noun: str = "key", defaults: Sequence[Mapping] = ()) -> None:
        if not isinstance(data, dict):
            raise source.error("expected a table", name)
        self.source = source
        self.data = data
        self.name = name
        self.defaults = list(defaults)
        if allowed is not None:
            allowed = set(allowed)
            bad = sorted(k for k in data if k not in allowed and k not in set(unlisted))
            if bad:
                what = f"{noun} {bad[0]!r}" if len(bad) == 1 else f"{noun}s " + ", ".join(repr(k) for k in bad)
                raise self.error(None, f"unknown {what} (allowed: {', '.join(sorted(allowed))})")

    # -- the mapping ---------------------------------------------------------------
    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.data)

    def __len__(self) -> int:
        return len(self.data)

    # -- places and errors -----------------------------------------------------------
    def where(self, key: str | None = None) -> str:
        return self.source.where(self.name, key)

    def error(self, key: str | None, msg: str) -> UserError:
        """``<file, table, key>: <msg>`` (``key`` None: the table itself)."""
        return self.source.error(msg, self.name, key)

    def sub(self, key: str, allowed: Iterable[str] | None = None, **kw) -> Table:
        """The table under ``key`` (empty when absent), named ``<this>.<key>``."""
        return self.source.table(self.data.get(key, {}), f"{self.name}.{key}" if self.name else key, allowed, **kw)

    def _get(self, key: str, default: Any) -> tuple[Any, bool]:
        """(value, read) -- ``read`` false when the value is the caller's ``default``."""
        if key in self.data:
            return self.data[key], True
        for d in self.defaults:
            if d.get(key) is not None:
                return d[key], True
        if default is REQUIRED:
            raise self.error(key, "missing required key")
        return default, False

    def lookup(self, key: str, default: Any = REQUIRED) -> Any:
        """The raw value: the table's, else the first default mapping's, else ``default``;
        a missing key without a default is an error."""
        return self._get(key, default)[0]

    def one_of(self, *keys: str) -> str:
        """The one key of ``keys`` that the table gives (an error if none or several)."""
        given = [k for k in keys if k in self.data]
        names = " or ".join(f"'{k}'" for k in keys)
        if not given:
            raise self.error(keys[0], f"missing (give one of {names})")
        if len(given) > 1:
            raise self.error(given[1], f"give only one of {names}")
        return given[0]

    # -- numbers -------------------------------------------------------------------
    def _number(self, key: str, value: float) -> float:
        """The one check every number read from a file passes (finite; ranges belong here too)."""
        if not math.isfinite(value):
            raise self.error(key, f"expected a finite number, got {value!r}")
        return value

    def number(self, key: str, default: Any = REQUIRED) -> float | None:
        """A plain number (TOML integer or float, no unit), as float."""
        value, read = self._get(key, default)
        if not read:
            return None if value is None else float(value)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number, got {type(value).__name__} {value!r}")
        return self._number(key, float(value))

    def positive(self, key: str, default: Any = REQUIRED, allow_zero: bool = False) -> float | None:
        """A plain number that is > 0 (>= 0 with ``allow_zero``)."""
        v = self.number(key, default)
        if v is not None and (v < 0 or (v == 0 and not allow_zero)):
            raise self.error(key, f"must be {'>= 0' if allow_zero else '> 0'}, got {v:g}")
        return v

    def _quantity(self, key: str, value: Any, unit: str | tuple | None, read: bool = True) -> float:
        try:
            v = to_si(value, unit, self.where(key))
        except UserError as exc:  # its message names the place already
            exc.located = True
            raise
        return self._number(key, v) if read else v

    def quantity(self, key: str, unit: str | tuple | None, default: Any = REQUIRED) -> float | None:
        """A quantity (``"0.05 deg/s"``, or a bare number taken as SI) in SI, of the dimension of
        ``unit`` (None: any); an absent key gives ``default`` converted the same way (None stays None)."""
        value, read = self._get(key, default)
        return None if value is None else self._quantity(key, value, unit, read)

    def quantities(self, key: str, unit: str | tuple | None, default: Any = REQUIRED) -> float | np.ndarray | None:
        """A quantity, or a list of them (an array); the default converted the same way."""
        value, read = self._get(key, default)
        if value is None:
            return None
        if isinstance(value, list):
            import numpy as np  # here, so that reading a configuration imports no numerical library

            return np.array([self._quantity(key, x, unit, read) for x in value])
        return self._quantity(key, value, unit, read)

    def convert(self, key: str, value: Any, unit: str | tuple | None) -> float:
        """One element of the list under ``key`` (``value``, e.g. ``"10 m"``) in SI, checked as
        every number is: for lists whose elements have different units."""
        return self._quantity(key, value, unit)

    def integer(self, key: str, default: Any = REQUIRED, minimum: int | None = None) -> int | None:
        """An integer (``minimum``: its least value; the message says positive / non-negative)."""
        value, read = self._get(key, default)
        if not read:
            return value
        if minimum is None:
            kind = "an integer"
        elif minimum == 1:
            kind = "a positive integer"
        elif minimum == 0:
            kind = "a non-negative integer"
        else:
            kind = f"an integer >= {minimum}"
        if not isinstance(value, int) or isinstance(value, bool) or (minimum is not None and value < minimum):
            raise self.error(key, f"expected {kind}, got {value!r}")
        return value

    # -- other types ---------------------------------------------------------------
    def boolean(self, key: str, default: Any = REQUIRED) -> bool | None:
        value, read = self._get(key, default)
        if not read:
            return value
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def string(self, key: str, default: Any = REQUIRED) -> str | None:
        value, read = self._get(key, default)
        if not read:
            return value
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {type(value).__name__} {value!r}")
        return value

    def choice(self, key: str, choices: Sequence[str], default: Any = REQUIRED) -> str:
        """One of ``choices`` (an absent key gives ``default``)."""
        value, read = self._get(key, default)
        if read and (not isinstance(value, str) or value not in choices):
            names = [repr(c) for c in choices]
            want = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]
            raise self.error(key, f"expected {want}, got {value!r}")
        return value

    def file(self, key: str, *, required: bool = True, search_parents: bool = False) -> Path | None:
        """An existing file named by ``key``. A relative path starts at the configuration's
        folder; with ``search_parents`` it is also tried against each parent folder and then the
        working directory, and the first that exists is used."""
        value = self.data.get(key)
        if value is None:
            if required:
                raise self.error(key, "missing")
            return None
        p = Path(value)
        if p.is_absolute():
            cands = [p]
        elif search_parents:
            base = self.source.folder.resolve()
            cands = [d / p for d in [base, *base.parents]] + [Path.cwd() / p]
        else:
            cands = [self.source.folder / p]
        for c in cands:
            if c.exists():
                return c
        tried = "the configuration's folder, its parents and the working directory" if search_parents else \
            "the configuration's folder"
        raise self.error(key, f"file {value!r} not found (tried relative to {tried})")


def options_table(options: Mapping | None, name: str, allowed: Iterable[str] | None = None) -> Table:
    """The options of a model or measurement factory as a :class:`Table` (:data:`OPTIONS` style).

    Parameters
    ----------
    options : mapping or Table or None
        The scenario loader's table (its messages name the scenario file and table), or a
        plain mapping (a factory called from Python: the messages name ``name``).
    name : str
        The model or measurement type, for the messages of a plain mapping.
    allowed : iterable of str, optional
        The option names it takes (others are an error listing these).

    Returns
    -------
    Table
        Typed getters with units; errors are :class:`~navsofe.errors.ScenarioError`.
    """
    if isinstance(options, Table):
        return Table(options.source, options.data, options.name, allowed, noun="option")
    return ConfigSource(name, style=OPTIONS).table(dict(options or {}), "options", allowed, noun="option")
