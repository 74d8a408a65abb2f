"""Shared test fixtures: the real data sets in ``<repo>/../shared/data``."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


def _data_dir() -> Path:
    env = os.environ.get("NAVSOFE_SHARED_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``<repo>/../shared/data`` (or $NAVSOFE_SHARED_DATA); skips if it is absent."""
    d = _data_dir()
    if not d.is_dir():
        pytest.skip(f"real test data not found at {d} (expected a copy of shared/ beside the repository)")
    return d
