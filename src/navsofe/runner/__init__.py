"""Running a scenario: the :func:`run` API (covariance or Monte Carlo), the executors of Monte
Carlo blocks (serial, local processes, Dask) and checkpoints. Public names (imported on first
use) are listed in ``__all__``; the parameter sweep is :func:`navsofe.sweep` (module
:mod:`navsofe.runner.sweep`, not exported here because it shares its module's name).
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "api": ("run",),
    "executors": ("run_serial", "run_processes", "run_dask"),
    "checkpoint": ("Checkpoint",),
})
