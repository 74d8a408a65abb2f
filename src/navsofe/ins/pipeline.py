"""The recorded-data INS/GNSS pipeline: data objects and settings in, a solution out (no files).

:func:`process` runs these steps, each a function of its own:

1. the GNSS epochs set the time origin t_ref (the first fix, else the first raw epoch);
2. :func:`alignment_track`: position, velocity and their covariances at the GNSS epochs, from
   the fixes (loosely coupled) or from single-point solutions of the raw data (tightly coupled);
3. :func:`static_segment`: the IMU samples before the first GNSS speed above ``static_speed``
   (less ``static_margin``), and the Allan fit of their noise (:func:`static_allan`);
4. :func:`initial_state`: levelling and bias calibration on that segment
   (:func:`navsofe.ins.alignment.static_alignment`), the strapdown to the first epoch faster
   than ``align_speed``, the heading from the GNSS velocity there (or gyrocompassing), P0;
   a record that does not start static (``[alignment] method = "auto"`` with fewer than 50
   static samples, or ``"motion"``) is aligned in motion instead, :func:`motion_state`
   (velocity matching over the first ``motion_window`` s faster than ``align_speed``,
   :mod:`navsofe.ins.motion_alignment`);
5. :func:`outage_windows` and :func:`aiding_sources`: the simulated GNSS outages, and the GNSS
   fixes or raw pseudorange/Doppler updates, ZUPT and NHC;
6. the closed-loop filter over the GNSS epochs (:class:`navsofe.ins.integration.IntegrationEngine`),
   the RTS smoother and the solution Dataset (:func:`navsofe.ins.solution.solution_dataset`).

The data are what the readers of :mod:`navsofe.io` return (or tables of the same layout): the
pipeline reads no file and resolves no path; :mod:`navsofe.scenarios.processing` does that for a
configuration file.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import xarray as xr

from navsofe import earth
from navsofe.analysis.evaluation import outage_mask, outage_schedule
from navsofe.earth import llh_offset
from navsofe.errors import UserError
from navsofe.gpstime import datetime64_to_gps_seconds
from navsofe.ins.aiding import GnssFixes, Nhc, Zupt
from navsofe.ins.alignment import (
    StaticAlignment,
    body_heading,
    heading_from_velocity,
    levelling_covariance,
    rotate_heading,
    static_alignment,
)
from navsofe.ins.dead_reckoning import DeadReckoning, DrState, dr_solution_dataset
from navsofe.ins.errorstate import StateLayout, initial_covariance
from navsofe.ins.fixes import select_quality, velocity_from_positions
from navsofe.ins.imu_data import ImuData
from navsofe.ins.imu_model import ImuErrorModel, allan_static, model_from_allan
from navsofe.ins.integration import EngineSettings, IntegrationEngine
from navsofe.ins.motion_alignment import MotionAlignment, velocity_matching
from navsofe.ins.navstate import NavState, propagate
from navsofe.ins.odometry import Odometer
from navsofe.ins.settings import ProcessSettings
from navsofe.ins.solution import solution_dataset
from navsofe.ins.tight import TightInput
from navsofe.trajectory.strapdown import quat_from_dcm

__all__ = ["ProcessInput", "ProcessResult", "AlignmentTrack", "process", "alignment_track", "static_segment",
           "static_allan", "initial_state", "motion_state", "outage_windows", "aiding_sources", "pos_covariances", "check_aided",
           "check_odometry", "odometer_variables", "process_odometry"]


@dataclass
class ProcessInput:
    """The recorded data, in the layouts of the :mod:`navsofe.io` readers.

    ``imu``: ``t_gps`` [GPS s], ``gyro`` [rad/s] and ``accel`` [m/s^2] (n, 3) in the sensor axes
    (:func:`navsofe.io.imu_log.read_imu_log`). ``fixes``: GNSS position and velocity solutions
    over ``time`` (GPST) with ``lat``, ``lon`` [rad], ``height`` [m, ellipsoidal], ``ve``, ``vn``,
    ``vu`` [m/s], their sigmas ``sd*`` [m, m/s] and the quality ``q``
    (:func:`navsofe.io.pos.read_pos`): the loosely coupled measurements and, in either mode, the
    reference. ``observations``: raw measurements over (``time``, ``sv``), ``C1C`` [m], ``D1C``
    [Hz], ``S1C`` [dB-Hz], optionally ``C2L`` (:func:`navsofe.io.ubx.read_ubx` ``.rawx``), with
    ``ephemeris``, the broadcast ephemerides (the record table of
    :func:`navsofe.io.rinex.read_rinex_nav`): the tightly coupled measurements.
    """

    imu: xr.Dataset | None
    fixes: xr.Dataset | None = None
    observations: xr.Dataset | None = None
    ephemeris: xr.Dataset | None = None
    #: odometry samples (:func:`navsofe.io.odometry.read_odometry_table`): ``t_gps`` [GPS s],
    #: ``speed`` [m/s], ``yaw_rate`` [rad/s about body down]
    odometry: xr.Dataset | None = None


@dataclass
class ProcessResult:
    """The solution Dataset and what produced it (the engine kept for diagnostics); ``reference``
    holds the fixes as the evaluation's reference (``t`` [s, as the solution's ``t``], ``lat``,
    ``lon``, ``alt``, ``q``), empty without fixes."""

    solution: xr.Dataset
    engine: IntegrationEngine
    outages: list[tuple[float, float]]
    t_ref: float
    reference: dict
    settings: ProcessSettings


@dataclass
class AlignmentTrack:
    """GNSS position and velocity at the alignment epochs: ``t`` [s since t_ref], ``lat``, ``lon``
    [rad], ``alt`` [m], ``vel`` (k, 3) ENU [m/s], ``cov_pos``, ``cov_vel`` (k, 3, 3) ENU."""

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    vel: np.ndarray
    cov_pos: np.ndarray
    cov_vel: np.ndarray
    #: False when the velocities were differenced from the positions (no velocity columns):
    #: they then serve the alignment only, not the filter
    vel_measured: bool = True

    @property
    def speed(self) -> np.ndarray:
        """Horizontal speed [m/s]."""
        return np.hypot(self.vel[:, 0], self.vel[:, 1])


def _where(settings: ProcessSettings) -> str:
    return settings.source or "process"


def pos_covariances(p: xr.Dataset, prefix: str) -> np.ndarray:
    """ENU covariance from RTKLIB's signed square roots (sdn, sde, sdu, sdne, sdeu, sdun)."""
    k = {"e": f"sd{prefix}e", "n": f"sd{prefix}n", "u": f"sd{prefix}u"}
    ne, eu, un = f"sd{prefix}ne", f"sd{prefix}eu", f"sd{prefix}un"
    n = p.sizes["time"]
    C = np.zeros((n, 3, 3))
    C[:, 0, 0] = p[k["e"]].values ** 2
    C[:, 1, 1] = p[k["n"]].values ** 2
    C[:, 2, 2] = p[k["u"]].values ** 2

    def sq(name: str) -> np.ndarray:
        return np.sign(p[name].values) * p[name].values ** 2 if name in p else np.zeros(n)

    C[:, 0, 1] = C[:, 1, 0] = sq(ne)
    C[:, 0, 2] = C[:, 2, 0] = sq(eu)
    C[:, 1, 2] = C[:, 2, 1] = sq(un)
    return C


