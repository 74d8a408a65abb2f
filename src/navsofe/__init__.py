"""navsofe: design and evaluate GPS/INS Kalman filters.

Public front door: :func:`load_scenario`, :func:`run`, :func:`budget`, :func:`sweep`,
:func:`generate_profile`, :func:`process` (recorded data, files or DataFrames; imported on first use, so that ``import navsofe`` stays fast). Each
subpackage lists its own public names in ``__all__`` (README "Layout"; the API reference of
docs/api.md).
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__version__ = "0.1.0"

_names, __getattr__, __dir__ = lazy_exports(__name__, {
    "scenarios.loader": ("load_scenario",),
    "runner.api": ("run",),
    "analysis.budget": ("budget",),
    "runner.sweep": ("sweep",),
    "trajectory.generator": ("generate_profile",),
    "scenarios.user_data": ("process",),
})
__all__ = ["__version__", *_names]
