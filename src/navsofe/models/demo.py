"""The generic demo: a vehicle's position/velocity errors and a receiver clock, ranged to beacons.

Error states about a nominal straight, constant-velocity path p_nom(t) = p0 + v0 t in a
local (east, north) plane [m]:

    d(dp)/dt = dv,  d(dv)/dt = w_a          (velocity random walk, PSD q_a [m^2/s^3])
    d(b)/dt = c + w_b,  d(c)/dt = w_c       (clock bias [m] and drift [m/s], two-state clock)

Range to beacon j at b_j (nonlinear in the error state, linearised by the filter):

    z_j = |p_nom + dp - b_j| - |p_nom - b_j| + b + v_j,   v_j ~ N(0, R).

Its Jacobian is [u_j^T, 0, 0, 1, 0] with the unit line of sight u_j = (p - b_j)/|p - b_j|
evaluated at p = p_nom + dp (the estimate, in the extended Kalman filter).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from navsofe.config import Table, options_table
from navsofe.errors import ScenarioError
from navsofe.estimation.system import Dynamics, Measurement, Schedule, State, StateSpace
from navsofe.models.registry import register_measurement, register_model

DEMO_STATES = [
    State("pos_east", "m", "position", "east position error"),
    State("pos_north", "m", "position", "north position error"),
    State("vel_east", "m/s", "velocity", "east velocity error"),
    State("vel_north", "m/s", "velocity", "north velocity error"),
    State("clock_bias", "m", "clock", "receiver clock bias (range units)"),
    State("clock_drift", "m/s", "clock", "receiver clock drift (range-rate units)"),
]


class VehicleClockDynamics(Dynamics):
    """Constant-velocity vehicle errors plus a two-state clock (time invariant)."""

    time_invariant = True

    def __init__(
        self,
        q_accel: float,
        q_bias: float,
        q_drift: float,
        sigma0: Sequence[float],
        origin: Sequence[float] = (0.0, 0.0),
        velocity: Sequence[float] = (0.0, 0.0),
        prefix: str = "veh",
    ) -> None:
        self.states = StateSpace(DEMO_STATES, prefix)
        self.origin = np.asarray(origin, dtype=float)
        self.velocity = np.asarray(velocity, dtype=float)
        F = np.zeros((6, 6))
        F[0, 2] = F[1, 3] = 1.0
        F[4, 5] = 1.0
        Q = np.diag([0.0, 0.0, q_accel, q_accel, q_bias, q_drift])
        self._F, self._Q = F, Q
        s0 = np.asarray(sigma0, dtype=float)
        if s0.shape != (6,):
            raise ValueError("sigma0 needs 6 values")
        self._P0 = np.diag(s0**2)

    def matrices(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self._F, self._Q

    def initial_covariance(self) -> np.ndarray:
        return self._P0

    def nominal_position(self, t: float) -> np.ndarray:
        return self.origin + self.velocity * t

    def derived_outputs(self, t: float) -> list[tuple[str, str, np.ndarray]]:
        return [("horizontal_error_east", "m", np.eye(6)[0]), ("horizontal_error_north", "m", np.eye(6)[1])]


class BeaconRange(Measurement):
    """Ranges from the vehicle to fixed beacons, plus the clock bias (nonlinear h)."""

    unit = "m"

    def __init__(
        self,
        name: str,
        states: StateSpace,
        beacons: np.ndarray,
        R: float,
        schedule: Schedule,
        nominal,
        prefix: str,
        threshold: float | None = None,
    ) -> None:
        self.name = name
        self.beacons = np.asarray(beacons, dtype=float)
        self._R = float(R)
        self.schedule = schedule
        self.threshold = threshold
        self.nominal = nominal
        self.n = len(states)
        self.ip = [states.index(f"{prefix}.pos_east"), states.index(f"{prefix}.pos_north")]
        self.ib = states.index(f"{prefix}.clock_bias")

    def components(self, t: float) -> list[str]:
        return [f"beacon{j + 1}" for j in range(len(self.beacons))]

    def h(self, x: np.ndarray, t: float) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        p0 = self.nominal(t)
        p = p0 + x[..., self.ip]
        rng = np.linalg.norm(p[..., None, :] - self.beacons, axis=-1)
        rng0 = np.linalg.norm(p0 - self.beacons, axis=-1)
        return rng - rng0 + x[..., self.ib, None]

    def jacobian(self, x: np.ndarray | None, t: float) -> np.ndarray:
        p0 = self.nominal(t)
        if x is None:
            p = p0
            shape = ()
        else:
            x = np.asarray(x, dtype=float)
            p = p0 + x[..., self.ip]
            shape = x.shape[:-1]
        los = p[..., None, :] - self.beacons
        los = los / np.linalg.norm(los, axis=-1, keepdims=True)
        m = len(self.beacons)
        H = np.zeros(shape + (m, self.n))
        H[..., self.ip[0]] = los[..., 0]
        H[..., self.ip[1]] = los[..., 1]
        H[..., self.ib] = 1.0
        return H

    def noise(self, t: float) -> np.ndarray:
        return self._R * np.eye(len(self.beacons))


def _east_north(opts, key: str, default: list, unit: str) -> list[float]:
    """An [east, north] pair of quantities in SI (anything else: one line naming the option)."""
    value = opts.lookup(key, default)
    if not isinstance(value, list) or len(value) != 2:
        raise opts.error(key, f"expected [east, north] in {unit}, got {value!r}")
    return [opts.convert(key, v, unit) for v in value]


@register_model("demo_vehicle")
def build_vehicle(trajectory, options: Mapping) -> VehicleClockDynamics:
    """Factory for the demo vehicle/clock model (options in SI: m, m/s, m^2/s^3 ...)."""
    opts = options_table(options, "demo_vehicle", {"q_accel", "q_bias", "q_drift", "sigma0", "origin", "velocity",
                                                   "prefix"})
    sigma0 = opts.lookup("sigma0", [10.0, 10.0, 0.5, 0.5, 30.0, 1.0])
    units0 = ["m", "m", "m/s", "m/s", "m", "m/s"]
    if not isinstance(sigma0, list) or len(sigma0) != 6:
        raise opts.error("sigma0", "expected 6 standard deviations (pos E, N, vel E, N, clock bias, drift)")
    sig = [opts.convert("sigma0", s, units0[i]) for i, s in enumerate(sigma0)]
    for i, v in enumerate(sig):
        if v <= 0:
            raise opts.error("sigma0", f"element {i}: expected a positive standard deviation, got {sigma0[i]!r}")
    return VehicleClockDynamics(
        q_accel=_nonneg(opts, "q_accel", 1e-4, "m^2/s^3"),
        q_bias=_nonneg(opts, "q_bias", 1e-2, "m^2/s"),
        q_drift=_nonneg(opts, "q_drift", 1e-4, "m^2/s^3"),
        sigma0=sig,
        origin=_east_north(opts, "origin", [0.0, 0.0], "m"),
        velocity=_east_north(opts, "velocity", [20.0, 5.0], "m/s"),
        prefix=opts.string("prefix", "veh"),
    )


@register_measurement("beacon_range")
def build_beacon_range(system_dynamics, trajectory, options: Mapping, schedule: Schedule, name: str) -> BeaconRange:
    opts = options_table(options, "beacon_range", {"beacons", "R", "prefix", "threshold"})
    dyn = _find_vehicle(system_dynamics)
    raw = opts.lookup("beacons")
    try:
        beacons = np.array([[opts.convert("beacons", v, "m") for v in b] for b in raw], dtype=float)
    except (TypeError, ValueError):  # not numbers, or ragged
        beacons = np.zeros((0, 0))
    if beacons.ndim != 2 or beacons.shape[1] != 2 or len(beacons) == 0:
        raise opts.error("beacons", "expected a list of [east, north] positions in m")
    R = opts.quantity("R", "m^2")
    if R <= 0:
        raise opts.error("R", f"expected a positive variance, got {opts['R']!r}")
    return BeaconRange(
        name, system_dynamics.states, beacons, R, schedule, dyn.nominal_position,
        prefix=opts.string("prefix", dyn.states.prefix or "veh"),
        threshold=opts.get("threshold"),
    )


def _nonneg(opts: Table, key: str, default: float, unit: str) -> float:
    v = opts.quantity(key, unit, default)
    if v < 0:
        raise opts.error(key, f"expected a non-negative spectral density in {unit}, got {opts[key]!r}")
    return v


def _find_vehicle(dyn) -> VehicleClockDynamics:
    if isinstance(dyn, VehicleClockDynamics):
        return dyn
    for part in getattr(dyn, "parts", []):
        if isinstance(part, VehicleClockDynamics):
            return part
    raise ScenarioError("measurement 'beacon_range' needs a 'demo_vehicle' model in the system")