def _raw_input(data: ProcessInput, settings: ProcessSettings) -> TightInput | None:
    """The raw epochs prepared for the tightly coupled filter (mode "tight"), else None."""
    if settings.mode != "tight":
        return None
    if data.observations is not None and data.observations.attrs.get("navsofe_kind") == "observation_table":
        return TightInput.from_table(data.observations, settings.gnss)
    if data.observations is None or data.ephemeris is None:
        raise UserError(f"{_where(settings)}: mode 'tight' needs raw observations and broadcast ephemerides")
    return TightInput.from_observations(data.observations, data.ephemeris, settings.gnss)


def alignment_track(data: ProcessInput, settings: ProcessSettings, t_ref: float,
                    tight: TightInput | None) -> AlignmentTrack:
    """The GNSS fixes (loosely coupled) or the raw data's single-point solutions (tightly coupled)."""
    pos = data.fixes
    if pos is not None and settings.mode == "loose":
        t = datetime64_to_gps_seconds(pos["time"].values) - t_ref
        ss = np.broadcast_to(np.asarray(settings.gnss.sigma_scale, dtype=float), (2,))
        cov_pos = pos_covariances(pos, "") * ss[0] ** 2
        if all(k in pos for k in ("ve", "vn", "vu", "sdve", "sdvn", "sdvu")):
            vel = np.stack([pos["ve"].values, pos["vn"].values, pos["vu"].values], axis=1)
            return AlignmentTrack(t, pos["lat"].values, pos["lon"].values, pos["height"].values, vel,
                                  cov_pos, pos_covariances(pos, "v") * ss[1] ** 2)
        vel, cov_vel = velocity_from_positions(t, pos["lat"].values, pos["lon"].values, pos["height"].values, cov_pos)
        return AlignmentTrack(t, pos["lat"].values, pos["lon"].values, pos["height"].values, vel, cov_pos, cov_vel,
                              vel_measured=False)
    return AlignmentTrack(*tight.spp_track(t_ref))


def static_segment(imu: ImuData, track: AlignmentTrack, settings: ProcessSettings) -> tuple[np.ndarray, float]:
    """(mask of the static IMU samples, time of the first motion [s]); see the module docstring."""
    stat, t_move = _static_mask(imu, track, settings)
    if stat.sum() < 50:
        raise UserError(f"{_where(settings)}: fewer than 50 static IMU samples before the first motion at "
                        f"{t_move:.1f} s; cannot level (an [alignment] method = 'motion' aligns while moving)")
    return stat, t_move


