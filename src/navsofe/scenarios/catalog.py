"""The shipped scenarios: where they are and what each is (read from their TOML headers).

Kept apart from :mod:`navsofe.scenarios.loader` (which builds models and imports NumPy) so that
``navsofe scenarios`` answers without importing the numerical stack.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

__all__ = ["library_dir", "list_scenarios"]


def library_dir() -> Path:
    """The folder of the shipped scenario files."""
    return Path(str(resources.files("navsofe.scenarios") / "library"))


def list_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of every shipped scenario."""
    out = []
    for p in sorted(library_dir().glob("*.toml")):
        try:
            with open(p, "rb") as fh:
                spec = tomllib.load(fh)
            desc = str(spec.get("scenario", {}).get("description", "")).strip().splitlines()
            out.append((p.stem, desc[0] if desc else ""))
        except (OSError, tomllib.TOMLDecodeError):
            out.append((p.stem, "(unreadable)"))
    return out
