"""Evaluation of a navigation solution against a reference trajectory (errors at the reference
epochs, GNSS outage schedules). Public names (imported on first use): :func:`evaluate`,
:class:`EvaluationResult`, :func:`outage_schedule`, :func:`outage_mask`.
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "evaluation": ("evaluate", "EvaluationResult", "outage_schedule", "outage_mask"),
})