def _static_mask(imu: ImuData, track: AlignmentTrack, settings: ProcessSettings) -> tuple[np.ndarray, float]:
    al = settings.alignment
    moving = np.flatnonzero(track.speed > al.static_speed)
    if not len(moving):
        raise UserError(f"{_where(settings)}: the GNSS speed never exceeds static_speed; cannot align")
    t_move = track.t[moving[0]]
    return (imu.t >= max(imu.t[0], track.t[0])) & (imu.t < t_move - al.static_margin), float(t_move)


def _alignment_method(imu: ImuData, track: AlignmentTrack, settings: ProcessSettings):
    """("static", mask, t_move) or ("motion", None, t of the first GNSS speed above static_speed)."""
    method = settings.alignment.method
    if method == "motion":
        moving = np.flatnonzero(track.speed > settings.alignment.static_speed)
        return "motion", None, float(track.t[moving[0]]) if len(moving) else float(track.t[0])
    if method == "static":
        return ("static", *static_segment(imu, track, settings))
    stat, t_move = _static_mask(imu, track, settings)
    if stat.sum() < 50:
        return "motion", None, t_move
    return "static", stat, t_move


def _allan_dict(imu: ImuData, stat: np.ndarray) -> tuple[dict, tuple]:
    gfit, afit, per_axis = allan_static(imu.gyro[stat], imu.accel[stat], imu.rate)
    allan = {"gyro_white": gfit.white, "accel_white": afit.white,
             "gyro_white_axes": [f.white for f in per_axis["gyro"]],
             "accel_white_axes": [f.white for f in per_axis["accel"]]}
    return allan, (gfit, afit)


def _prepare(data: ProcessInput, settings: ProcessSettings):
    tight = _raw_input(data, settings)
    if data.fixes is None and tight is None:
        raise UserError(f"{_where(settings)}: no GNSS data: fixes (loosely coupled) or raw observations "
                        "with mode 'tight'")
    t_gnss_abs = datetime64_to_gps_seconds(data.fixes["time"].values) if data.fixes is not None else tight.t_abs
    t_ref = float(t_gnss_abs[0])
    imu = ImuData.from_dataset(data.imu, settings.mounting, t_ref)
    track = alignment_track(data, settings, t_ref, tight)
    _, stat, t_move = _alignment_method(imu, track, settings)
    return tight, t_gnss_abs, t_ref, imu, track, stat, t_move


def static_allan(data: ProcessInput, settings: ProcessSettings) -> dict:
    """The Allan white noise of the static segment: ``gyro_white`` [rad/s/sqrt(Hz)],
    ``accel_white`` [m/s^2/sqrt(Hz)] and their per-axis values ``*_white_axes``."""
    _, _, _, imu, _, stat, _ = _prepare(data, settings)
    if stat is None:
        raise UserError(f"{_where(settings)}: the record does not start static (in-motion alignment): no static "
                        "segment for an Allan fit")
    return _allan_dict(imu, stat)[0]


def noise_model(settings: ProcessSettings, allan: dict, fits: tuple) -> ImuErrorModel:
    """The IMU model of the settings, its white noise replaced by the Allan fit
    (``noise_from_allan``) or scaled from its per-axis values (``noise_scale``)."""
    model = settings.imu_model
    if settings.noise_from_allan:
        model = model_from_allan(fits[0], fits[1], model)
    if settings.noise_scale is not None:  # N = s * (the static segment's per-axis Allan white noise)
        s_g, s_a = settings.noise_scale
        model = ImuErrorModel(replace(model.gyro, noise_density=s_g * np.array(allan["gyro_white_axes"])),
                              replace(model.accel, noise_density=s_a * np.array(allan["accel_white_axes"])),
                              model.name, model.source)
    return model


@dataclass
class InitialState:
    """The aligned state at ``t_align`` [s] with its covariance, and the static alignment."""

    nav: NavState
    P0: np.ndarray
    t_align: float
    static: StaticAlignment | None
    layout: StateLayout
    imu_dt: float
    #: the in-motion alignment (None when aligned on a static segment)
    motion: MotionAlignment | None = None


def _layout(model: ImuErrorModel, settings: ProcessSettings, tight: TightInput | None) -> StateLayout:
    scale, odo = settings.filter.scale_factors, settings.odometry
    return StateLayout(scale_factors=model.scale_factors if scale is None else scale, clock=tight is not None,
                       odometer=odo.enabled and odo.scale_factor,
                       isb_systems=tight.isb_systems if tight is not None else "")


