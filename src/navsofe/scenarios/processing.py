"""``navsofe process`` configurations (TOML): from a file to the data and settings of the pipeline.

The format is documented in ``docs/real-data.md`` ("Processing configuration"). Quantities are
written with units (``"0.05 deg/s"``) and converted to SI by :func:`navsofe.units.to_si`; bare
numbers are SI. Relative file paths are tried against the configuration file's folder and each
of its parents, then the working directory; the first that exists is used (so the shipped
configurations under ``src/navsofe/scenarios/library/process/`` find ``../shared/data`` beside
the repository).

* :func:`load_config` -- read a file (or a shipped name) and check its tables and keys;
* :func:`process_settings` -- the :class:`~navsofe.ins.settings.ProcessSettings` it gives;
* :func:`read_inputs` -- the files it names, read into a :class:`~navsofe.ins.pipeline.ProcessInput`;
* :func:`run_process` -- the three, then :func:`navsofe.ins.pipeline.process`.

Every error names the file, the table and the key (:mod:`navsofe.config`, ``FILE: [table] key:``).
"""

from __future__ import annotations

from dataclasses import replace
from importlib import resources
from pathlib import Path

import numpy as np

from navsofe.config import TABLE_KEY, ConfigSource, Table, read_toml, resolve_file
from navsofe.errors import UserError
from navsofe.ins.imu_model import ImuErrorModel, TriadModel
from navsofe.ins.navstate import sensor_to_body
from navsofe.ins.pipeline import ProcessInput, ProcessResult, process
from navsofe.ins.settings import (
    AlignmentSettings,
    ConstraintSettings,
    FilterSettings,
    GnssSettings,
    OdometrySettings,
    OutageSettings,
    ProcessSettings,
)
from navsofe.io.observation_table import OBS_KEYS
from navsofe.io.schemas import FIX_KEYS, IMU_KEYS
from navsofe.io.tables import TABLE_KEYS

__all__ = ["TOP_KEYS", "KEYS", "resolve_config", "load_config", "config_table", "imu_model", "process_settings",
           "read_inputs", "run_process", "check_smoothable"]

TOP_KEYS = {"process", "imu", "gnss", "alignment", "constraints", "filter", "outages", "output", "reference",
            "odometry", "observations"}
#: [odometry]: the table (navsofe.io.odometry) and the aiding / dead-reckoning settings
ODOMETRY_CONFIG_KEYS = {"table", "columns", "time_scale", "time_units", "leap_seconds", "boot_offset", "time_offset",
                        "speed_units", "yaw_rate_units", "yaw_rate_axis", "sigma", "scale_factor", "scale_sigma",
                        "lever_arm", "max_gap", "gate", "allow_missing", "speed_noise", "yaw_rate_noise",
                        "yaw_rate_bias_sigma", "yaw_rate_bias_rw", "height_rw"}
KEYS = {
    "process": {"name", "description", "mode", "duration", "allow_unaided"},
    "imu": {"file", "tag", "time_offset", "mounting", "gyro_noise", "accel_noise", "gyro_bias_sigma",
            "accel_bias_sigma", "gyro_bias_model", "accel_bias_model", "gyro_bias_rw", "accel_bias_rw",
            "gyro_bias_markov_sigma", "accel_bias_markov_sigma", "gyro_bias_tau", "accel_bias_tau",
            "gyro_scale_sigma", "accel_scale_sigma", "noise_from_allan", "name", "source"},
    "gnss": {"pos", "ubx", "height", "geoid_undulation", "lever_arm", "use_velocity", "gate", "sigma_scale",
             "max_quality", "constellations", "elevation_mask", "code_sigma", "doppler_sigma", "clock_psd",
             "cn0_mask", "vel_latency", "code", "gating", "huber_k", "p_fa"},
    "alignment": {"static_speed", "align_speed", "heading_sigma_extra", "tilt_sigma", "gyrocompass",
                  "static_margin", "method", "motion_window", "motion_heading"},
    "constraints": {"nhc", "nhc_sigma", "nhc_lever_x", "nhc_min_speed", "nhc_gate", "zupt", "zupt_window",
                    "zupt_gyro_std", "zupt_accel_std", "zupt_sigma", "zaru_sigma", "zupt_gate"},
    "filter": {"imu_dt", "cov_dt", "smoother", "scale_factors"},
    "outages": {"enabled", "start", "duration", "period", "stop_before_end", "remove_position"},
    "output": {"pos", "kml"},
    # a separate reference trajectory for the evaluation (navsofe.scenarios.user_data)
    "reference": {"pos", "lever_arm", "max_quality"} | TABLE_KEYS | FIX_KEYS,
    "odometry": ODOMETRY_CONFIG_KEYS,
    # pseudorange/Doppler observations with given satellite states (navsofe.io.observation_table)
    "observations": TABLE_KEYS | OBS_KEYS,
}
# generic tables (navsofe.io.tables, navsofe.io.schemas): [imu] table = ..., [gnss] table = ...
KEYS["imu"] |= TABLE_KEYS | IMU_KEYS
KEYS["gnss"] |= TABLE_KEYS | FIX_KEYS
#: Keys that configurations no longer take, with the reason their message gives.
REMOVED = {
    ("gnss", "use_position"): "no longer taken: the tightly coupled filter uses the pseudoranges and "
                              "Doppler themselves (a single-point position of the same pseudoranges would count "
                              "them twice); for position fixes give pos = '<file>.pos' with mode = 'loose'",
}


