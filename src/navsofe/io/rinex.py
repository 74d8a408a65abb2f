"""RINEX 2.xx / 3.0x observation and GPS navigation files, read through georinex.

The parsing of values is georinex's (``georinex.load``); navsofe adds

* a structural check of the file first (header, epoch lines, record lengths, numeric fields),
  so that a malformed or truncated file raises :class:`navsofe.errors.DataFormatError` naming
  the file and the line, instead of a traceback from deep inside the parser;
* units (``attrs["units"]``) and the time system on every variable;
* for navigation files, a flat one-row-per-broadcast-ephemeris table (dimension ``record``,
  :mod:`navsofe.io.navrecords`), the form :class:`navsofe.gnss.ephemeris.BroadcastEphemeris` consumes.

The text is read by :func:`navsofe.io.text.read_lines` (``.gz`` decompressed, binary data refused).

Fallback (documented exception to "use georinex"): georinex 1.16 reads RINEX 2 navigation data
as fixed 19-character fields (the RINEX 2.11 ``D19.12`` format). Files written with a different
field width -- e.g. Stanford's ``ephVote`` program writes 20-character fields, as in
``sugl0010.20n`` of the MAAST set -- make it raise ``ValueError: could not convert string to
float``; georinex also drops *every* record of a satellite that has two records with the same
time of clock ("duplicate times detected, skipping SV"). In those two cases, and only for
RINEX 2 GPS navigation files, the records are taken from navsofe's own tolerant parser (numbers
found by pattern rather than by column), which is also the structural checker, and
``attrs["reader"]`` says so.

Time: epochs are GPST for GPS files (RINEX time system ``GPS``); coordinates are
``datetime64[ns]`` on that scale (see :mod:`navsofe.gpstime`).
"""

from __future__ import annotations

import io
import logging
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from navsofe.errors import DataFormatError, DataWarning
from navsofe.io.navrecords import NAV_FIELDS, NAV_UNITS, nav_records
from navsofe.io.text import read_lines

__all__ = [
    "read_rinex_obs",
    "read_rinex_nav",
    "rinex_header",
    "NAV_FIELDS",
    "NAV_UNITS",
    "OBS_UNITS",
]

#: Units by the first letter of a RINEX observation code
OBS_UNITS = {"C": "m", "P": "m", "L": "cycles", "D": "Hz", "S": "dB-Hz"}

_NUM = re.compile(r"[+-]?(?:\d+\.\d*|\.\d+)(?:[EeDd][+-]?\d+)?")
_NAV_LINES = {"G": 8, "E": 8, "C": 8, "J": 8, "I": 8, "R": 4, "S": 4}


#: What :func:`navsofe.io.text.read_lines` calls a RINEX file in its messages.
_WHAT = "a RINEX text file"


def _err(path: Path, lineno: int, msg: str) -> DataFormatError:
    return DataFormatError(f"{path.name}: line {lineno}: {msg}")


@dataclass
class _Header:
    version: float
    filetype: str  # 'O', 'N', ...
    system: str
    lines: list[str]
    end: int  # index of the first line after END OF HEADER
    obs_types: dict[str, list[str]]