def initial_state(imu: ImuData, track: AlignmentTrack, stat: np.ndarray, t_move: float, model: ImuErrorModel,
                  settings: ProcessSettings, tight: TightInput | None) -> InitialState:
    """Levelling and calibration on the static segment, strapdown to the first GNSS epoch faster
    than ``align_speed``, the heading from the GNSS velocity there (or gyrocompassing), P0."""
    al, lever = settings.alignment, np.asarray(settings.gnss.lever_arm, dtype=float)
    speed = track.speed
    lat0, alt0 = float(track.lat[0]), float(track.alt[0])
    sa = static_alignment(imu.gyro[stat], imu.accel[stat], lat0, alt0, imu.rate,
                          float(np.max(model.accel.noise_density)), float(np.max(model.gyro.noise_density)), 0.0,
                          gyrocompassing=al.gyrocompass)
    t_s = float(imu.t[stat][-1])
    i_s = int(np.argmin(np.abs(track.t - t_s)))
    nav = NavState.from_euler(t_s, float(track.lat[i_s]), float(track.lon[i_s]), float(track.alt[i_s]), np.zeros(3),
                              sa.roll, sa.pitch, sa.heading or 0.0, bg=sa.gyro_bias.copy(), ba=sa.accel_bias.copy())
    cand = np.flatnonzero((speed >= al.align_speed) & (track.t > t_move - 1e-9))
    if not len(cand):
        raise UserError(f"{_where(settings)}: the GNSS speed never reaches align_speed = {al.align_speed} m/s")
    i_al = int(cand[0])
    t_al = float(track.t[i_al])
    imu_dt = settings.filter.imu_dt if settings.filter.imu_dt is not None else 1.0 / imu.rate
    m = max(1, int(np.ceil((t_al - t_s) / imu_dt)))
    nav, _ = propagate(nav, *imu.increments(np.linspace(t_s, t_al, m + 1)), (t_al - t_s) / m)
    c = nav.c_bn
    if sa.heading is None:
        c = rotate_heading(c, heading_from_velocity(track.vel[i_al]) - body_heading(c))
        sig_h = float(np.hypot(np.sqrt(track.cov_vel[i_al, 0, 0] + track.cov_vel[i_al, 1, 1]) / speed[i_al],
                               al.heading_sigma_extra))
    else:
        sig_h = float(sa.sigma_heading)
    nav.quat = quat_from_dcm(nav.c_tn.T @ c)
    nav.lat, nav.lon, nav.alt = llh_offset(float(track.lat[i_al]), float(track.lon[i_al]), float(track.alt[i_al]),
                                           -(c @ lever))
    nav.vel_t = nav.c_tn.T @ track.vel[i_al]
    layout = _layout(model, settings, tight)
    tilt = al.tilt_sigma
    P0 = initial_covariance(layout, model, np.sqrt(np.diagonal(track.cov_pos[i_al])),
                            np.sqrt(np.diagonal(track.cov_vel[i_al])), np.array([tilt, tilt, sig_h]),
                            sigma_clock=tight.clock_sigmas if tight is not None else (1e3, 1e2),
                            sigma_odometer=settings.odometry.scale_sigma)
    P0 = levelling_covariance(P0, c, float(earth.normal_gravity(nav.lat, nav.alt)))
    if tight is not None:
        nav.clk = tight.clock0(t_al)
    return InitialState(nav, P0, t_al, sa, layout, imu_dt)


def motion_state(imu: ImuData, track: AlignmentTrack, t_move: float, model: ImuErrorModel,
                 settings: ProcessSettings, tight: TightInput | None) -> InitialState:
    """In-motion alignment (:func:`navsofe.ins.motion_alignment.velocity_matching`) over the GNSS
    epochs of the first ``motion_window`` s from the first epoch faster than ``align_speed``;
    the filter starts at that first epoch with zero sensor-error estimates and P0 from the
    matching's sigmas and the IMU model (the biases are not calibrated at rest)."""
    al, lever = settings.alignment, np.asarray(settings.gnss.lever_arm, dtype=float)
    speed = track.speed
    ok = (speed >= al.align_speed) & (track.t >= max(t_move, imu.t[0]) - 1e-9) & np.all(np.isfinite(track.vel), axis=1)
    cand = np.flatnonzero(ok)
    if not len(cand):
        raise UserError(f"{_where(settings)}: the GNSS speed never reaches align_speed = {al.align_speed} m/s "
                        "inside the IMU span; cannot align in motion")
    i0 = int(cand[0])
    t0 = float(track.t[i0])
    win = np.flatnonzero((track.t >= t0 - 1e-9) & (track.t <= min(t0 + al.motion_window, imu.t[-1]) + 1e-9)
                         & np.all(np.isfinite(track.vel), axis=1))
    if len(win) < 3:
        raise UserError(f"{_where(settings)}: fewer than 3 GNSS velocities in the {al.motion_window:g}-s in-motion "
                        f"alignment window from {t0:.1f} s; raise [alignment] motion_window")
    imu_dt = settings.filter.imu_dt if settings.filter.imu_dt is not None else 1.0 / imu.rate
    sig_v = np.sqrt(np.maximum(np.diagonal(track.cov_vel[win], axis1=1, axis2=2), 0.0)).max(axis=1)
    ma = velocity_matching(imu, track.t[win], track.vel[win], sig_v, float(track.lat[i0]), float(track.alt[i0]),
                           lever, dt=imu_dt, heading=al.motion_heading, tilt_sigma=al.tilt_sigma,
                           heading_sigma_extra=al.heading_sigma_extra)
    c = ma.c_bn
    lat, lon, alt = llh_offset(float(track.lat[i0]), float(track.lon[i0]), float(track.alt[i0]), -(c @ lever))
    nav = NavState(t0, lat, lon, alt, 0.0, np.asarray(track.vel[i0], dtype=float).copy(), quat_from_dcm(c))
    layout = _layout(model, settings, tight)
    P0 = initial_covariance(layout, model, np.sqrt(np.diagonal(track.cov_pos[i0])),
                            np.sqrt(np.diagonal(track.cov_vel[i0])),
                            np.array([ma.sigma_tilt, ma.sigma_tilt, ma.sigma_heading]),
                            sigma_clock=tight.clock_sigmas if tight is not None else (1e3, 1e2),
                            sigma_odometer=settings.odometry.scale_sigma)
    P0 = levelling_covariance(P0, c, float(earth.normal_gravity(nav.lat, nav.alt)))
    if tight is not None:
        nav.clk = tight.clock0(t0)
    return InitialState(nav, P0, t0, None, layout, imu_dt, ma)