def _library() -> Path:
    return Path(str(resources.files("navsofe.scenarios") / "library" / "process"))


def resolve_config(name_or_path: str | Path) -> Path:
    """The file of a processing configuration.

    Parameters
    ----------
    name_or_path : str or Path
        A TOML path, or the name of a shipped configuration (``library/process/<name>.toml``).

    Returns
    -------
    Path
        The existing file.

    Raises
    ------
    navsofe.errors.UserError
        If neither exists (the message lists the shipped names).
    """
    return resolve_file(name_or_path, _library(), "processing configuration", UserError)


def _source(cfg: dict) -> ConfigSource:
    return ConfigSource(cfg.get("_path", "<configuration>"), style=TABLE_KEY, error=UserError)


def config_table(cfg: dict, name: str) -> Table:
    """Typed access to one table of a configuration (empty when absent)."""
    return _source(cfg).subtable(cfg, name)


def load_config(path: str | Path) -> dict:
    """Read and check the tables and keys of a processing configuration (docs/real-data.md).

    Parameters
    ----------
    path : str or Path
        A TOML path or the name of a shipped configuration.

    Returns
    -------
    dict
        The parsed tables; the file's path is kept under ``"_path"`` (relative paths and
        messages start from it).

    Raises
    ------
    navsofe.errors.UserError
        An unknown or removed table or key, invalid TOML (one line naming file and key).
    """
    path = resolve_config(path)
    cfg = read_toml(path, UserError, TABLE_KEY)
    src = ConfigSource(path, style=TABLE_KEY, error=UserError)
    src.table(cfg, "", TOP_KEYS, noun="table")
    for (table, key), why in REMOVED.items():
        if isinstance(cfg.get(table), dict) and key in cfg[table]:
            raise src.error(why, table, key)
    for k, v in cfg.items():
        src.table(v, k, KEYS[k])
    odometry_only = isinstance(cfg.get("process"), dict) and cfg["process"].get("mode") == "odometry"
    for k in ("gnss",) if odometry_only else ("imu", "gnss"):
        if k not in cfg:
            raise src.error(f"missing table [{k}]")
    cfg["_path"] = str(path)
    return cfg


def _pair(t: Table, key: str, unit: str | None, default) -> tuple[float, float] | None:
    v = t.quantities(key, unit, default)
    if v is None:
        return None
    v = np.atleast_1d(v)
    if v.shape != (2,):
        raise t.error(key, f"expected two values, got {t.lookup(key, default)!r}")
    return float(v[0]), float(v[1])


