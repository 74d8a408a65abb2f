"""GNSS: satellite orbits (broadcast, SP3, almanac; Galileo, BeiDou, GLONASS), geometry, receiver
channels, single-point positioning, fault detection and exclusion, diagnostics.

Modules: :mod:`~navsofe.gnss.ephemeris`, :mod:`~navsofe.gnss.systems`, :mod:`~navsofe.gnss.glonass`,
:mod:`~navsofe.gnss.almanac`, :mod:`~navsofe.gnss.geometry`, :mod:`~navsofe.gnss.atmosphere`,
:mod:`~navsofe.gnss.receiver`, :mod:`~navsofe.gnss.spp`, :mod:`~navsofe.gnss.fde`,
:mod:`~navsofe.gnss.diagnostics` (GPS time is :mod:`navsofe.gpstime`, the ENU <-> ECEF rotation
:func:`navsofe.frames.dcm_nav_from_gps`). The public names below are imported on first use, so
importing the package imports none of them. It computes on data and reads no files: the readers
of :mod:`navsofe.io` return the xarray Datasets its classes take, and gnss never imports io.
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "spp": ("solve_spp", "solve_epoch", "SppOptions", "EpochSolution"),
    "ephemeris": ("BroadcastEphemeris", "PreciseEphemeris", "SatState", "state_at_transmission"),
    "systems": ("MultiEphemeris",),
    "almanac": ("Constellation",),
    "receiver": ("select_channels",),
    "geometry": ("elevation_azimuth", "dops"),
    "atmosphere": ("klobuchar_delay", "tropo_delay"),
    "fde": ("iterative_exclusion",),
    "diagnostics": ("pseudorange_diagnostics",),
})
