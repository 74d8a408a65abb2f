"""Trajectories: the PROFGEN profile generator and the strapdown INS mechanisation.

* :func:`navsofe.trajectory.generator.generate_profile` - TOML profile -> xarray.Dataset
* :func:`navsofe.trajectory.generator.static_trajectory`, ``straight_trajectory``,
  ``level_turn_trajectory`` - simple verification trajectories
* :func:`navsofe.trajectory.strapdown.strapdown`, ``mechanize_trajectory`` - increments ->
  navigation solution
"""

from __future__ import annotations

__all__ = [
    "generate_profile",
    "static_trajectory",
    "straight_trajectory",
    "level_turn_trajectory",
    "strapdown",
    "mechanize_trajectory",
    "ImuErrors",
]


def __getattr__(name: str):
    if name in ("generate_profile", "static_trajectory", "straight_trajectory",
                "level_turn_trajectory"):
        from navsofe.trajectory import generator

        return getattr(generator, name)
    if name in ("strapdown", "mechanize_trajectory", "ImuErrors"):
        from navsofe.trajectory import strapdown

        return getattr(strapdown, name)
    raise AttributeError(f"module 'navsofe.trajectory' has no attribute {name!r}")