def outage_windows(t_gnss: np.ndarray, settings: ProcessSettings) -> list[tuple[float, float]]:
    """The simulated GNSS outages [s, engine time] over the GNSS epochs ``t_gnss`` (none unless enabled)."""
    o = settings.outages
    if not o.enabled:
        return []
    t_last = float(t_gnss[-1])
    if settings.duration is not None:
        t_last = min(t_last, float(t_gnss[0]) + settings.duration)
    return outage_schedule(float(t_gnss[0]), t_last, o.start, o.duration, o.period, o.stop_before_end)


def aiding_sources(imu: ImuData, data: ProcessInput, track: AlignmentTrack, outages: list, t_ref: float,
                   settings: ProcessSettings, tight: TightInput | None) -> list:
    """GNSS fixes (loose) or raw pseudorange/Doppler (tight), then ZUPT and NHC when enabled."""
    g, c = settings.gnss, settings.constraints
    lever = np.asarray(g.lever_arm, dtype=float)
    aiding = []
    zupt = None
    if c.zupt:
        zupt = Zupt(imu, c.zupt_window, c.zupt_gyro_std, c.zupt_accel_std, c.zupt_sigma, c.zaru_sigma, c.zupt_gate)
    if settings.mode == "loose":
        use = np.ones(len(track.t), dtype=bool) if not outages else ~outage_mask(track.t, outages)
        use &= select_quality(data.fixes["q"].values, g.max_quality, _where(settings))
        aiding.append(GnssFixes(track.t, track.lat, track.lon, track.alt, track.vel, track.cov_pos, track.cov_vel,
                                lever, use, gate=g.gate, use_velocity=g.use_velocity and track.vel_measured,
                                vel_latency=g.vel_latency, gating=(g.gating, g.huber_k, g.p_fa)))
    else:
        tight.set_outages(outages, settings.outages.remove_position, t_ref)
        aiding.append(tight.aiding(lever, t_ref))
    if zupt is not None:
        aiding.append(zupt)
    if c.nhc:
        aiding.append(Nhc((float(c.nhc_sigma[0]), float(c.nhc_sigma[1])), c.nhc_lever_x, c.nhc_min_speed,
                          c.nhc_gate, zupt))
    o = settings.odometry
    if o.enabled:
        if data.odometry is None:
            raise UserError(f"{_where(settings)}: [odometry] is configured but no odometry data were given")
        aiding.append(Odometer(data.odometry["t_gps"].values - t_ref, data.odometry["speed"].values, o.sigma,
                               np.asarray(o.lever_arm, dtype=float), 0.0, o.max_gap, o.gate))
    return aiding


#: the update kind that shows each mode's GNSS source was used
_GNSS_KIND = {"loose": ("gnss_pos", "GNSS position fix"), "tight": ("pr", "pseudorange")}


def check_aided(eng: IntegrationEngine, settings: ProcessSettings) -> None:
    """A UserError when the configured GNSS source applied no update over the whole run (an
    INS-only solution nobody asked for), unless ``settings.allow_unaided``."""
    kind, what = _GNSS_KIND[settings.mode]
    if settings.allow_unaided or any(i.kind == kind and i.accepted for i in eng.innovations):
        return
    raise UserError(f"{_where(settings)}: no {what} update was applied over the run (all withheld, gated or "
                    "outside the IMU span): the solution would be INS only; set [process] allow_unaided = true "
                    "to accept that")


def check_odometry(eng: IntegrationEngine, settings: ProcessSettings) -> None:
    """A UserError when [odometry] is configured and no odometer update was applied over the run
    (no sample near any filter epoch, or all gated), unless ``[odometry] allow_missing``."""
    o = settings.odometry
    if not o.enabled or o.allow_missing or any(i.kind == "odometer" and i.accepted for i in eng.innovations):
        return
    raise UserError(f"{_where(settings)}: [odometry] is configured but no odometer update was applied over the run "
                    "(no odometry sample within max_gap of a filter epoch, or all gated); set [odometry] "
                    "allow_missing = true to accept that")


