"""navsofe: design and evaluate GPS/INS Kalman filters.

Public front door: :func:`load_scenario`, :func:`run`, :func:`sweep`, :func:`generate_profile`.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__", "load_scenario", "run", "sweep", "generate_profile"]


def __getattr__(name: str):  # lazy imports keep ``import navsofe`` fast
    if name == "load_scenario":
        from navsofe.scenarios.loader import load_scenario

        return load_scenario
    if name == "run":
        from navsofe.runner.api import run

        return run
    if name == "sweep":
        from navsofe.runner.sweep import sweep

        return sweep
    if name == "generate_profile":
        from navsofe.trajectory.generator import generate_profile

        return generate_profile
    raise AttributeError(f"module 'navsofe' has no attribute {name!r}")