def _parse_header(path: Path, lines: list[str]) -> _Header:
    if not lines:
        raise DataFormatError(f"{path.name}: empty file")
    first = lines[0]
    if "RINEX VERSION" not in first[60:]:
        raise _err(path, 1, "first line is not 'RINEX VERSION / TYPE'")
    try:
        version = float(first[:9])
    except ValueError:
        raise _err(path, 1, f"bad RINEX version field {first[:9]!r}") from None
    filetype = first[20:21].upper()
    system = first[40:41].upper() or "G"
    end = None
    for i, ln in enumerate(lines):
        if "END OF HEADER" in ln[60:]:
            end = i + 1
            break
    if end is None:
        raise DataFormatError(f"{path.name}: no 'END OF HEADER' line (truncated header?)")
    obs_types: dict[str, list[str]] = {}
    if filetype == "O":
        if version < 3:
            types: list[str] = []
            n = None
            for i in range(end):
                ln = lines[i]
                if "# / TYPES OF OBSERV" in ln[60:]:
                    if n is None:
                        try:
                            n = int(ln[:6])
                        except ValueError:
                            raise _err(path, i + 1, "bad number of observation types") from None
                    types += ln[6:60].split()
            if n is None or len(types) != n:
                raise DataFormatError(
                    f"{path.name}: header '# / TYPES OF OBSERV' lists {len(types)} types, expected {n}")
            obs_types[""] = types
        else:
            cur = None
            for i in range(end):
                ln = lines[i]
                if "SYS / # / OBS TYPES" in ln[60:]:
                    if ln[0] != " ":
                        cur = ln[0]
                        try:
                            nt = int(ln[3:6])
                        except ValueError:
                            raise _err(path, i + 1, "bad number of observation types") from None
                        obs_types[cur] = []
                        obs_types[cur + "#"] = [str(nt)]
                    if cur is None:
                        raise _err(path, i + 1, "continuation line before a system line")
                    obs_types[cur] += ln[7:60].split()
            for k in [k for k in obs_types if k.endswith("#")]:
                sys_ = k[0]
                if len(obs_types[sys_]) != int(obs_types[k][0]):
                    raise DataFormatError(
                        f"{path.name}: 'SYS / # / OBS TYPES' for {sys_} lists "
                        f"{len(obs_types[sys_])} types, expected {obs_types[k][0]}")
                del obs_types[k]
    return _Header(version, filetype, system, lines, end, obs_types)


def rinex_header(path: str | Path) -> dict:
    """The header of a RINEX file as ``{label: [text, ...]}`` plus ``version`` and ``filetype``."""
    path = Path(path)
    lines = read_lines(path, _WHAT)
    hdr = _parse_header(path, lines)
    out: dict = {"version": hdr.version, "filetype": hdr.filetype, "system": hdr.system}
    for ln in lines[: hdr.end]:
        out.setdefault(ln[60:].strip(), []).append(ln[:60])
    return out


def _check_float_field(path: Path, lineno: int, text: str, what: str) -> bool:
    """Whether the field is blank or a finite number (``nan``, ``inf`` give False); any other
    text raises DataFormatError naming the line."""
    s = text.strip()
    if s:
        try:
            return math.isfinite(float(s.replace("D", "E").replace("d", "e")))
        except ValueError:
            raise _err(path, lineno, f"{what}: {text.strip()!r} is not a number") from None
    return True


@dataclass
class _ObsScan:
    """What the structural check of an observation file found: each observation epoch with its
    record's line range ``[first, end)``, and the observation fields that are not finite
    numbers ``(line index, first column, end column)``."""

    records: list[tuple[np.datetime64, int, int]]
    nonfinite: list[tuple[int, int, int]]


def _epoch_ns(year: int, mo: int, dd: int, hh: int, mi: int, sec_txt: str) -> np.datetime64:
    """Exact epoch from the text of the seconds field (F11.7: 0.1 us), avoiding float rounding."""
    whole, _, frac = sec_txt.strip().partition(".")
    ns = int((frac + "000000000")[:9]) if frac else 0
    base = np.datetime64(f"{year:04d}-{mo:02d}-{dd:02d}T{hh:02d}:{mi:02d}:00", "ns")
    return base + np.timedelta64(int(whole or 0) * 1_000_000_000 + ns, "ns")


def _check_obs2(path: Path, hdr: _Header) -> _ObsScan:
    scan = _ObsScan([], [])
    lines = hdr.lines
    ntypes = len(hdr.obs_types[""])
    lines_per_sv = (ntypes + 4) // 5
    i = hdr.end
    n = len(lines)
    while i < n:
        ln = lines[i]
        if not ln.strip():
            i += 1
            continue
        lineno = i + 1
        try:
            flag = int(ln[28:29] or "0")
            nsat = int(ln[29:32])
        except ValueError:
            raise _err(path, lineno, f"expected an epoch line, got {ln[:40]!r}") from None
        if flag > 1 and flag != 6:  # event: nsat header/special records follow
            i += 1 + nsat
            if i > n:
                raise _err(path, n, "file ends inside an event record (truncated)")
            continue
        try:
            for j, (a, b) in enumerate([(1, 3), (4, 6), (7, 9), (10, 12), (13, 15)]):
                int(ln[a:b])
                if j == 0 and not ln[a:b].strip():
                    raise ValueError
            sec = float(ln[15:26])
            if not 0.0 <= sec < 61.0:
                raise ValueError
            yy = int(ln[1:3])
            ep = _epoch_ns(yy + (2000 if yy < 80 else 1900), int(ln[4:6]), int(ln[7:9]),
                           int(ln[10:12]), int(ln[13:15]), ln[15:26])
        except ValueError:
            raise _err(path, lineno, f"bad epoch time {ln[:26]!r}") from None
        first = i
        sv_lines = (nsat + 11) // 12
        i += sv_lines
        need = nsat * lines_per_sv
        if i + need > n:
            raise _err(path, n, f"file ends inside the epoch record started at line {lineno} "
                                f"({nsat} satellites x {lines_per_sv} lines expected; truncated)")
        for k in range(need):
            row = lines[i + k]
            for s in range(5):
                if not _check_float_field(path, i + k + 1, row[16 * s: 16 * s + 14], "observation"):
                    scan.nonfinite.append((i + k, 16 * s, 16 * s + 14))
        i += need
        scan.records.append((ep, first, i))
    return scan


