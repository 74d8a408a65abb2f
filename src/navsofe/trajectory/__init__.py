"""Trajectories: the PROFGEN profile generator and the strapdown INS mechanisation.

* :func:`navsofe.trajectory.generator.generate_profile` - TOML profile -> xarray.Dataset
* :func:`navsofe.trajectory.generator.static_trajectory`, ``straight_trajectory``,
  ``level_turn_trajectory`` - simple verification trajectories
* :func:`load_profile`, :func:`plan_profile` - a TOML profile (file or mapping) -> its plan
* :func:`navsofe.trajectory.strapdown.strapdown` (module ``navsofe.trajectory.strapdown``; not
  exported here because it shares its module's name), :func:`mechanize_trajectory`,
  :class:`ImuErrors` - increments -> navigation solution

These public names are imported on first use.
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "generator": ("generate_profile", "static_trajectory", "straight_trajectory", "level_turn_trajectory"),
    "profile": ("load_profile", "plan_profile"),
    "strapdown": ("mechanize_trajectory", "ImuErrors"),
})
