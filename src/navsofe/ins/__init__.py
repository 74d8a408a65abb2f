"""Aided inertial navigation over recorded data: IMU error models and Allan variance, the INS
error-state model, coarse alignment, lever arms, loosely and tightly coupled GNSS aiding,
vehicle motion constraints, and the closed-loop filter / RTS smoother on navsofe's engine.

The pipeline takes data objects and settings (:func:`process`); reading the files a
configuration names is :mod:`navsofe.scenarios.processing`'s job. Public names (imported on
first use) are listed in ``__all__``. See ``docs/real-data.md`` for the processing
configuration and the results on real data.
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "pipeline": ("process", "ProcessInput", "ProcessResult"),
    "settings": ("ProcessSettings", "GnssSettings", "AlignmentSettings", "ConstraintSettings", "FilterSettings", "OutageSettings"),
    "imu_data": ("ImuData",),
    "imu_model": ("ImuErrorModel", "TriadModel"),
    "allan": ("fit_allan", "AllanFit"),
    "alignment": ("static_alignment", "StaticAlignment"),
    "calibration": ("calibrate_innovations", "NoiseCalibration"),
    "tight": ("TightInput",),
})
