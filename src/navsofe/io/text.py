"""Reading text data files: one place that turns an unreadable file into a DataFormatError."""

from __future__ import annotations

from pathlib import Path

from navsofe.errors import DataFormatError


def read_lines(path: str | Path) -> list[str]:
    """The file's lines, decoded as ASCII (undecodable bytes replaced, so that a corrupted
    byte shows up as a parse error on its line rather than a UnicodeDecodeError)."""
    path = Path(path)
    try:
        return path.read_bytes().decode("ascii", errors="replace").splitlines()
    except OSError as exc:
        raise DataFormatError(f"{path}: cannot read ({exc.strerror})") from None