def odometer_variables(sol: xr.Dataset, eng: IntegrationEngine, odo: Odometer) -> None:
    """The odometer scale factor k_hat (forward, smoothed) and its sigma into the solution."""
    lay = eng.layout
    if not lay.odometer:
        return
    t = sol["t"].values
    P = np.array([e.P[lay.odo, lay.odo] for e in eng.epochs])
    sol["odometer_scale"] = ("time", odo.scale_at(t), {"units": "1", "long_name": "odometer scale factor k "
                                                       "(z = (1 + k) v) (forward filter)"})
    sol["sigma_odometer_scale"] = ("time", np.sqrt(np.maximum(P, 0.0)), {"units": "1"})
    if eng.s.smoother:
        xs, Ps = eng.smoothed_corrections()
        sol["odometer_scale_smoothed"] = ("time", odo.scale_at(t, before=True) + xs[:, lay.odo],
                                          {"units": "1", "long_name": "odometer scale factor k (smoothed)"})
        sol["sigma_odometer_scale_smoothed"] = ("time", np.sqrt(np.maximum(Ps[:, lay.odo, lay.odo], 0.0)),
                                                {"units": "1"})


def process(data: ProcessInput, settings: ProcessSettings, *, progress=None) -> ProcessResult:
    """Align, filter and smooth recorded IMU and GNSS data (the steps of the module docstring).

    Parameters
    ----------
    data : ProcessInput
        The IMU samples and the GNSS fixes and/or raw observations (as the readers of
        :mod:`navsofe.io` return them).
    settings : ProcessSettings
        Every setting, SI units (:func:`navsofe.scenarios.process_settings` makes them from a
        configuration file).
    progress : callable, optional
        Called with a message at each step.

    Returns
    -------
    ProcessResult
        The solution Dataset (forward and smoothed navigation states, sigmas, innovations), the
        outages, the time origin and the reference fixes.

    Raises
    ------
    navsofe.errors.UserError
        Data that cannot be processed (no GNSS epoch, no static segment, ...; one line).
    """
    if settings.mode == "odometry":
        return process_odometry(data, settings)
    tight, t_gnss_abs, t_ref, imu, track, stat, t_move = _prepare(data, settings)
    if stat is None:  # in-motion alignment: no static segment for the Allan fit
        if settings.noise_from_allan or settings.noise_scale is not None:
            raise UserError(f"{_where(settings)}: noise_from_allan / noise_scale need a static segment, and the "
                            "record starts moving (in-motion alignment); give the noise in [imu] instead")
        allan, model = {}, settings.imu_model
        init = motion_state(imu, track, t_move, model, settings, tight)
    else:
        allan, fits = _allan_dict(imu, stat)
        model = noise_model(settings, allan, fits)
        init = initial_state(imu, track, stat, t_move, model, settings, tight)
    f = settings.filter
    engine = EngineSettings(init.layout, model, init.imu_dt, f.cov_dt,
                            tight.clock_psd if tight is not None else (0.0, 0.0), f.smoother)
    eng = IntegrationEngine(engine, imu, init.nav, init.P0)
    t_all = t_gnss_abs - t_ref
    outs = outage_windows(t_all, settings)
    aiding = aiding_sources(imu, data, track, outs, t_ref, settings, tight)
    times = np.unique(np.concatenate([track.t if settings.mode == "loose" else tight.t_abs - t_ref]))
    times = times[(times > init.t_align + 1e-9) & (times <= imu.t[-1])]
    if settings.duration is not None:
        times = times[times <= t_all[0] + settings.duration + 1e-9]
    eng.run(times, aiding, progress)
    check_aided(eng, settings)
    check_odometry(eng, settings)
    lever = np.asarray(settings.gnss.lever_arm, dtype=float)
    sol = solution_dataset(eng, t_ref, outs, lever, name=settings.name, config=settings.source, mode=settings.mode)
    sol.attrs.update({f"allan_{k}": v for k, v in allan.items()})
    for a in aiding:
        if isinstance(a, Odometer):
            odometer_variables(sol, eng, a)
    sa, ma = init.static, init.motion
    if sa is not None:
        sol.attrs.update(align_time_s=init.t_align, alignment_method="static", static_duration_s=sa.duration,
                         static_roll_deg=float(np.rad2deg(sa.roll)), static_pitch_deg=float(np.rad2deg(sa.pitch)))
    else:
        sol.attrs.update(align_time_s=init.t_align, alignment_method="motion", static_duration_s=0.0,
                         motion_window_s=ma.window, motion_heading=ma.heading_source,
                         motion_roll_deg=float(np.rad2deg(ma.roll)), motion_pitch_deg=float(np.rad2deg(ma.pitch)),
                         motion_heading_deg=float(np.rad2deg(ma.heading)),
                         motion_heading_matched_deg=float(np.rad2deg(ma.heading_matched)))
    ref = {}
    pos = data.fixes
    if pos is not None:
        ref = {"t": t_all, "lat": pos["lat"].values, "lon": pos["lon"].values, "alt": pos["height"].values,
               "q": pos["q"].values}
    return ProcessResult(sol, eng, outs, t_ref, ref, settings)


