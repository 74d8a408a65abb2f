"""Files in, plain data out (xarray Datasets, NumPy arrays), and results and solutions out:
results netCDF files and restarts, trajectories, RINEX 2/3 observations and navigation, SP3,
YUMA/SEM almanacs, UBX logs, RTKLIB .pos, IMU CSV logs, generic CSV/Parquet/DataFrame tables (:mod:`navsofe.io.tables`); .pos and KML export. Text is read in
one place (:func:`read_lines`: gzip and binary detection). io imports no model and no gnss.
Public names (imported on first use) are listed in ``__all__``.
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "results": ("read_results", "write_results", "read_restart", "covariance_dataset", "montecarlo_dataset"),
    "trajectory": ("read_trajectory", "write_trajectory"),
    "rinex": ("read_rinex_obs", "read_rinex_nav"),
    "rinex_nav3": ("read_rinex3_nav",),
    "sp3": ("read_sp3",),
    "almanac": ("read_yuma", "read_sem", "read_default_almanac"),
    "ubx": ("read_ubx", "UbxLog"),
    "pos": ("read_pos",),
    "imu_log": ("read_imu_log",),
    "solution": ("write_pos", "write_kml"),
    "text": ("read_lines",),
    "tables": ("read_table", "TimeSpec"),
    "schemas": ("read_imu_table", "read_fixes_table", "read_reference_table", "ImuTableSpec", "FixTableSpec"),
})