def _check_obs3(path: Path, hdr: _Header) -> _ObsScan:
    scan = _ObsScan([], [])
    lines = hdr.lines
    i = hdr.end
    n = len(lines)
    while i < n:
        ln = lines[i]
        if not ln.strip():
            i += 1
            continue
        lineno = i + 1
        if not ln.startswith(">"):
            raise _err(path, lineno, f"expected an epoch line starting with '>', got {ln[:30]!r}")
        try:
            flag = int(ln[31:32] or "0")
            nsat = int(ln[32:35])
            ep = _epoch_ns(int(ln[2:6]), int(ln[7:9]), int(ln[10:12]), int(ln[13:15]), int(ln[16:18]), ln[18:29])
            float(ln[18:29])
        except ValueError:
            raise _err(path, lineno, f"bad epoch line {ln[:35]!r}") from None
        i += 1
        if flag > 1 and flag != 6:
            i += nsat
            continue
        if i + nsat > n:
            raise _err(path, n, f"file ends inside the epoch record started at line {lineno} "
                                f"({nsat} satellite lines expected; truncated)")
        for k in range(nsat):
            row = lines[i + k]
            sys_ = row[:1]
            if sys_ not in hdr.obs_types:
                raise _err(path, i + k + 1, f"satellite {row[:3]!r} of a system not in the header")
            for s in range(len(hdr.obs_types[sys_])):
                if not _check_float_field(path, i + k + 1, row[3 + 16 * s: 3 + 16 * s + 14], "observation"):
                    scan.nonfinite.append((i + k, 3 + 16 * s, 3 + 16 * s + 14))
        i += nsat
        scan.records.append((ep, i - nsat - 1, i))
    return scan


def _monotonic_text(path: Path, hdr: _Header, scan: _ObsScan) -> tuple[io.StringIO | Path, list[np.datetime64]]:
    """The file for georinex and its epochs, in increasing time: an epoch that is not after the
    latest one before it (time going backwards, or repeated) is dropped, and an observation that
    is not a finite number is blanked (read as missing), each with one warning and a count.
    A file without either is passed on as it is."""
    latest = None
    drop: list[tuple[int, int]] = []
    epochs: list[np.datetime64] = []
    for ep, a, b in scan.records:
        if latest is not None and ep <= latest:
            drop.append((a, b))
        else:
            epochs.append(ep)
            latest = ep
    if not drop and not scan.nonfinite:
        return path, epochs
    lines = list(hdr.lines)
    for k, a, b in scan.nonfinite:
        lines[k] = lines[k][:a] + " " * (b - a) + lines[k][b:]
    if drop:
        warnings.warn(f"{path.name}: dropped {len(drop)} epochs whose time is not after the previous epoch's "
                      f"(time going backwards or repeated; the first at line {drop[0][0] + 1})", DataWarning,
                      stacklevel=3)
        for a, b in drop:
            lines[a:b] = [None] * (b - a)
    if scan.nonfinite:
        warnings.warn(f"{path.name}: read {len(scan.nonfinite)} observations that are not finite numbers "
                      f"(nan, inf) as missing (the first at line {scan.nonfinite[0][0] + 1})", DataWarning,
                      stacklevel=3)
    return io.StringIO("\n".join(ln for ln in lines if ln is not None) + "\n"), epochs