def process_odometry(data: ProcessInput, settings: ProcessSettings) -> ProcessResult:
    """``mode = "odometry"``: speed and yaw-rate dead reckoning aided by the GNSS fixes, no IMU
    (:mod:`navsofe.ins.dead_reckoning`). The filter starts at the first fix faster than
    ``align_speed`` inside the odometry span, heading = the GNSS course there (sigma as the
    INS's, ``heading_sigma_extra`` included); ``lever_arm`` of [gnss] is the antenna relative to
    the odometer's reference point. Outages, quality selection and the no-update rule as for
    the INS."""
    where, o, g = _where(settings), settings.odometry, settings.gnss
    if data.odometry is None:
        raise UserError(f"{where}: mode 'odometry' needs an [odometry] table")
    obs = data.observations
    if data.fixes is None and obs is not None and obs.attrs.get("navsofe_kind") == "observation_table":
        return _odometry_pseudoranges(data, settings)
    if data.fixes is None:
        raise UserError(f"{where}: mode 'odometry' needs GNSS fixes ([gnss] pos or table) or an observation table "
                        "(pseudoranges with given satellite states)")
    t_ref = float(datetime64_to_gps_seconds(data.fixes["time"].values)[0])
    track = alignment_track(data, replace(settings, mode="loose"), t_ref, None)
    t_odo = data.odometry["t_gps"].values - t_ref
    dr = DeadReckoning(t_odo, data.odometry["speed"].values, data.odometry["yaw_rate"].values, o.speed_noise,
                       o.yaw_rate_noise, o.height_rw, o.yaw_rate_bias_rw, np.asarray(g.lever_arm, dtype=float),
                       g.gate)
    inside = (track.t >= t_odo[0] - 1e-9) & (track.t <= t_odo[-1] + 1e-9)
    cand = np.flatnonzero(inside & (track.speed >= settings.alignment.align_speed) & np.isfinite(track.speed))
    if not len(cand):
        raise UserError(f"{where}: no GNSS epoch faster than align_speed = {settings.alignment.align_speed} m/s "
                        "inside the odometry span; cannot start the dead reckoning")
    i0 = int(cand[0])
    v0 = track.vel[i0]
    sig_h = float(np.hypot(np.sqrt(track.cov_vel[i0, 0, 0] + track.cov_vel[i0, 1, 1]) / track.speed[i0],
                           settings.alignment.heading_sigma_extra))
    psi0 = float(np.mod(np.arctan2(v0[0], v0[1]), 2 * np.pi))
    arm, _ = dr._arm(psi0)
    lat, lon, alt = (float(v) for v in llh_offset(float(track.lat[i0]), float(track.lon[i0]), float(track.alt[i0]),
                                                  -arm))
    s0 = DrState(float(track.t[i0]), lat, lon, alt, psi0)
    P0 = np.zeros((6, 6))
    P0[0:3, 0:3] = track.cov_pos[i0]
    P0[3, 3], P0[4, 4], P0[5, 5] = sig_h**2, o.scale_sigma**2, o.yaw_rate_bias_sigma**2
    outs = outage_windows(track.t, settings)
    use = np.ones(len(track.t), dtype=bool) if not outs else ~outage_mask(track.t, outs)
    use &= select_quality(data.fixes["q"].values, g.max_quality, where)
    keep = (track.t > s0.t + 1e-9) & inside
    if settings.duration is not None:
        keep &= track.t <= track.t[0] + settings.duration + 1e-9
    dr.run(s0, P0, track.t[keep], _Subset(track, keep, g.use_velocity), use[keep])
    if not settings.allow_unaided and not any(i.kind == "gnss_pos" and i.accepted for i in dr.innovations):
        raise UserError(f"{where}: no GNSS position fix update was applied over the run (all withheld, gated or "
                        "outside the odometry span): the solution would be dead reckoning only; set [process] "
                        "allow_unaided = true to accept that")
    sol = dr_solution_dataset(dr, t_ref, outs, name=settings.name, config=settings.source)
    sol.attrs.update(align_time_s=s0.t, alignment_method="gnss_track")
    pos = data.fixes
    ref = {"t": track.t, "lat": pos["lat"].values, "lon": pos["lon"].values, "alt": pos["height"].values,
           "q": pos["q"].values}
    return ProcessResult(sol, dr, outs, t_ref, ref, settings)


class _Subset:
    """The fixes of an AlignmentTrack at a mask of its epochs (what DeadReckoning.run reads)."""

    def __init__(self, track: AlignmentTrack, keep: np.ndarray, use_velocity: bool) -> None:
        for k in ("lat", "lon", "alt", "vel", "cov_pos", "cov_vel"):
            setattr(self, k, getattr(track, k)[keep])
        self.vel_measured = bool(track.vel_measured and use_velocity)  # the fixes' own velocities only


