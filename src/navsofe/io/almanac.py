"""GPS almanacs in YUMA and SEM format (U.S. Coast Guard NAVCEN formats).

Both readers return the same Dataset over dimension ``prn`` with RINEX-style names so that the
IS-GPS-200 orbit code can use them (:mod:`navsofe.gnss.almanac`):

``health``, ``Eccentricity`` [1], ``Toa`` [s of week], ``week`` (full GPS week, the 10-bit
rollover resolved), ``t_toa`` [s since the GPS epoch], ``Io`` (total inclination) [rad],
``OmegaDot`` [rad/s], ``sqrtA`` [m^0.5], ``Omega0`` (right ascension at week) [rad], ``omega``
[rad], ``M0`` [rad], ``af0`` [s], ``af1`` [s/s]; SEM adds ``svn``, ``ura`` and ``config``.

YUMA: one block per satellite of ``label: value`` lines, angles in radians, total inclination.
SEM: header ``n name`` / ``week toa``, then 8-line records (blank-line separated) (PRN; SVN; URA; e, delta-i, OmegaDot;
sqrtA, Omega0, omega; M0, af0, af1; health; config) with angles in semicircles and inclination
as the offset from 0.30 semicircles (IS-GPS-200 §20.3.3.5.1.3, Table 20-VI).

A value that is not a finite number (``nan``, ``inf``) is refused, naming its line. An almanac
is no time series (each record carries its own week and toa), so no time order is checked;
a PRN given twice is refused.

The week in both is the 10-bit week (mod 1024); :func:`navsofe.gpstime.resolve_week_rollover`
turns it into a full week (``week_reference`` to choose the epoch; by default the latest week
that is not in the future).

:func:`read_default_almanac` reads the YUMA almanac shipped with navsofe
(``navsofe/gnss/data/``, provenance in its ``SOURCE.md``): the scenario loader hands it to the
``gps`` model when a scenario names no almanac of its own.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import xarray as xr

from navsofe.errors import DataFormatError
from navsofe.gpstime import resolve_week_rollover, week_sow_to_gps_seconds
from navsofe.io.text import read_lines

__all__ = ["read_yuma", "read_sem", "read_default_almanac", "DEFAULT_ALMANAC", "ALMANAC_UNITS"]

#: The YUMA almanac shipped with navsofe (NAVCEN week 2086 = 38 mod 1024, toa 503808 s;
#: see navsofe/gnss/data/SOURCE.md)
DEFAULT_ALMANAC = "almyuma_01jan2020.txt"

ALMANAC_UNITS = {
    "health": "1", "Eccentricity": "1", "Toa": "s (of GPS week)", "week": "week (full)",
    "t_toa": "s since 1980-01-06 GPST", "Io": "rad", "OmegaDot": "rad/s", "sqrtA": "m^0.5",
    "Omega0": "rad", "omega": "rad", "M0": "rad", "af0": "s", "af1": "s/s", "svn": "1", "ura": "1",
    "config": "1",
}

_YUMA_KEYS = {
    "id": "prn",
    "health": "health",
    "eccentricity": "Eccentricity",
    "time of applicability(s)": "Toa",
    "orbital inclination(rad)": "Io",
    "rate of right ascen(r/s)": "OmegaDot",
    "sqrt(a)  (m 1/2)": "sqrtA",
    "right ascen at week(rad)": "Omega0",
    "argument of perigee(rad)": "omega",
    "mean anom(rad)": "M0",
    "af0(s)": "af0",
    "af1(s/s)": "af1",
    "week": "week_mod",
}
_REQUIRED = ["prn", "health", "Eccentricity", "Toa", "Io", "OmegaDot", "sqrtA", "Omega0", "omega", "M0",
             "af0", "af1", "week_mod"]


def _build(path: Path, recs: list[dict], kind: str, week_reference) -> xr.Dataset:
    if not recs:
        raise DataFormatError(f"{path.name}: no almanac records")
    recs = sorted(recs, key=lambda r: r["prn"])
    prns = [int(r["prn"]) for r in recs]
    if len(set(prns)) != len(prns):
        raise DataFormatError(f"{path.name}: duplicate PRN in almanac")
    ds = xr.Dataset(coords={"prn": np.array(prns, dtype=int)})
    ds["sv"] = ("prn", np.array([f"G{p:02d}" for p in prns], dtype="U3"))
    names = [k for k in recs[0] if k not in ("prn", "week_mod", "_line")]
    for k in names:
        ds[k] = ("prn", np.array([r[k] for r in recs], dtype=float))
    weeks = np.array([resolve_week_rollover(int(r["week_mod"]) % 1024, reference=week_reference) for r in recs])
    ds["week"] = ("prn", weeks)
    ds["t_toa"] = ("prn", week_sow_to_gps_seconds(weeks, ds["Toa"].values))
    ds["week_mod1024"] = ("prn", np.array([int(r["week_mod"]) for r in recs]), {"units": "1"})
    for k, u in ALMANAC_UNITS.items():
        if k in ds:
            ds[k].attrs["units"] = u
    ds.attrs.update(format=kind, file=str(path), time_system="GPS")
    return ds


def read_yuma(path: str | Path, *, week_reference=None) -> xr.Dataset:
    """Read a YUMA almanac.

    Parameters
    ----------
    path : str or Path
        The file.
    week_reference : optional
        Epoch that resolves the 10-bit week (:func:`navsofe.gpstime.resolve_week_rollover`;
        default the latest week not in the future).

    Returns
    -------
    xarray.Dataset
        Over ``prn``: the variables of the module docstring (SI: rad, s, m^0.5).
    """
    path = Path(path)
    lines = read_lines(path, "an almanac text file")
    recs: list[dict] = []
    cur: dict | None = None
    start = 0

    def close(lineno: int) -> None:
        if cur is None:
            return
        missing = [k for k in _REQUIRED if k not in cur]
        if missing:
            raise DataFormatError(f"{path.name}: line {lineno}: almanac block started at line {start} "
                                  f"lacks {', '.join(missing)} (truncated?)")
        recs.append(cur)

    for i, ln in enumerate(lines, start=1):
        s = ln.strip()
        if not s:
            continue
        if s.startswith("*"):
            close(i)
            cur, start = {}, i
            continue
        if ":" not in s:
            raise DataFormatError(f"{path.name}: line {i}: expected 'label: value', got {s[:40]!r}")
        label, _, value = s.partition(":")
        key = _YUMA_KEYS.get(label.strip().lower())
        if key is None:
            raise DataFormatError(f"{path.name}: line {i}: unknown YUMA label {label.strip()!r}")
        if cur is None:
            raise DataFormatError(f"{path.name}: line {i}: value before the first '****' block header")
        try:
            cur[key] = float(value.strip())
        except ValueError:
            raise DataFormatError(f"{path.name}: line {i}: {label.strip()}: {value.strip()!r} is not a number") from None
        if not np.isfinite(cur[key]):
            raise DataFormatError(f"{path.name}: line {i}: {label.strip()}: {value.strip()!r} is not a finite number")
    close(len(lines))
    return _build(path, recs, "YUMA", week_reference)


def read_sem(path: str | Path, *, week_reference=None) -> xr.Dataset:
    """Read a SEM almanac (semicircles converted to radians, inclination made total).

    Parameters
    ----------
    path : str or Path
        The file.
    week_reference : optional
        Epoch that resolves the 10-bit week (see :func:`read_yuma`).

    Returns
    -------
    xarray.Dataset
        Over ``prn``: the YUMA variables plus ``svn``, ``ura`` and ``config``.
    """
    path = Path(path)
    lines = read_lines(path, "an almanac text file")
    tokens: list[tuple[int, str]] = []  # (line number, non-blank line)
    for i, ln in enumerate(lines, start=1):
        if ln.strip():
            tokens.append((i, ln))
    if len(tokens) < 2:
        raise DataFormatError(f"{path.name}: line 1: SEM header ('n name' and 'week toa') missing")
    try:
        n = int(tokens[0][1].split()[0])
        week_mod, toa = tokens[1][1].split()[:2]
        week_mod, toa = int(week_mod), float(toa)
    except (ValueError, IndexError):
        raise DataFormatError(f"{path.name}: line {tokens[0][0]}: bad SEM header") from None
    body = tokens[2:]
    if len(body) < 8 * n:
        lineno = body[-1][0] if body else tokens[1][0]
        raise DataFormatError(f"{path.name}: line {lineno}: {len(body) // 8} complete records of the "
                              f"{n} in the header (truncated)")
    pi = np.pi
    recs = []
    for k in range(n):
        rec = body[8 * k: 8 * k + 8]

        def nums(j: int, count: int, rec=rec) -> list[float]:
            lineno, txt = rec[j]
            parts = txt.split()
            if len(parts) != count:
                raise DataFormatError(f"{path.name}: line {lineno}: {len(parts)} values where {count} are expected")
            try:
                values = [float(p) for p in parts]
            except ValueError:
                raise DataFormatError(f"{path.name}: line {lineno}: {txt.strip()!r} is not numeric") from None
            if not np.all(np.isfinite(values)):
                raise DataFormatError(f"{path.name}: line {lineno}: {txt.strip()!r} holds a value that is not finite")
            return values

        (prn,), (svn,), (ura,) = nums(0, 1), nums(1, 1), nums(2, 1)
        e, di, odot = nums(3, 3)
        sqa, om0, w = nums(4, 3)
        m0, af0, af1 = nums(5, 3)
        (health,) = nums(6, 1)
        (config,) = nums(7, 1)
        recs.append({
            "prn": int(prn), "health": health, "Eccentricity": e, "Toa": toa, "Io": (0.30 + di) * pi,
            "OmegaDot": odot * pi, "sqrtA": sqa, "Omega0": om0 * pi, "omega": w * pi, "M0": m0 * pi,
            "af0": af0, "af1": af1, "week_mod": week_mod, "svn": svn, "ura": ura, "config": config,
        })
    return _build(path, recs, "SEM", week_reference)


def read_default_almanac(*, week_reference=None) -> xr.Dataset:
    """Read the YUMA almanac shipped with navsofe (:data:`DEFAULT_ALMANAC`).

    Parameters
    ----------
    week_reference : optional
        Epoch that resolves the 10-bit week (see :func:`read_yuma`).

    Returns
    -------
    xarray.Dataset
        As :func:`read_yuma`.
    """
    ref = resources.files("navsofe").joinpath("gnss", "data", DEFAULT_ALMANAC)
    with resources.as_file(ref) as p:
        return read_yuma(p, week_reference=week_reference)
