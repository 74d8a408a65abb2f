"""Reading data files: the one place that opens them, decompresses ``.gz``, tells binary data
from text, and turns an unreadable file into a :class:`~navsofe.errors.DataFormatError`.

Every text reader of :mod:`navsofe.io` (RINEX, SP3, YUMA/SEM almanacs, RTKLIB ``.pos``, IMU
CSV logs) takes its lines from :func:`read_lines`; the binary readers (UBX, time tags) take
their bytes from :func:`read_bytes` or :func:`open_binary`.
"""

from __future__ import annotations

import gzip
import os
import zlib
from pathlib import Path
from typing import BinaryIO

from navsofe.errors import DataFormatError

__all__ = ["read_bytes", "open_binary", "read_lines", "is_binary", "SNIFF_BYTES"]

#: How much of a file the binary test looks at: a NUL byte there means binary data (the
#: heuristic of git and of ``file``; no text format read here contains NUL).
SNIFF_BYTES = 8000


#: The largest data file read [bytes] (environment ``NAVSOFE_MAX_INPUT_BYTES`` overrides it):
#: a day of 1-Hz RINEX or 100-Hz IMU data is tens of MB, and a file is held in memory whole.
MAX_INPUT_BYTES = 1 << 30


def max_input_bytes() -> int:
    """The largest data file :func:`read_bytes` and :func:`open_binary` read.

    Returns
    -------
    int
        The environment's ``NAVSOFE_MAX_INPUT_BYTES`` when set, else :data:`MAX_INPUT_BYTES` [bytes].
    """
    value = os.environ.get("NAVSOFE_MAX_INPUT_BYTES", "")
    return int(value) if value.strip().isdigit() else MAX_INPUT_BYTES


def _check_size(path: Path, size: int) -> None:
    limit = max_input_bytes()
    if size > limit:
        raise DataFormatError(f"{path}: {size} bytes, larger than the {limit} bytes a data file may have "
                              "(set NAVSOFE_MAX_INPUT_BYTES to allow more)")


def read_bytes(path: str | Path) -> bytes:
    """The file's bytes (an unreadable or oversized file raises DataFormatError naming it)."""
    path = Path(path)
    try:
        _check_size(path, path.stat().st_size)
        return path.read_bytes()
    except OSError as exc:
        raise DataFormatError(f"{path}: cannot read ({exc.strerror})") from None


def open_binary(path: str | Path) -> BinaryIO:
    """The file opened for reading bytes (an unreadable file raises DataFormatError naming it)."""
    path = Path(path)
    try:
        _check_size(path, path.stat().st_size)
        return path.open("rb")
    except OSError as exc:
        raise DataFormatError(f"{path}: cannot read ({exc.strerror})") from None


def is_binary(raw: bytes) -> bool:
    """True when the first :data:`SNIFF_BYTES` bytes hold a NUL byte."""
    return b"\x00" in raw[:SNIFF_BYTES]


def read_lines(path: str | Path, what: str = "a text file") -> list[str]:
    """The lines of a text file, read in the one place that knows gzip and binary data.

    A ``.gz`` file is decompressed first. Binary data (:func:`is_binary`) is refused. The text
    is decoded as ASCII with undecodable bytes replaced, so that a corrupted byte shows up as a
    parse error on its line rather than as a UnicodeDecodeError.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        The expected kind of file, for the messages ("a RINEX text file").

    Returns
    -------
    list of str
        The lines, without line ends.

    Raises
    ------
    navsofe.errors.DataFormatError
        Missing, unreadable or binary (one line naming the file and ``what``).
    """
    path = Path(path)
    raw = read_bytes(path)
    if path.suffix.lower() == ".gz":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as exc:
            raise DataFormatError(f"{path}: corrupt gzip stream ({exc})") from None
        _check_size(path, len(raw))
    if is_binary(raw):
        raise DataFormatError(f"{path}: binary data, not {what}")
    return raw.decode("ascii", errors="replace").splitlines()