def _odometry_pseudoranges(data: ProcessInput, settings: ProcessSettings) -> ProcessResult:
    """:func:`process_odometry` aided by the pseudoranges of an observation table with given
    satellite states (:mod:`navsofe.io.observation_table`) instead of fixes: one receiver clock
    per system and a common drift (TCXO PSDs unless ``[gnss] clock_psd``); the start (position,
    heading, clocks) from the table's single-point solutions (:func:`navsofe.gnss.given.spp_from_table`)."""
    from navsofe.gnss.given import GivenSatellites, spp_from_table
    from navsofe.ins.tight import TCXO_H0, TCXO_HM2

    where, o, g = _where(settings), settings.odometry, settings.gnss
    obs = data.observations
    sats = GivenSatellites(obs)
    spp = spp_from_table(obs)
    t_abs = datetime64_to_gps_seconds(obs["time"].values)
    t_ref = float(t_abs[0])
    t = t_abs - t_ref
    lat, lon, h = spp["lat"].values, spp["lon"].values, spp["height"].values
    v_ecef = np.stack([spp[k].values for k in ("vel_x", "vel_y", "vel_z")], axis=1)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    ve = -so * v_ecef[:, 0] + co * v_ecef[:, 1]
    vn = -sl * co * v_ecef[:, 0] - sl * so * v_ecef[:, 1] + cl * v_ecef[:, 2]
    speed = np.hypot(ve, vn)
    t_odo = data.odometry["t_gps"].values - t_ref
    ok = (spp["valid"].values == 1) & np.isfinite(speed) & (speed >= settings.alignment.align_speed)
    ok &= (t >= t_odo[0] - 1e-9) & (t <= t_odo[-1] + 1e-9)
    cand = np.flatnonzero(ok)
    if not len(cand):
        raise UserError(f"{where}: no single-point solution of the observation table faster than align_speed = "
                        f"{settings.alignment.align_speed} m/s (Doppler or range rate needed) inside the odometry "
                        "span; cannot start the dead reckoning")
    i0 = int(cand[0])
    systems = sats.systems
    psd = g.clock_psd if g.clock_psd is not None else (TCXO_H0 / 2 * earth.C_LIGHT**2,
                                                       2 * np.pi**2 * TCXO_HM2 * earth.C_LIGHT**2)
    dr = DeadReckoning(t_odo, data.odometry["speed"].values, data.odometry["yaw_rate"].values, o.speed_noise,
                       o.yaw_rate_noise, o.height_rw, o.yaw_rate_bias_rw, np.asarray(g.lever_arm, dtype=float),
                       g.gate, clock_systems=systems, clock_psd=tuple(psd), elevation_mask=g.elevation_mask,
                       code_sigma=tuple(g.code_sigma))
    psi0 = float(np.mod(np.arctan2(ve[i0], vn[i0]), 2 * np.pi))
    arm, _ = dr._arm(psi0)
    la, lo, al = (float(v) for v in llh_offset(float(lat[i0]), float(lon[i0]), float(h[i0]), -arm))
    clk0 = np.nan_to_num(spp["system_clock"].values[i0])
    s0 = DrState(float(t[i0]), la, lo, al, psi0, clk=np.concatenate([clk0, [np.nan_to_num(spp["clock_drift"].values[i0])]]))
    n = dr.n
    P0 = np.zeros((n, n))
    sig_h = float(np.hypot(0.2 / speed[i0], settings.alignment.heading_sigma_extra))
    P0[np.arange(n), np.arange(n)] = np.concatenate([[10.0, 10.0, 15.0, sig_h, o.scale_sigma, o.yaw_rate_bias_sigma],
                                                     np.full(len(systems), 30.0), [3.0]]) ** 2
    outs = outage_windows(t, settings)
    use = np.ones(len(t), dtype=bool) if not outs else ~outage_mask(t, outs)
    keep = (t > s0.t + 1e-9) & (t <= t_odo[-1] + 1e-9)
    if settings.duration is not None:
        keep &= t <= t[0] + settings.duration + 1e-9
    pr = obs["pseudorange"].transpose("time", "sv").values.astype(float)
    sig = obs["sigma"].transpose("time", "sv").values.astype(float)
    svs = np.array([str(v) for v in obs["sv"].values])
    epochs = []
    for k in np.flatnonzero(keep):
        m = np.isfinite(pr[k])
        epochs.append((svs[m], pr[k, m], sig[k, m] if np.all(np.isfinite(sig[k, m])) else None) if m.any() else None)
    dr.run(s0, P0, t[keep], None, use[keep], pseudoranges=epochs, sats=sats, t_ref=t_ref)
    if not settings.allow_unaided and not any(i.kind == "pr" and i.accepted for i in dr.innovations):
        raise UserError(f"{where}: no pseudorange update was applied over the run (all withheld, gated, masked or "
                        "outside the odometry span): the solution would be dead reckoning only; set [process] "
                        "allow_unaided = true to accept that")
    sol = dr_solution_dataset(dr, t_ref, outs, name=settings.name, config=settings.source)
    if dr.n > 6:
        st = [e[0] for e in dr.epochs]
        for j, c in enumerate(systems):
            sol[f"clock_bias_{c}"] = ("time", np.array([x.clk[j] for x in st]), {"units": "m",
                                                                                "long_name": f"receiver clock c dt, {c}"})
        sol["clock_drift"] = ("time", np.array([x.clk[-1] for x in st]), {"units": "m/s"})
    sol.attrs.update(align_time_s=s0.t, alignment_method="spp_track", gnss_input="pseudoranges")
    return ProcessResult(sol, dr, outs, t_ref, {}, settings)