def _obs_units(ds: xr.Dataset) -> None:
    for name in ds.data_vars:
        name = str(name)
        if name.endswith("lli"):
            ds[name].attrs.update(units="1", long_name=f"loss-of-lock indicator of {name[:-3]}")
        elif name.endswith("ssi"):
            ds[name].attrs.update(units="1", long_name=f"signal strength indicator of {name[:-3]}")
        else:
            ds[name].attrs["units"] = OBS_UNITS.get(name[0], "")


def read_rinex_obs(path: str | Path, *, systems: str = "G", meas: list[str] | None = None,
                   indicators: bool = True) -> xr.Dataset:
    """Read a RINEX 2/3 observation file (with ``georinex.load``, checked first line by line).

    Parameters
    ----------
    path : str or Path
        The file (``.gz`` is decompressed).
    systems : str
        The constellations to keep ("G", "GREC", ...).
    meas : list of str, optional
        Observation codes to keep (default all).
    indicators : bool
        Also return the loss-of-lock indicators ``<code>lli``.

    Returns
    -------
    xarray.Dataset
        Dims ``(time, sv)``; one variable per observation code (``C1``, ``P2``, ``L1``, ``D1``,
        ``S1`` in RINEX 2; ``C1C``, ``L1C``, ... in RINEX 3) with ``units`` m (code), cycles
        (phase), Hz (Doppler), dB-Hz (C/N0). ``time`` holds the receiver time tags (GPST for GPS
        files); ``attrs``: ``position`` (APPROX POSITION XYZ, m), ``time_system``, ``version``,
        ``interval``, ``marker``, ``file``.

    Raises
    ------
    navsofe.errors.DataFormatError
        A malformed line (named by its number).
    """
    path = Path(path)
    lines = read_lines(path, _WHAT)
    hdr = _parse_header(path, lines)
    if hdr.filetype != "O":
        raise DataFormatError(f"{path.name}: RINEX type {hdr.filetype!r}, not an observation file")
    scan = (_check_obs2 if hdr.version < 3 else _check_obs3)(path, hdr)
    source, epochs = _monotonic_text(path, hdr, scan)
    import georinex

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if isinstance(source, io.StringIO):
                ds = georinex.rinexobs(source, use=set(systems), meas=meas, useindicators=indicators)
            else:
                ds = georinex.load(source, use=set(systems), meas=meas, useindicators=indicators)
    except Exception as exc:  # georinex raises assorted errors on files that passed our checks
        raise DataFormatError(f"{path.name}: georinex could not read it: {type(exc).__name__}: {exc}") from None
    if indicators:
        ds = ds.drop_vars([v for v in ds.data_vars if str(v).endswith("ssi")])
        for v in list(ds.data_vars):
            if str(v).endswith("lli") and str(v)[0] != "L":
                ds = ds.drop_vars(v)
    # georinex 1.16 loses the sub-millisecond part of epochs (GEONET 0759's 00:59:30.0050000 comes
    # back as 00:59:30.004); restore the file's exact 0.1-us epochs when the epochs correspond
    exact = np.unique(np.array(epochs, dtype="datetime64[ns]"))
    if exact.size == ds.sizes["time"]:
        dt = np.abs((exact - ds["time"].values).astype(np.int64))
        if dt.max(initial=0) <= 1_500_000:
            ds = ds.assign_coords(time=exact)
    _obs_units(ds)
    ds["time"].attrs.update(long_name="receiver time tag", time_system=ds.attrs.get("time_system", "GPS"))
    ds.attrs["file"] = str(path)
    ds.attrs["version"] = hdr.version
    ds.attrs.setdefault("time_system", "GPS")
    for ln in lines[: hdr.end]:
        if "MARKER NAME" in ln[60:]:
            ds.attrs["marker"] = ln[:60].strip()
        if "APPROX POSITION XYZ" in ln[60:] and "position" not in ds.attrs:
            ds.attrs["position"] = [float(x) for x in ln[:42].split()]
    if "position" in ds.attrs:
        ds.attrs["position_units"] = "m (ECEF, header APPROX POSITION XYZ)"
    return ds


# ---------------------------------------------------------------- navigation files