def imu_model(cfg: dict) -> ImuErrorModel:
    """The IMU error model of the [imu] table."""
    g = config_table(cfg, "imu")
    tri = []
    for s, rate_u, unit in (("gyro", "rad/s/sqrt(Hz)", "rad/s"), ("accel", "m/s^2/sqrt(Hz)", "m/s^2")):
        kind = g.choice(f"{s}_bias_model", ("random_walk", "markov"), "random_walk")
        tri.append(TriadModel(
            noise_density=g.quantities(f"{s}_noise", rate_u, None),
            bias_sigma=g.quantities(f"{s}_bias_sigma", unit, 0.0),
            bias_model=kind,
            bias_rw=g.quantities(f"{s}_bias_rw", unit + "/sqrt(s)", 0.0),
            bias_markov_sigma=g.quantities(f"{s}_bias_markov_sigma", unit, 0.0),
            bias_tau=g.quantities(f"{s}_bias_tau", "s", float("inf")),
            scale_sigma=g.quantities(f"{s}_scale_sigma", "1", 0.0),
        ))
        if tri[-1].noise_density is None:
            raise g.error(f"{s}_noise", "missing (white-noise density, e.g. '0.01 deg/s/sqrt(Hz)')")
    return ImuErrorModel(tri[0], tri[1], g.string("name", "imu"), g.string("source", ""))


def _gnss_settings(g: Table) -> GnssSettings:
    d = GnssSettings()
    lever = np.asarray(g.quantities("lever_arm", "m", [0.0, 0.0, 0.0]), dtype=float)
    if lever.shape != (3,):
        raise g.error("lever_arm", "expected 3 numbers (forward, right, down) [m]")
    ss = np.atleast_1d(np.asarray(g.quantities("sigma_scale", "1", 1.0), dtype=float))
    if ss.shape not in ((1,), (2,)) or not np.all(ss > 0):
        raise g.error("sigma_scale", "expected one positive number or two [position, velocity]")
    ss = np.broadcast_to(ss, (2,))
    return GnssSettings(
        lever_arm=lever, sigma_scale=(float(ss[0]), float(ss[1])), max_quality=g.integer("max_quality", d.max_quality),
        gate=g.quantity("gate", "1", d.gate), use_velocity=g.boolean("use_velocity", d.use_velocity),
        vel_latency=g.quantity("vel_latency", "s", d.vel_latency), code=g.choice("code", ("iono-free", "L1"), d.code),
        cn0_mask=g.quantity("cn0_mask", "1", d.cn0_mask), code_sigma=_pair(g, "code_sigma", "m", list(d.code_sigma)),
        doppler_sigma=g.quantity("doppler_sigma", "m/s", d.doppler_sigma),
        elevation_mask=g.quantity("elevation_mask", "rad", d.elevation_mask),
        clock_psd=_pair(g, "clock_psd", None, None),
        gating=g.choice("gating", ("gate", "huber", "fde"), d.gating), huber_k=g.quantity("huber_k", "1", d.huber_k),
        p_fa=g.quantity("p_fa", "1", d.p_fa), systems=_constellations(g, d.systems),
    )


def _constellations(g: Table, default: str) -> str:
    """[gnss] constellations = "GREC" (RINEX letters G, R, E, C, in any order, no repeats)."""
    v = g.string("constellations", default).strip().upper()
    if not v or any(c not in "GREC" for c in v) or len(set(v)) != len(v):
        raise g.error("constellations", "expected system letters out of G, R, E, C, each once (e.g. \"GEC\")")
    return v


