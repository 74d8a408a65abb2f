"""Shared helpers for the INS tests: the real-data folder and synthetic aided-INS set-ups."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DATA = REPO.parent / "shared" / "data" / "rtklibexplorer-GNSS_IMU"


@pytest.fixture
def rtk_data() -> Path:
    if not (DATA / "drive_0708" / "imu_1934.csv").is_file():
        pytest.skip(f"real data not found at {DATA} (needs <repo>/../shared/data)")
    return DATA
