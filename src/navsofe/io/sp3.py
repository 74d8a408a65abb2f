"""SP3 precise orbit and clock files (SP3-a, -c and -d).

A small line-by-line reader (format: Remondi 1989 for SP3-a; Hilla 2002/2016 for SP3-c/-d), so
that errors can name the line; ``georinex.load_sp3`` reads the same files and is used in the
tests as a cross-check. Units are converted to SI:

* ``position`` (P records, km in the file) -> m, ECEF of the file's frame (``attrs["frame"]``);
* ``clock`` (us) -> s; the bad/absent value 999999.999999 -> NaN; a position of 0,0,0 -> NaN;
* ``velocity`` (V records, dm/s) -> m/s; ``clock_rate`` (1e-4 us/s) -> s/s.

Time: the epochs are on the file's time system (``%c`` line of SP3-c/d; GPS for SP3-a), given as
``datetime64[ns]`` on that scale.

Refused (:class:`~navsofe.errors.DataFormatError` naming the line): an epoch that is not after
the previous one (time going backwards or repeated: spliced or corrupt files), and a ``nan`` or
``inf`` in a record (the format marks absent values with 0.000000 and 999999.999999, never so). By the SP3 convention the clock does *not* include the periodic
relativistic term (the user adds -2 r.v/c^2).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from navsofe.errors import DataFormatError
from navsofe.io.text import read_lines

__all__ = ["read_sp3"]

_BAD_CLOCK = 999999.0


def _sv_id(token: str) -> str:
    if len(token) == 3 and token[0].isalpha():
        return token[0] + token[1:].replace(" ", "0")
    return "G" + f"{int(token):02d}"  # SP3-a: no system letter means GPS


def read_sp3(path: str | Path) -> xr.Dataset:
    """Read an SP3-a/c/d precise orbit file.

    Parameters
    ----------
    path : str or Path
        The file (``.gz`` is decompressed).

    Returns
    -------
    xarray.Dataset
        Dims ``(time, sv, axis)``: ``position`` [m], ``clock`` (time, sv) [s], and with V records
        ``velocity`` [m/s] and ``clock_rate`` [s/s]. ``attrs``: ``version``, ``frame``,
        ``orbit_type``, ``agency``, ``time_system``, ``interval`` [s], ``file``.

    Raises
    ------
    navsofe.errors.DataFormatError
        A malformed line (named by its number).
    """
    path = Path(path)
    lines = read_lines(path, "an SP3 text file")
    name = path.name

    def err(i: int, msg: str) -> DataFormatError:
        return DataFormatError(f"{name}: line {i + 1}: {msg}")

    if len(lines) < 2 or not lines[0].startswith("#") or not lines[1].startswith("##"):
        raise DataFormatError(f"{name}: line 1: not an SP3 file (expected '#a', '#c' or '#d' header)")
    l0 = lines[0]
    version = l0[1:2]
    if version not in ("a", "b", "c", "d"):
        raise err(0, f"unknown SP3 version {version!r}")
    try:
        n_epochs = int(l0[32:39])
    except ValueError:
        raise err(0, f"bad number of epochs {l0[32:39]!r}") from None
    frame = l0[46:51].strip()
    orbit_type = l0[52:55].strip()
    agency = l0[56:60].strip()
    try:
        interval = float(lines[1][24:38])
    except ValueError:
        raise err(1, "bad epoch interval") from None
    # satellite list
    svs: list[str] = []
    n_sv = None
    time_system = "GPS"
    i = 2
    while i < len(lines) and not lines[i].startswith("*"):
        ln = lines[i]
        if ln.startswith("+ "):
            if n_sv is None:
                try:
                    n_sv = int(ln[3:6])
                except ValueError:
                    raise err(i, "bad number of satellites") from None
            for k in range(17):
                tok = ln[9 + 3 * k: 12 + 3 * k]
                if len(svs) < n_sv and tok.strip() and tok.strip() != "0":
                    try:
                        svs.append(_sv_id(tok))
                    except ValueError:
                        raise err(i, f"bad satellite id {tok!r}") from None
        elif ln.startswith("%c") and version in ("c", "d") and i == _first(lines, "%c"):
            ts = ln[9:12].strip()
            if ts and ts != "ccc":
                time_system = ts
        i += 1
    if n_sv is None or len(svs) != n_sv:
        raise DataFormatError(f"{name}: header lists {len(svs)} satellites, expected {n_sv}")
    index = {s: k for k, s in enumerate(svs)}
    pos = np.full((n_epochs, n_sv, 3), np.nan)
    clk = np.full((n_epochs, n_sv), np.nan)
    vel = np.full((n_epochs, n_sv, 3), np.nan)
    rate = np.full((n_epochs, n_sv), np.nan)
    times: list[np.datetime64] = []
    have_v = False
    e = -1
    seen_eof = False
    for j in range(i, len(lines)):
        ln = lines[j]
        if ln.startswith("EOF"):
            seen_eof = True
            break
        if not ln.strip():
            continue
        tag = ln[0]
        if tag == "*":
            e += 1
            if e >= n_epochs:
                raise err(j, f"more epochs than the {n_epochs} in the header")
            try:
                yr, mo, dy, hh, mi = (int(x) for x in ln[3:31].split()[:5])
                sec = float(ln[3:31].split()[5])
            except (ValueError, IndexError):
                raise err(j, f"bad epoch line {ln[:31]!r}") from None
            if not 0.0 <= sec < 61.0:
                raise err(j, f"bad epoch line {ln[:31]!r} (seconds {sec!r})")
            whole = int(np.floor(sec))
            try:
                t = (np.datetime64(f"{yr:04d}-{mo:02d}-{dy:02d}T{hh:02d}:{mi:02d}:{whole:02d}", "ns")
                     + np.timedelta64(int(round((sec - whole) * 1e9)), "ns"))
            except ValueError:
                raise err(j, f"bad epoch line {ln[:31]!r}") from None
            if times and t <= times[-1]:
                raise err(j, f"epoch {t} is not after the previous epoch {times[-1]} "
                             "(time going backwards or repeated)")
            times.append(t)
        elif tag in "PV" and not ln.startswith(("PV", "VP")):
            if e < 0:
                raise err(j, "position/velocity record before the first epoch line")
            try:
                sv = _sv_id(ln[1:4])
                x, y, z = float(ln[4:18]), float(ln[18:32]), float(ln[32:46])
                c_txt = ln[46:60].strip()
                c = float(c_txt) if c_txt else _BAD_CLOCK
            except ValueError:
                raise err(j, f"bad {tag} record {ln[:60]!r}") from None
            if not all(np.isfinite((x, y, z, c))):
                raise err(j, f"{tag} record {ln[:60]!r} holds a value that is not a finite number")
            k = index.get(sv)
            if k is None:
                raise err(j, f"satellite {sv} is not in the header list")
            if tag == "P":
                if (x, y, z) != (0.0, 0.0, 0.0):
                    pos[e, k] = (x * 1e3, y * 1e3, z * 1e3)
                if abs(c) < _BAD_CLOCK:
                    clk[e, k] = c * 1e-6
            else:
                have_v = True
                if (x, y, z) != (0.0, 0.0, 0.0):
                    vel[e, k] = (x * 0.1, y * 0.1, z * 0.1)
                if abs(c) < _BAD_CLOCK:
                    rate[e, k] = c * 1e-10
        elif tag == "E" or ln.startswith(("%", "/*", "+")):
            continue
        else:
            raise err(j, f"unexpected record {ln[:20]!r}")
    if e + 1 < n_epochs:
        last = len(lines)
        raise DataFormatError(f"{name}: line {last}: file ends after {e + 1} of the {n_epochs} epochs "
                              f"in the header (truncated{'' if seen_eof else ', no EOF line'})")
    ds = xr.Dataset(coords={"time": np.array(times, dtype="datetime64[ns]"), "sv": svs,
                            "axis": ["x", "y", "z"]})
    ds["position"] = (("time", "sv", "axis"), pos, {"units": "m", "long_name": "satellite position (ECEF)"})
    ds["clock"] = (("time", "sv"), clk, {"units": "s", "long_name": "satellite clock offset (no relativistic term)"})
    if have_v:
        ds["velocity"] = (("time", "sv", "axis"), vel, {"units": "m/s", "long_name": "satellite velocity (ECEF)"})
        ds["clock_rate"] = (("time", "sv"), rate, {"units": "s/s", "long_name": "satellite clock rate"})
    ds["time"].attrs["time_system"] = time_system
    ds.attrs.update(version=version, frame=frame, orbit_type=orbit_type, agency=agency,
                    time_system=time_system, interval=interval, file=str(path))
    return ds


def _first(lines: list[str], prefix: str) -> int:
    for k, ln in enumerate(lines):
        if ln.startswith(prefix):
            return k
        if ln.startswith("*"):
            break
    return -1