def _nav2_records(path: Path, hdr: _Header) -> tuple[list[str], list[np.datetime64], list[list[float]]]:
    """navsofe's tolerant RINEX 2 GPS nav parser / structural checker (see module docstring)."""
    lines = hdr.lines
    svs: list[str] = []
    tocs: list[np.datetime64] = []
    vals: list[list[float]] = []
    i = hdr.end
    n = len(lines)
    nl = _NAV_LINES["G"]
    while i < n:
        ln = lines[i]
        if not ln.strip():
            i += 1
            continue
        lineno = i + 1
        try:
            prn = int(ln[0:2])
            yy, mo, dd, hh, mi = (int(ln[a:a + 3]) for a in (2, 5, 8, 11, 14))
            sec = float(ln[17:22])
        except ValueError:
            raise _err(path, lineno, f"expected a PRN / EPOCH / SV CLK line, got {ln[:22]!r}") from None
        if not (1 <= prn <= 99 and 1 <= mo <= 12 and 1 <= dd <= 31 and hh < 24 and mi < 60):
            raise _err(path, lineno, f"bad PRN or epoch {ln[:22]!r}")
        if i + nl > n:
            raise _err(path, n, f"file ends inside the ephemeris record started at line {lineno} "
                                f"(PRN {prn}; {nl} lines expected; truncated)")
        year = yy + (2000 if yy < 80 else 1900)
        numbers: list[float] = []
        for k in range(nl):
            row = lines[i + k][22:] if k == 0 else lines[i + k][3:]
            found = _NUM.findall(row)
            rest = _NUM.sub("", row).strip()
            if rest:
                raise _err(path, i + k + 1, f"unexpected text {rest[:20]!r} in ephemeris record")
            expected = 3 if k == 0 else 4
            if len(found) > expected or (len(found) < expected and k < nl - 1 and k != 0) or (k == 0 and len(found) != 3):
                raise _err(path, i + k + 1, f"{len(found)} numbers where {expected} are expected")
            numbers += [float(x.replace("D", "E").replace("d", "e")) for x in found]
            numbers += [np.nan] * (expected - len(found))
        svs.append(f"G{prn:02d}")
        whole = int(np.floor(sec))
        tocs.append(np.datetime64(f"{year:04d}-{mo:02d}-{dd:02d}T{hh:02d}:{mi:02d}:{whole:02d}", "ns")
                    + np.timedelta64(int(round((sec - whole) * 1e9)), "ns"))
        vals.append(numbers[: len(NAV_FIELDS)])
        i += nl
    return svs, tocs, vals


def _nav_header_attrs(lines: list[str], end: int) -> dict:
    attrs: dict = {}
    alpha = beta = None
    for ln in lines[:end]:
        label = ln[60:].strip()
        nums = [float(x.replace("D", "E").replace("d", "e")) for x in _NUM.findall(ln[:60])]
        if label == "ION ALPHA":
            alpha = nums[:4]
        elif label == "ION BETA":
            beta = nums[:4]
        elif label == "IONOSPHERIC CORR" and ln[:4] == "GPSA":
            alpha = [float(ln[5 + 12 * k: 17 + 12 * k].replace("D", "E")) for k in range(4)]
        elif label == "IONOSPHERIC CORR" and ln[:4] == "GPSB":
            beta = [float(ln[5 + 12 * k: 17 + 12 * k].replace("D", "E")) for k in range(4)]
        elif label == "LEAP SECONDS":
            try:
                attrs["leap_seconds"] = int(ln[:6])
            except ValueError:
                pass
    if alpha is not None and len(alpha) == 4:
        attrs["ion_alpha"] = np.array(alpha)
        attrs["ion_alpha_units"] = "s, s/semicircle, s/semicircle^2, s/semicircle^3"
    if beta is not None and len(beta) == 4:
        attrs["ion_beta"] = np.array(beta)
        attrs["ion_beta_units"] = "s, s/semicircle, s/semicircle^2, s/semicircle^3"
    return attrs