def process_settings(cfg: dict) -> ProcessSettings:
    """The pipeline settings of a configuration.

    Parameters
    ----------
    cfg : dict
        A configuration from :func:`load_config`.

    Returns
    -------
    ProcessSettings
        Every value checked and in SI units (rad, m, s).

    Raises
    ------
    navsofe.errors.UserError
        One line naming the file, the table and the key.
    """
    src = _source(cfg)
    proc, imu, gnss, al, con, filt, out = (src.subtable(cfg, k) for k in
                                           ("process", "imu", "gnss", "alignment", "constraints", "filter",
                                            "outages"))
    try:
        mounting = sensor_to_body(imu.get("mounting"))
    except (TypeError, ValueError):
        raise imu.error("mounting", "expected [roll, pitch, yaw] in deg, or a list of them") from None
    da, dc, df, do = AlignmentSettings(), ConstraintSettings(), FilterSettings(), OutageSettings()
    alignment = AlignmentSettings(
        static_speed=al.quantity("static_speed", "m/s", da.static_speed),
        static_margin=al.quantity("static_margin", "s", da.static_margin),
        align_speed=al.quantity("align_speed", "m/s", da.align_speed),
        heading_sigma_extra=al.quantity("heading_sigma_extra", "rad", da.heading_sigma_extra),
        tilt_sigma=al.quantity("tilt_sigma", "rad", da.tilt_sigma),
        gyrocompass=al.boolean("gyrocompass", da.gyrocompass),
        method=al.choice("method", ("auto", "static", "motion"), da.method),
        motion_window=al.quantity("motion_window", "s", da.motion_window),
        motion_heading=al.choice("motion_heading", ("track", "matching"), da.motion_heading))
    if alignment.motion_window <= 0:
        raise al.error("motion_window", f"must be positive, got {alignment.motion_window:g} s")
    constraints = ConstraintSettings(
        nhc=con.boolean("nhc", dc.nhc), nhc_sigma=_pair(con, "nhc_sigma", "m/s", list(dc.nhc_sigma)),
        nhc_lever_x=con.quantity("nhc_lever_x", "m", dc.nhc_lever_x),
        nhc_min_speed=con.quantity("nhc_min_speed", "m/s", dc.nhc_min_speed),
        nhc_gate=con.quantity("nhc_gate", "1", dc.nhc_gate), zupt=con.boolean("zupt", dc.zupt),
        zupt_window=con.quantity("zupt_window", "s", dc.zupt_window),
        zupt_gyro_std=con.quantity("zupt_gyro_std", "rad/s", dc.zupt_gyro_std),
        zupt_accel_std=con.quantity("zupt_accel_std", "m/s^2", dc.zupt_accel_std),
        zupt_sigma=con.quantity("zupt_sigma", "m/s", dc.zupt_sigma),
        zaru_sigma=con.quantity("zaru_sigma", "rad/s", dc.zaru_sigma),
        zupt_gate=con.quantity("zupt_gate", "1", dc.zupt_gate))
    filter_ = FilterSettings(
        imu_dt=filt.quantity("imu_dt", "s", df.imu_dt), cov_dt=filt.quantity("cov_dt", "s", df.cov_dt),
        smoother=filt.boolean("smoother", df.smoother), scale_factors=filt.boolean("scale_factors", df.scale_factors))
    outages = OutageSettings(
        enabled=out.boolean("enabled", do.enabled), start=out.quantity("start", "s", do.start),
        duration=out.quantity("duration", "s", do.duration), period=out.quantity("period", "s", do.period),
        stop_before_end=out.quantity("stop_before_end", "s", do.stop_before_end),
        remove_position=out.boolean("remove_position", do.remove_position))
    for key in ("duration", "period"):
        if getattr(outages, key) <= 0:
            raise out.error(key, f"the outage {key} must be positive, got {getattr(outages, key):g} s")
    return replace(_process_settings(cfg, proc, imu, gnss, mounting, alignment, constraints, filter_, outages),
                   odometry=odometry_settings(cfg))


def odometry_settings(cfg: dict) -> OdometrySettings:
    """The [odometry] table's aiding and dead-reckoning settings (disabled when it is absent)."""
    o, d = config_table(cfg, "odometry"), OdometrySettings()
    if "odometry" not in cfg:
        return d
    try:
        lever = np.asarray(o.quantities("lever_arm", "m", [0.0, 0.0, 0.0]), dtype=float).reshape(3)
    except ValueError:
        raise o.error("lever_arm", "expected [forward, right, down] in m") from None
    return OdometrySettings(
        enabled=True, sigma=o.quantity("sigma", "m/s", d.sigma), scale_factor=o.boolean("scale_factor", d.scale_factor),
        scale_sigma=o.quantity("scale_sigma", "1", d.scale_sigma), lever_arm=lever,
        max_gap=o.quantity("max_gap", "s", d.max_gap), gate=o.quantity("gate", "1", d.gate),
        allow_missing=o.boolean("allow_missing", d.allow_missing),
        speed_noise=o.quantity("speed_noise", "m/s/sqrt(Hz)", d.speed_noise),
        yaw_rate_noise=o.quantity("yaw_rate_noise", "rad/s/sqrt(Hz)", d.yaw_rate_noise),
        yaw_rate_bias_sigma=o.quantity("yaw_rate_bias_sigma", "rad/s", d.yaw_rate_bias_sigma),
        yaw_rate_bias_rw=o.quantity("yaw_rate_bias_rw", "rad/s/sqrt(s)", d.yaw_rate_bias_rw),
        height_rw=o.quantity("height_rw", "m/sqrt(s)", d.height_rw))


