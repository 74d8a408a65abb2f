"""The caller's long-lived objects left out of the garbage collector's scans during a run.

A run allocates many small containers (transitions, tuples, closures), so Python's cyclic
collector runs often; now and then it collects its oldest generation, which scans every object
the process holds (the loaded scenarios, xarray datasets, modules): 0.17-0.19 s on
``ln93-fighter`` in a benchmark process, in about one covariance run of two. ``gc.freeze()``
moves the objects that exist when the run starts into a permanent generation that the
collector skips, ``gc.unfreeze()`` gives them back when it ends: the run's own garbage is
collected as before, and nothing else changes.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["long_lived_frozen"]


@contextmanager
def long_lived_frozen() -> Iterator[None]:
    """Within the block, the collector skips the objects that existed before it (none frozen
    by an enclosing block are given back early: only the outermost block unfreezes)."""
    outer = gc.get_freeze_count() > 0
    if not outer:
        gc.freeze()
    try:
        yield
    finally:
        if not outer:
            gc.unfreeze()