def read_rinex_nav(path: str | Path) -> xr.Dataset:
    """Read the GPS broadcast ephemerides of a RINEX 2/3 navigation file.

    Parameters
    ----------
    path : str or Path
        The file (``.gz`` is decompressed).

    Returns
    -------
    xarray.Dataset
        One entry per ephemeris along dimension ``record`` (sorted by ``sv``, then ``toc``):
        ``sv`` ('G05'), ``prn``, ``toc`` (datetime64, GPST), ``t_toc``/``t_toe`` (s since the GPS
        epoch) and the fields of :data:`NAV_FIELDS` with ``units``. ``attrs``:
        ``ion_alpha``/``ion_beta`` (Klobuchar coefficients, when the header has them),
        ``leap_seconds``, ``time_system``, ``file``, ``reader``.

    Raises
    ------
    navsofe.errors.DataFormatError
        A malformed line (named by its number).
    """
    path = Path(path)
    lines = read_lines(path, _WHAT)
    hdr = _parse_header(path, lines)
    if hdr.filetype not in ("N", "G", "E") or (hdr.version >= 3 and hdr.filetype != "N"):
        raise DataFormatError(f"{path.name}: RINEX type {hdr.filetype!r}, not a GPS navigation file")
    if hdr.version >= 3 and hdr.system not in ("G", "M", ""):
        raise DataFormatError(f"{path.name}: RINEX 3 navigation file for system {hdr.system!r}, expected GPS")
    own = None
    if hdr.version < 3:
        if hdr.filetype != "N":
            raise DataFormatError(f"{path.name}: RINEX 2 {hdr.filetype!r} navigation file, expected GPS ('N')")
        own = _nav2_records(path, hdr)
    else:
        _check_nav3(path, hdr)
    import georinex

    reader = f"georinex {georinex.__version__}"
    records = None
    problem = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            logging.getLogger().setLevel(logging.ERROR)
            nav = georinex.load(path, use={"G"})
    except Exception as exc:
        problem = f"georinex failed: {type(exc).__name__}: {exc}"
    else:
        if "sv" in nav.dims and nav.sizes.get("sv", 0) > 0:
            nav = nav.sel(sv=[s for s in nav["sv"].values if str(s).startswith("G")])
            st = nav.stack(rec=("time", "sv"))
            keep = np.isfinite(st["sqrtA"].values)
            st = st.isel(rec=np.nonzero(keep)[0])
            svs = [str(s) for s in st["sv"].values]
            tocs = list(st["time"].values.astype("datetime64[ns]"))
            vals = np.stack([st[f].values if f in st else np.full(len(svs), np.nan) for f in NAV_FIELDS], axis=1)
            if own is not None and len(svs) != len(own[0]):
                problem = (f"georinex returned {len(svs)} of the {len(own[0])} ephemeris records "
                           "(it drops satellites with duplicate times of clock)")
            else:
                records = (svs, tocs, vals)
        else:
            problem = "georinex returned no GPS records"
    if records is None:
        if own is None:
            raise DataFormatError(f"{path.name}: {problem}")
        warnings.warn(f"{path.name}: {problem}; using navsofe's RINEX 2 navigation parser instead",
                      stacklevel=2)
        records = own
        reader = f"navsofe fallback parser ({problem})"
    if not len(records[0]):
        raise DataFormatError(f"{path.name}: no GPS ephemeris records")
    ds = nav_records(*records)
    ds.attrs.update(_nav_header_attrs(lines, hdr.end))
    ds.attrs["file"] = str(path)
    ds.attrs["reader"] = reader
    ds.attrs["version"] = hdr.version
    return ds


def _check_nav3(path: Path, hdr: _Header) -> None:
    lines = hdr.lines
    i = hdr.end
    n = len(lines)
    while i < n:
        ln = lines[i]
        if not ln.strip():
            i += 1
            continue
        lineno = i + 1
        sys_ = ln[:1]
        if sys_ not in _NAV_LINES:
            raise _err(path, lineno, f"expected a record start 'Xnn yyyy mm dd ...', got {ln[:23]!r}")
        try:
            int(ln[1:3]), int(ln[4:8]), int(ln[9:11]), int(ln[12:14]), int(ln[15:17])
            int(ln[18:20]), int(ln[21:23])
        except ValueError:
            raise _err(path, lineno, f"bad SV / EPOCH line {ln[:23]!r}") from None
        nl = _NAV_LINES[sys_]
        if i + nl > n:
            raise _err(path, n, f"file ends inside the record started at line {lineno} (truncated)")
        for k in range(nl):
            row = lines[i + k][23:] if k == 0 else lines[i + k][4:]
            if _NUM.sub("", row).strip():
                raise _err(path, i + k + 1, f"unexpected text in navigation record: {row.strip()[:30]!r}")
        i += nl