def _process_settings(cfg, proc, imu, gnss, mounting, alignment, constraints, filter_, outages) -> ProcessSettings:
    mode = proc.choice("mode", ("loose", "tight", "odometry"), "loose")
    no_imu = mode == "odometry" and "imu" not in cfg  # odometry + GNSS only: no IMU model needed
    return ProcessSettings(
        imu_model=ImuErrorModel(TriadModel(0.0, 0.0), TriadModel(0.0, 0.0), "none") if no_imu else imu_model(cfg), mode=mode,
        duration=proc.quantity("duration", "s", None), mounting=mounting,
        noise_from_allan=imu.boolean("noise_from_allan", False), gnss=_gnss_settings(gnss), alignment=alignment,
        constraints=constraints, filter=filter_, outages=outages, name=proc.string("name", ""),
        allow_unaided=proc.boolean("allow_unaided", False),
        source=cfg.get("_path", ""))


def read_inputs(cfg: dict, settings: ProcessSettings | None = None, *, imu=None, gnss=None,
                odometry=None, observations=None) -> ProcessInput:
    """Read the files a configuration names.

    Parameters
    ----------
    cfg : dict
        A configuration from :func:`load_config`.
    settings : ProcessSettings, optional
        Its settings (default :func:`process_settings` of ``cfg``).
    imu, gnss : DataFrame, Dataset, str or Path, optional
        Generic tables in place of the files (``navsofe.process``; their declarations are the
        [imu] and [gnss] tables', :mod:`navsofe.io.schemas`); a ``gnss`` file ending ``.pos``
        is read as RTKLIB ``.pos``.
    odometry : DataFrame, Dataset, str or Path, optional
        The odometry table in place of ``[odometry] table`` (:mod:`navsofe.io.odometry`).
    observations : DataFrame, Dataset, str or Path, optional
        Pseudorange/Doppler observations with given satellite states in place of
        ``[observations] table`` (modes "tight" and "odometry", :mod:`navsofe.io.observation_table`).

    Returns
    -------
    ProcessInput
        The IMU log (with its time tags), the GNSS fixes (``pos``) and, in the tight mode, the
        raw GNSS observations and ephemerides of the UBX log (``ubx``).

    Raises
    ------
    navsofe.errors.UserError
        A missing or unreadable file (one line).
    """
    from navsofe.io.imu_log import read_imu_log
    from navsofe.io.pos import read_pos

    if settings is None:
        settings = process_settings(cfg)
    from navsofe.io.schemas import fix_table_spec, imu_table_spec, read_fixes_table, read_imu_table
    from navsofe.io.tables import table_source

    imu_data, gnss_data = imu, gnss
    imu, gnss = config_table(cfg, "imu"), config_table(cfg, "gnss")
    if settings.mode == "odometry" and imu_data is None and "imu" not in cfg:
        imu_ds = None  # odometry + GNSS dead reckoning (navsofe.ins.dead_reckoning)
    elif imu_data is not None or imu.one_of("file", "table") == "table":
        imu_ds = read_imu_table(table_source(imu, imu_data), imu_table_spec(imu))
    else:
        imu_ds = read_imu_log(imu.file("file", search_parents=True),
                              imu.file("tag", required=False, search_parents=True),
                              time_offset=imu.quantity("time_offset", "s", 0.0))
    height_ref = gnss.choice("height", ("ellipsoidal", "msl"), "ellipsoidal")
    n_geoid = gnss.quantity("geoid_undulation", "m", None)
    if height_ref == "msl" and n_geoid is None:
        raise gnss.error("geoid_undulation", "needed with height = 'msl' (N = h - H, in m)")
    fixes = None
    if isinstance(gnss_data, str | Path) and Path(gnss_data).suffix.lower() == ".pos":  # navsofe.process(gnss=".pos")
        fixes = read_pos(table_source(gnss, gnss_data), height_reference=height_ref, geoid_undulation=n_geoid)
    elif gnss_data is not None or "table" in gnss:
        if "pos" in gnss and gnss_data is None:
            gnss.one_of("pos", "table")
        fixes = read_fixes_table(table_source(gnss, gnss_data), fix_table_spec(gnss))
    elif "pos" in gnss:
        fixes = read_pos(gnss.file("pos", search_parents=True), height_reference=height_ref, geoid_undulation=n_geoid)
    obs_data, observations, ephemeris = observations, None, None
    if settings.mode in ("tight", "odometry") and (obs_data is not None or "observations" in cfg):
        from navsofe.io.observation_table import observation_table_spec, read_observation_table

        ot = config_table(cfg, "observations")
        observations = read_observation_table(table_source(ot, obs_data), observation_table_spec(ot))
    elif settings.mode == "tight":
        from navsofe.io.ubx import read_ubx

        ubx = gnss.file("ubx", search_parents=True)
        log = read_ubx(ubx)
        if settings.gnss.systems != "G":
            ephemeris = {k: v for k, v in (log.navigation or {}).items() if k in settings.gnss.systems}
            if not ephemeris:
                raise UserError(f"{ubx}: no {settings.gnss.systems} ephemerides could be decoded from RXM-SFRBX")
            observations = log.rawx
        elif log.ephemeris is None or not len(log.ephemeris["sv"]):
            raise UserError(f"{ubx}: no GPS LNAV ephemerides could be decoded from RXM-SFRBX")
        else:
            observations, ephemeris = log.rawx, log.ephemeris
    if fixes is None and observations is None:
        raise gnss.error(None, "need 'pos' or 'table' (loosely coupled) or 'ubx' with mode = 'tight'")
    odo_ds = None
    if settings.odometry.enabled:
        from navsofe.io.odometry import odometry_table_spec, read_odometry_table

        odo = config_table(cfg, "odometry")
        odo_ds = read_odometry_table(table_source(odo, odometry), odometry_table_spec(odo))
    return ProcessInput(imu_ds, fixes, observations, ephemeris, odometry=odo_ds)


