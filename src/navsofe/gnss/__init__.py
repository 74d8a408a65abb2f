"""GNSS: satellite orbits (broadcast, SP3, almanac), geometry, receiver channels, SPP, diagnostics.

Modules: :mod:`~navsofe.gnss.time`, :mod:`~navsofe.gnss.ephemeris`, :mod:`~navsofe.gnss.geometry`,
:mod:`~navsofe.gnss.atmosphere`, :mod:`~navsofe.gnss.spp`. Import them directly; this package
imports nothing at start-up.
"""
