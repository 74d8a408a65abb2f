"""Shared helpers for the INS tests: the rtklibexplorer GNSS/IMU folder of the real data."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def rtk_data(shared_data: Path) -> Path:
    """The rtklibexplorer GNSS/IMU data set (the root ``shared_data`` fixture skips when the
    copy of shared/ beside the repository is absent)."""
    d = shared_data / "rtklibexplorer-GNSS_IMU"
    if not (d / "drive_0708" / "imu_1934.csv").is_file():
        pytest.skip(f"the car run is missing from {d}")
    return d
