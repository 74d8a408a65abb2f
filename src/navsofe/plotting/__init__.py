"""Plots (matplotlib, imported when a plot is drawn): results of an analysis, trajectories,
recorded-data solutions, SPP errors and pseudorange diagnostics. Public names (imported on
first use) are listed in ``__all__``.
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "results": ("plot_results",),
    "trajectory": ("plot_trajectory",),
    "solution": ("plot_solution",),
    "gnss": ("plot_spp_errors", "plot_pseudorange_diagnostics"),
})
