"""Settings of the recorded-data pipeline (:func:`navsofe.ins.pipeline.process`), in SI units.

Each class is one table of a processing configuration (docs/real-data.md, "Processing
configuration"), with the same names and defaults; :mod:`navsofe.scenarios.processing` builds
them from a TOML file, and code may build them directly. ``None`` means "derived from the data
or the model" where a field says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from navsofe.ins.imu_model import ImuErrorModel

__all__ = ["GnssSettings", "AlignmentSettings", "ConstraintSettings", "FilterSettings", "OutageSettings",
           "OdometrySettings", "ProcessSettings"]


@dataclass
class GnssSettings:
    """[gnss]: the antenna, and how the fixes (loose) or raw measurements (tight) are used."""

    #: antenna relative to the IMU, body forward-right-down [m]
    lever_arm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # loosely coupled: position / velocity fixes
    #: scale of the fixes' own position and velocity sigma [1]
    sigma_scale: tuple[float, float] = (1.0, 1.0)
    #: accept fixes of quality Q <= this (RTKLIB: 1 fix, 2 float, ..., 5 single)
    max_quality: int = 2
    #: innovation gate [sigma] (None: no gate); also the tightly coupled gate
    gate: float | None = None
    use_velocity: bool = True
    #: the velocity tagged t was measured at t - vel_latency [s]
    vel_latency: float = 0.0
    # tightly coupled: raw pseudorange and Doppler
    #: "iono-free" (C1C/C2L when both exist) or "L1"
    code: str = "iono-free"
    #: satellite systems of the tightly coupled filter (RINEX letters, "G" or e.g. "GREC"):
    #: one receiver clock and an inter-system bias state per further system (navsofe.ins.tight)
    systems: str = "G"
    #: C/N0 mask [dB-Hz]
    cn0_mask: float = 0.0
    #: code sigma^2 = a^2 + b^2 / sin^2(el): (a, b) [m]
    code_sigma: tuple[float, float] = (0.5, 0.5)
    #: Doppler (pseudorange-rate) sigma [m/s]
    doppler_sigma: float = 0.1
    #: elevation mask [rad]
    elevation_mask: float = float(np.deg2rad(10.0))
    #: receiver clock bias and drift PSDs [m^2/s, m^2/s^3] (None: a TCXO, navsofe.ins.tight)
    clock_psd: tuple[float, float] | None = None
    #: gating of the GNSS position fixes and pseudoranges: "gate" (the scalar gate), "huber"
    #: (inflate R of outliers) or "fde" (iterative chi-square exclusion), navsofe.ins.robust
    gating: str = "gate"
    #: Huber threshold [sigma] and false-alarm probability of the "fde" test
    huber_k: float = 3.0
    p_fa: float = 1e-3


@dataclass
class AlignmentSettings:
    """[alignment]: the static segment, levelling and the initial heading."""

    #: GNSS speed that ends the static segment [m/s]
    static_speed: float = 0.2
    #: IMU samples dropped before the first motion [s]
    static_margin: float = 1.0
    #: the heading is taken from the GNSS velocity at the first epoch this fast [m/s]
    align_speed: float = 1.0
    #: heading sigma added for crab and mounting [rad]
    heading_sigma_extra: float = float(np.deg2rad(2.0))
    #: levelling sigma [rad]
    tilt_sigma: float = float(np.deg2rad(0.2))
    #: gyrocompass instead (tactical IMUs)
    gyrocompass: bool = False
    #: "static" (levelling on the static segment), "motion" (velocity matching while moving,
    #: navsofe.ins.motion_alignment) or "auto" (static when the record starts with at least 50
    #: static IMU samples, else motion)
    method: str = "auto"
    #: in-motion alignment: the window of GNSS epochs matched [s]
    motion_window: float = 5.0
    #: in-motion alignment: heading from the GNSS "track" (course) or the "matching" itself
    motion_heading: str = "track"


@dataclass
class ConstraintSettings:
    """[constraints]: non-holonomic constraint and zero-velocity / zero-rate updates."""

    nhc: bool = False
    #: lateral and vertical body-velocity sigma [m/s]
    nhc_sigma: tuple[float, float] = (0.1, 0.1)
    #: distance along the body to the rear axle [m]
    nhc_lever_x: float = 0.0
    nhc_min_speed: float = 1.0
    nhc_gate: float | None = None
    zupt: bool = False
    zupt_window: float = 1.0
    zupt_gyro_std: float = float(np.deg2rad(2.0))
    zupt_accel_std: float = 0.12
    zupt_sigma: float = 0.02
    #: zero-rate update sigma [rad/s] (None: none)
    zaru_sigma: float | None = None
    zupt_gate: float = 4.0


@dataclass
class FilterSettings:
    """[filter]: steps and options of the closed-loop filter."""

    #: mechanisation step [s] (None: 1 / the IMU rate)
    imu_dt: float | None = None
    #: covariance sub-step [s]
    cov_dt: float = 0.05
    #: RTS smoother
    smoother: bool = True
    #: scale-factor states (None: when the IMU model has scale-factor sigmas)
    scale_factors: bool | None = None


@dataclass
class OutageSettings:
    """[outages]: simulated GNSS outages (navsofe.analysis.evaluation.outage_schedule) [s]."""

    enabled: bool = False
    start: float = 40.0
    duration: float = 15.0
    period: float = 45.0
    stop_before_end: float = 30.0
    #: tightly coupled: withhold the raw measurements in the outages too
    remove_position: bool = True


@dataclass
class OdometrySettings:
    """[odometry]: wheel-speed aiding (navsofe.ins.odometry) and the odometry-only dead
    reckoning (navsofe.ins.dead_reckoning)."""

    #: use the odometry input (the configuration has an [odometry] table)
    enabled: bool = False
    #: forward-speed measurement sigma [m/s]
    sigma: float = 0.05
    #: estimate the odometer scale factor (a state), with this initial sigma [1]
    scale_factor: bool = True
    scale_sigma: float = 0.05
    #: the odometer's wheel point relative to the IMU, body forward-right-down [m]
    lever_arm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: no update at an epoch farther than this from an odometer sample [s]
    max_gap: float = 0.5
    #: innovation gate [sigma] (None: none)
    gate: float | None = None
    #: accept a run in which no odometer update was applied (else a UserError)
    allow_missing: bool = False
    # odometry-only dead reckoning (mode "odometry")
    #: white-noise densities of the speed [m/s/sqrt(Hz)] and of the yaw rate [rad/s/sqrt(Hz)]
    speed_noise: float = 0.05
    yaw_rate_noise: float = float(np.deg2rad(0.05))
    #: yaw-rate bias: initial sigma [rad/s] and random-walk density [rad/s/sqrt(s)]
    yaw_rate_bias_sigma: float = float(np.deg2rad(0.5))
    yaw_rate_bias_rw: float = float(np.deg2rad(0.005))
    #: height random walk [m/sqrt(s)] (the odometer does not see the vertical)
    height_rw: float = 0.5


@dataclass
class ProcessSettings:
    """Everything :func:`navsofe.ins.pipeline.process` needs besides the data."""

    #: the IMU's error model (white noise, biases, scale factors)
    imu_model: ImuErrorModel
    #: "loose" (GNSS position / velocity fixes) or "tight" (raw pseudorange and Doppler)
    mode: str = "loose"
    #: process only this long after the first GNSS epoch [s] (None: all)
    duration: float | None = None
    #: C_s^b: IMU sensor axes to body forward-right-down
    mounting: np.ndarray = field(default_factory=lambda: np.eye(3))
    #: replace the white noise by the Allan fit of the static segment
    noise_from_allan: bool = False
    #: (s_g, s_a): white noise = s times the static segment's per-axis Allan white noise
    noise_scale: tuple[float, float] | None = None
    gnss: GnssSettings = field(default_factory=GnssSettings)
    alignment: AlignmentSettings = field(default_factory=AlignmentSettings)
    constraints: ConstraintSettings = field(default_factory=ConstraintSettings)
    filter: FilterSettings = field(default_factory=FilterSettings)
    outages: OutageSettings = field(default_factory=OutageSettings)
    odometry: OdometrySettings = field(default_factory=OdometrySettings)
    #: accept a run in which the configured GNSS source applied no update (else a UserError)
    allow_unaided: bool = False
    #: labels for the solution's attributes: a name, and the configuration it came from
    name: str = ""
    source: str = ""
