"""Shared fixtures: the fighter-45n profile generated once per session."""

from __future__ import annotations

import pytest

from navsofe.trajectory.generator import generate_profile
from navsofe.trajectory.profile import load_profile


@pytest.fixture(scope="session")
def fighter_plan():
    return load_profile("fighter-45n")


@pytest.fixture(scope="session")
def fighter100(fighter_plan):
    """The 2-hour fighter flight, trajectory and ideal increments both at 100 Hz."""
    from navsofe.trajectory.generator import generate_plan

    return generate_plan(fighter_plan, rate=100.0, imu_rate=100.0)


__all__ = ["generate_profile"]
