"""Processing the user's own data: :func:`process` (``navsofe.process``), the generic tables of a
configuration, and the evaluation against a reference (the GNSS file's RTK-fixed epochs, or a
separate reference file with its lever arm and time offset).

``navsofe.process(config, imu=..., gnss=..., reference=...)`` takes the configuration (a TOML
file, a shipped name or a mapping of its tables) and, for each input, a pandas DataFrame, an
xarray Dataset or a file name in place of the file the configuration names; the declarations
(units, axes, time scale, columns) stay in the configuration's tables (docs/real-data.md, "Bring
your own data"). The run is the one ``navsofe process`` makes from files: the same numbers.

The evaluation (:func:`evaluate_run`): with a ``[reference]`` table the solution is compared with
that trajectory (an RTKLIB ``.pos`` given as ``pos``, or a reference table given as ``table``):
its times on GPST plus ``time_offset`` [s], the solution moved by ``lever_arm`` [m, body
forward-right-down, from the IMU to the reference point], the epochs with ``q <= max_quality``
(default 1) inside the solution's span. Without one, it is against the GNSS fixes' RTK-fixed
(Q = 1) epochs at the GNSS lever arm (as before). The summary counts the epochs compared.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from navsofe.analysis.evaluation import EvaluationResult, evaluate
from navsofe.config import TABLE_KEY, ConfigSource, Table
from navsofe.errors import UserError
from navsofe.gpstime import GPS_EPOCH, gps_minus_utc
from navsofe.ins.pipeline import ProcessResult
from navsofe.io.schemas import REFERENCE_COLUMNS, fix_table_spec, read_reference_table
from navsofe.scenarios.processing import (
    KEYS,
    REMOVED,
    TOP_KEYS,
    check_smoothable,
    config_table,
    load_config,
    process_settings,
    read_inputs,
)

__all__ = ["ProcessRun", "process", "config_from_mapping", "read_reference", "evaluate_run", "evaluation_line"]


@dataclass
class ProcessRun:
    """A processed run: ``result`` (the pipeline's :class:`~navsofe.ins.pipeline.ProcessResult`),
    ``evaluation`` ({"forward", "smoothed"} -> :class:`~navsofe.analysis.evaluation.EvaluationResult`,
    empty without a reference), ``reference`` ("fixes" or the reference's file name, None),
    ``solution`` (the solution Dataset with the reference ``ref_*`` and the ``eval_*``
    attributes)."""

    result: ProcessResult
    solution: xr.Dataset
    evaluation: dict[str, EvaluationResult] = field(default_factory=dict)
    reference: str | None = None

    @property
    def summary(self) -> dict:
        """{"forward"/"smoothed": the evaluation's summary numbers}."""
        return {k: v.summary for k, v in self.evaluation.items()}


def config_from_mapping(mapping: dict, name: str = "<configuration>") -> dict:
    """Check a configuration given as a mapping of its tables (as :func:`load_config` a file).

    Parameters
    ----------
    mapping : dict
        The tables ({"imu": {...}, "gnss": {...}, ...}), values as in the TOML file.
    name : str
        What the messages call it; relative file paths start at the working directory.

    Returns
    -------
    dict
        A checked copy (tables copied), ``"_path"`` set to ``name``.
    """
    cfg = {k: dict(v) if isinstance(v, dict) else v for k, v in mapping.items() if k != "_path"}
    src = ConfigSource(name, style=TABLE_KEY, error=UserError)
    src.table(cfg, "", TOP_KEYS, noun="table")
    for (table, key), why in REMOVED.items():
        if isinstance(cfg.get(table), dict) and key in cfg[table]:
            raise src.error(why, table, key)
    for k, v in cfg.items():
        src.table(v, k, KEYS[k])
    if "imu" not in cfg and cfg.get("process", {}).get("mode") != "odometry":  # odometry + GNSS: no IMU
        raise src.error("missing table [imu]")
    cfg.setdefault("gnss", {})
    cfg["_path"] = mapping.get("_path", name)
    return cfg


def _time_offset_ns(values: np.ndarray, offset: float) -> np.ndarray:
    return values + np.timedelta64(int(round(offset * 1e9)), "ns")


def read_reference(cfg: dict, reference: Any = None) -> tuple[xr.Dataset, str] | None:
    """The reference trajectory of the ``[reference]`` table (or the one given), on GPST.

    Parameters
    ----------
    cfg : dict
        A checked configuration.
    reference : str, Path, DataFrame or Dataset, optional
        In place of the table's file: a ``.pos`` file name, or a reference table.

    Returns
    -------
    (xarray.Dataset, str) or None
        ``lat``, ``lon`` [rad], ``height`` [m, ellipsoidal], ``q`` over ``time`` (GPST, the
        declared time offset applied) and the reference's name; None without a reference.
    """
    from navsofe.io.pos import read_pos
    from navsofe.io.tables import table_source

    t = config_table(cfg, "reference")
    if reference is None and not len(t):
        return None
    pos = None
    if reference is not None:
        if isinstance(reference, str | Path) and Path(reference).suffix.lower() == ".pos":
            pos = Path(reference)
    elif t.one_of("pos", "table") == "pos":
        pos = t.file("pos", search_parents=True)
    if pos is None:
        spec = fix_table_spec(t, REFERENCE_COLUMNS)
        ds = read_reference_table(table_source(t, reference), spec)
        return ds, str(ds.attrs["file"])
    spec = fix_table_spec(t, REFERENCE_COLUMNS)  # the height and time keys
    if not pos.is_file():
        raise UserError(f"{pos.name}: no such file ({pos})")
    ds = read_pos(pos, height_reference=spec.height_reference, geoid_undulation=spec.geoid_undulation)
    if "lat" not in ds:
        raise UserError(f"{pos.name}: a reference .pos must have latitude/longitude/height columns")
    scale = ds.attrs.get("time_system", "GPS")
    times = ds["time"].values
    if scale == "UTC":
        leap = spec.time.leap_seconds
        if leap is None:
            try:
                leap = gps_minus_utc(times)
            except ValueError as exc:
                raise t.error("leap_seconds", f"{pos.name} is on UTC: {exc}; state leap_seconds") from None
        times = times + (np.asarray(leap, dtype=np.int64) * 1_000_000_000).astype("timedelta64[ns]")
    elif scale != "GPS":
        raise UserError(f"{pos.name}: time scale {scale} is not supported for a reference (GPST or UTC)")
    ds = ds.assign_coords(time=_time_offset_ns(times, spec.time.offset))
    return ds, pos.name


def _lever(t: Table) -> np.ndarray:
    lever = np.asarray(t.quantities("lever_arm", "m", [0.0, 0.0, 0.0]), dtype=float)
    if lever.shape != (3,):
        raise t.error("lever_arm", "expected 3 numbers (forward, right, down) [m]")
    return lever


def evaluate_run(cfg: dict, res: ProcessResult, reference: Any = None) -> ProcessRun:
    """The solution's errors against the reference (module docstring).

    Parameters
    ----------
    cfg : dict
        The checked configuration.
    res : ProcessResult
        The processed run.
    reference : str, Path, DataFrame or Dataset, optional
        In place of the ``[reference]`` table's file.

    Returns
    -------
    ProcessRun
        The solution with the reference (``ref_*``) and evaluation (``eval_*``) added, and the
        per-solution evaluations.
    """
    ds = res.solution
    t = config_table(cfg, "reference")
    got = read_reference(cfg, reference)
    if got is None:
        if not res.reference:
            return ProcessRun(res, ds)
        ref = res.reference
        lever = np.asarray(ds.attrs["lever_arm_b"], dtype=float)
        used, name, max_q = ref["q"] == 1, "fixes", 1
        rt, lat, lon, alt, q = ref["t"], ref["lat"], ref["lon"], ref["alt"], ref["q"]
    else:
        rds, name = got
        lever = _lever(t)
        max_q = t.integer("max_quality", 1, minimum=1)
        # in integer ns from the time origin: no rounding of 1e9-s GPS times
        rt = ((rds["time"].values - GPS_EPOCH).astype(np.int64) - int(round(res.t_ref * 1e9))) * 1e-9
        # an epoch within 1 us of the solution's ends is at the end (float GPS seconds of a file
        # carry ~0.1 us of rounding; clamping moves the point by < 1e-6 s x the speed)
        ts = ds["t"].values
        for end, beyond in ((ts[0], rt < ts[0]), (ts[-1], rt > ts[-1])):
            rt = np.where(beyond & (np.abs(rt - end) < 1e-6), end, rt)
        lat, lon, alt, q = rds["lat"].values, rds["lon"].values, rds["height"].values, rds["q"].values
        used = q <= max_q
    ds = ds.assign(ref_t=("ref", rt, {"units": "s", "long_name": "reference epoch (as t)"}),
                   ref_lat=("ref", lat, {"units": "rad"}), ref_lon=("ref", lon, {"units": "rad"}),
                   ref_alt=("ref", alt, {"units": "m"}), ref_q=("ref", q, {"units": "1"}))
    if got is not None:
        ds.attrs.update(ref_source=name, ref_lever_arm_b=lever, ref_max_quality=max_q)
    evs = {}
    for suf in ["", "_smoothed"] if "lat_smoothed" in ds else [""]:
        ev = evaluate(ds, rt, lat, lon, alt, lever, res.outages, suf, used)
        key = "smoothed" if suf else "forward"
        span = (rt >= ds["t"].values[0] - 1e-9) & (rt <= ds["t"].values[-1] + 1e-9)
        ev.summary.update(n_reference=int(len(rt)), n_outside_solution=int((~span).sum()),
                          n_quality_excluded=int((span & ~used).sum()))
        evs[key] = ev
        for k, v in ev.summary.items():
            if np.isscalar(v):
                ds.attrs[f"eval_{key}_{k}"] = v
    return ProcessRun(res, ds, evs, name)


def evaluation_line(name: str, s: dict, reference: str | None) -> str:
    """The printed line of one evaluation: RMS errors and how many epochs were compared.

    Parameters
    ----------
    name : str
        "forward" or "smoothed".
    s : dict
        The summary (:attr:`EvaluationResult.summary` with the counts of :func:`evaluate_run`).
    reference : str or None
        "fixes" (the GNSS fixes' RTK-fixed epochs) or the reference's name.

    Returns
    -------
    str
        One line.
    """
    if reference == "fixes":
        what = "RTK-fixed epochs"
    else:
        what = (f"epochs of {reference} (of its {s['n_reference']}: {s['n_outside_solution']} outside "
                f"the solution, {s['n_quality_excluded']} above max_quality)")
    line = (f"{name:9s}: horizontal RMS {s['horizontal_rms_m']:.3f} m, vertical RMS {s['vertical_rms_m']:.3f} m "
            f"over {s['n_epochs']} {what}")
    if s.get("n_outages"):
        line += (f"; {s['n_outages']} outages: horizontal RMS {s['outage_horizontal_rms_m']:.3f} m, "
                 f"at their ends RMS {s['outage_end_horizontal_rms_m']:.3f} m, max {s['outage_end_horizontal_max_m']:.3f} m")
    return line


def process(config: dict | str | Path, *, imu: Any = None, gnss: Any = None, reference: Any = None,
            outages: bool | None = None, progress=None, odometry: Any = None, observations: Any = None) -> ProcessRun:
    """Process recorded data given as DataFrames, Datasets or files (module docstring).

    Parameters
    ----------
    config : dict, str or Path
        The processing configuration: a TOML file, a shipped name, or a mapping of its tables.
    imu : DataFrame, Dataset, str or Path, optional
        The IMU table (``[imu]`` declares its units, axes, time scale, columns); default the
        configuration's ``[imu] table`` or ``file``.
    gnss : DataFrame, Dataset, str or Path, optional
        The GNSS-fix table (``[gnss]`` declares it); default the configuration's files.
    reference : DataFrame, Dataset, str or Path, optional
        A reference table or ``.pos`` file (``[reference]`` declares it) for the evaluation.
    odometry : DataFrame, Dataset, str or Path, optional
        The odometry table (``[odometry]`` declares it, :mod:`navsofe.io.odometry`); default
        the configuration's ``[odometry] table``.
    observations : DataFrame, Dataset, str or Path, optional
        Pseudorange/Doppler observations with given satellite states for mode "tight"
        (``[observations]`` declares them, :mod:`navsofe.io.observation_table`); default the
        configuration's ``[observations] table``.
    outages : bool, optional
        Overrides ``[outages] enabled``.
    progress : callable, optional
        Called with a message at each step.

    Returns
    -------
    ProcessRun
        The solution (forward and smoothed), its evaluation and the pipeline's result.

    Raises
    ------
    navsofe.errors.UserError
        A bad key, file, column, unit or time (one line).
    """
    from dataclasses import replace

    from navsofe.ins.pipeline import process as run_pipeline

    cfg = config_from_mapping(config) if isinstance(config, dict) and "_path" not in config else \
        config if isinstance(config, dict) else load_config(config)
    settings = process_settings(cfg)
    if outages is not None:
        settings = replace(settings, outages=replace(settings.outages, enabled=outages))
    data = read_inputs(cfg, settings, imu=imu, gnss=gnss, odometry=odometry, observations=observations)
    check_smoothable(cfg, settings)
    return evaluate_run(cfg, run_pipeline(data, settings, progress=progress), reference)