def run_process(cfg: dict | str | Path, *, outages: bool | None = None, progress=None) -> ProcessResult:
    """Process a configuration: read its files, then run :func:`navsofe.ins.process`.

    Parameters
    ----------
    cfg : dict, str or Path
        A checked mapping (:func:`load_config`), a file or a shipped name.
    outages : bool, optional
        Overrides ``[outages] enabled`` (simulated GNSS outages for the evaluation).
    progress : callable, optional
        Called with a message at each step.

    Returns
    -------
    ProcessResult
        The solution Dataset (forward and smoothed), its evaluation against the reference, the
        settings.
    """
    if not isinstance(cfg, dict):
        cfg = load_config(cfg)
    settings = process_settings(cfg)
    if outages is not None:
        settings = replace(settings, outages=replace(settings.outages, enabled=outages))
    data = read_inputs(cfg, settings)  # the files' errors first
    check_smoothable(cfg, settings)
    return process(data, settings, progress=progress)


def check_smoothable(cfg: dict, settings: ProcessSettings) -> None:
    """A UserError naming the key when an IMU bias has neither an initial sigma nor process noise
    and the RTS smoother is on: those states keep zero variance and the smoother's predicted
    covariance is singular (a NumPy LinAlgError otherwise).

    Parameters
    ----------
    cfg : dict
        The checked configuration (its [imu] table names the key).
    settings : ProcessSettings
        Its settings.
    """
    if not settings.filter.smoother or "imu" not in cfg or settings.mode == "odometry":
        return
    t = config_table(cfg, "imu")
    for name, tri in (("gyro", settings.imu_model.gyro), ("accel", settings.imu_model.accel)):
        noise = tri.bias_rw if tri.bias_model == "random_walk" else tri.bias_markov_sigma
        if np.any((np.broadcast_to(tri.bias_sigma, (3,)) == 0) & (np.broadcast_to(noise, (3,)) == 0)):
            grow = f"{name}_bias_rw" if tri.bias_model == "random_walk" else f"{name}_bias_markov_sigma"
            raise t.error(f"{name}_bias_sigma", f"the {name} bias has neither an initial sigma nor {grow} (both 0 on "
                                                f"an axis): its states would have zero variance and the RTS smoother "
                                                f"a singular covariance; give one, or [filter] smoother = false")
