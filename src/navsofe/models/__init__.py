"""Truth and filter models that implement the engine's protocol (:mod:`navsofe.estimation.system`):
generic LTI models and linear measurements, the demo vehicle, the LN-93 INS error model
(:mod:`navsofe.models.ln93`) and the GPS receiver error model and measurements
(:mod:`navsofe.models.gps`), and the registry through which scenario files name them. Models
read no files (the scenario loader hands them data). Public names (imported on first use)
are listed in ``__all__``.
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "base": ("LinearTimeInvariant", "CompositeDynamics", "LinearMeasurement"),
    "generic": ("ReducedFilter", "ReducedMeasurement"),
    "registry": ("register_model", "register_measurement", "model_factory", "measurement_factory", "model_names", "measurement_names"),
})
