"""The shipped scenarios: where they are and what each is (read from their TOML headers).

Kept apart from :mod:`navsofe.scenarios.loader` (which builds models and imports NumPy) so that
``navsofe scenarios`` answers without importing the numerical stack.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from navsofe.config import ConfigSource, read_toml

__all__ = ["library_dir", "list_scenarios"]


def library_dir() -> Path:
    """The folder of the shipped scenario files.

    Returns
    -------
    Path
        ``navsofe/scenarios/library`` of the installed package.
    """
    return Path(str(resources.files("navsofe.scenarios") / "library"))


def list_scenarios() -> list[tuple[str, str]]:
    """The shipped scenarios and what each is.

    Each file is read by :func:`navsofe.config.read_toml`: a shipped file that does not parse,
    or whose description is not a string, raises :class:`~navsofe.errors.ScenarioError`
    naming it (a broken shipped scenario is a bug to show, not a line to hide).

    Returns
    -------
    list of (str, str)
        (name, first line of ``[scenario] description``), sorted by name.
    """
    out = []
    for p in sorted(library_dir().glob("*.toml")):
        desc = ConfigSource(p).subtable(read_toml(p), "scenario").string("description", "").strip().splitlines()
        out.append((p.stem, desc[0] if desc else ""))
    return out
