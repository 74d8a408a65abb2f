"""Reading data files: the one place that opens them, decompresses ``.gz``, tells binary data
from text, and turns an unreadable file into a :class:`~navsofe.errors.DataFormatError`.

Every text reader of :mod:`navsofe.io` (RINEX, SP3, YUMA/SEM almanacs, RTKLIB ``.pos``, IMU
CSV logs) takes its lines from :func:`read_lines`; the binary readers (UBX, time tags) take
their bytes from :func:`read_bytes` or :func:`open_binary`.
"""

from __future__ import annotations

import gzip
from pathlib import Path
from typing import BinaryIO

from navsofe.errors import DataFormatError

__all__ = ["read_bytes", "open_binary", "read_lines", "is_binary", "SNIFF_BYTES"]

#: How much of a file the binary test looks at: a NUL byte there means binary data (the
#: heuristic of git and of ``file``; no text format read here contains NUL).
SNIFF_BYTES = 8000


def read_bytes(path: str | Path) -> bytes:
    """The file's bytes (an unreadable file raises DataFormatError naming it)."""
    path = Path(path)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise DataFormatError(f"{path}: cannot read ({exc.strerror})") from None


def open_binary(path: str | Path) -> BinaryIO:
    """The file opened for reading bytes (an unreadable file raises DataFormatError naming it)."""
    path = Path(path)
    try:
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
        except (OSError, EOFError) as exc:
            raise DataFormatError(f"{path}: corrupt gzip stream ({exc})") from None
    if is_binary(raw):
        raise DataFormatError(f"{path}: binary data, not {what}")
    return raw.decode("ascii", errors="replace").splitlines()
