"""Trajectories: the PROFGEN profile generator and the strapdown INS mechanisation.

* :func:`navsofe.trajectory.generator.generate_profile` - TOML profile -> xarray.Dataset
* :func:`navsofe.trajectory.generator.static_trajectory`, ``straight_trajectory``,
  ``level_turn_trajectory`` - simple verification trajectories
* :func:`navsofe.trajectory.strapdown.strapdown` (module ``navsofe.trajectory.strapdown``),
  :func:`mechanize_trajectory`, :class:`ImuErrors` - increments -> navigation solution
"""

from __future__ import annotations

import importlib

__all__ = [
    "generate_profile",
    "static_trajectory",
    "straight_trajectory",
    "level_turn_trajectory",
    "mechanize_trajectory",
    "ImuErrors",
]

_GENERATOR = ("generate_profile", "static_trajectory", "straight_trajectory",
              "level_turn_trajectory")
_STRAPDOWN = ("mechanize_trajectory", "ImuErrors")


def __getattr__(name: str):
    if name in _GENERATOR:
        return getattr(importlib.import_module("navsofe.trajectory.generator"), name)
    if name in _STRAPDOWN:
        return getattr(importlib.import_module("navsofe.trajectory.strapdown"), name)
    raise AttributeError(f"module 'navsofe.trajectory' has no attribute {name!r}")
