"""The profile language (TOML) and the segment planner (PROFGEN, AFAL-TR-76-247; seed §2.7.1).

A profile file has an ``[initial]`` table, an optional ``[defaults]`` table and an ordered
array of ``[[segment]]`` tables; ``docs/profgen.md`` documents every key. Angles are in
degrees, angular rates in deg/s, lengths in metres, speeds in m/s and times in seconds.

The planner turns the segments into the four smooth kinematic channels of
:mod:`navsofe.trajectory.kinematics` (speed, flight-path angle, course, extra roll). Every
segment starts and ends with all rates zero and the flight-path angle zero, so segments chain
without jumps. Any problem raises :class:`navsofe.errors.ScenarioError` with a one-line
message naming the file, the segment (1-based index and type) and the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from navsofe import earth
from navsofe.config import NAMED, ConfigSource, Table, read_toml, resolve_file
from navsofe.trajectory.kinematics import (
    SMOOTHSTEP_PEAK,
    Channel,
    rate_profile,
    smooth_change,
)

#: Directory of the shipped profiles.
LIBRARY = Path(__file__).resolve().parents[1] / "scenarios" / "library" / "profiles"

#: Segment keys and defaults (None: no default). Units: deg, deg/s, deg/s^2, m, m/s, m/s^2, s.
SEGMENT_KEYS: dict[str, dict[str, Any]] = {
    "hold": {"duration": None, "until": None},
    "accelerate": {"to_speed": None, "rate": 3.0, "jerk": 2.0},
    "decelerate": {"to_speed": None, "rate": 2.0, "jerk": 2.0},
    "climb": {"to_alt": None, "angle": None, "rate": None, "pitch_rate": 3.0, "pitch_accel": 3.0,
              "max_load": 9.0},
    "descend": {"to_alt": None, "angle": None, "rate": None, "pitch_rate": 3.0, "pitch_accel": 3.0,
                "max_load": 9.0},
    "turn": {"bank": None, "rate": None, "heading_change": None, "to_heading": None,
             "duration": None, "direction": None, "roll_rate": 30.0, "max_load": 9.0},
    "straight": {"duration": None, "distance": None, "until": None},
    "roll": {"angle": 360.0, "rate": 90.0, "roll_accel": 180.0, "direction": "right"},
    "pull-up": {"angle": None, "hold": 0.0, "pitch_rate": 10.0, "pitch_accel": 20.0,
                "max_load": 9.0},
    "takeoff": {"rotate_speed": 80.0, "accel": 3.0, "jerk": 2.0, "climb_angle": 8.0,
                "to_height": 300.0, "pitch_rate": 3.0, "pitch_accel": 3.0},
    "land": {"approach_speed": 75.0, "decel": 2.0, "jerk": 2.0, "glide_angle": 3.0,
             "pitch_rate": 1.0, "pitch_accel": 1.0, "brake": 2.5},
}
INITIAL_KEYS = {"lat": None, "lon": None, "alt": 0.0, "heading": 0.0, "speed": 0.0,
                "wander_angle": 0.0, "ground_alt": None}
TOP_KEYS = {"name", "description", "initial", "defaults", "segment"}

#: Ground-contact tolerance [m]: the vehicle is on the ground below ground_alt + this.
GROUND_TOL = 0.5
#: Largest flight-path angle magnitude the Euler-angle attitude allows [deg].
MAX_GAMMA_DEG = 85.0


@dataclass
class Segment:
    index: int
    kind: str
    t_start: float
    t_end: float


@dataclass
class Plan:
    """A planned flight: initial position and the smooth kinematic channels."""

    name: str
    source: str
    lat0: float
    lon0: float
    alt0: float
    wander0: float
    ground_alt: float
    g_ref: float
    speed: Channel
    gamma: Channel
    course: Channel
    roll_extra: Channel
    duration: float = 0.0
    segments: list[Segment] = field(default_factory=list)
    description: str = ""

    def channels(self) -> list[Channel]:
        return [self.speed, self.gamma, self.course, self.roll_extra]

    def knots(self) -> np.ndarray:
        k = np.unique(np.concatenate([c.knots() for c in self.channels()]))
        return k[(k > 0.0) & (k < self.duration)]


class _Planner:
    def __init__(self, plan: Plan):
        self.p = plan
        self.t = 0.0
        self.h = plan.alt0

    # -- state -------------------------------------------------------------
    @property
    def V(self) -> float:
        return self.p.speed.value(self.t)

    @property
    def chi(self) -> float:
        return self.p.course.value(self.t)

    def on_ground(self) -> bool:
        return self.h <= self.p.ground_alt + GROUND_TOL

    def append(self, ch: Channel, pieces, t0: float | None = None) -> float:
        t0 = self.t if t0 is None else t0
        for dt, c in pieces:
            ch.append(t0 + dt, c)
        return t0 + pieces[-1][0]

    def climb_integral(self, t0: float, t1: float) -> float:
        """int V sin(gamma) dt over [t0, t1] (Gauss-Legendre on sub-intervals <= 2 s)."""
        if t1 <= t0:
            return 0.0
        knots = np.unique(np.concatenate([[t0, t1], self.p.speed.knots(), self.p.gamma.knots()]))
        knots = knots[(knots >= t0) & (knots <= t1)]
        edges = [knots[0]]
        for a, b in zip(knots[:-1], knots[1:], strict=True):
            n = max(1, int(math.ceil((b - a) / 2.0)))
            edges.extend(np.linspace(a, b, n + 1)[1:])
        edges = np.asarray(edges)
        x, w = np.polynomial.legendre.leggauss(8)
        a, b = edges[:-1, None], edges[1:, None]
        tt = 0.5 * (a + b) + 0.5 * (b - a) * x
        v = self.p.speed.evaluate(tt.ravel(), 0)[0]
        g = self.p.gamma.evaluate(tt.ravel(), 0)[0]
        f = (v * np.sin(g)).reshape(tt.shape)
        return float(np.sum(0.5 * (b - a) * w * f))

    # -- building blocks --------------------------------------------------------
    def speed_change(self, k: Table, to_speed: float, rate: float, jerk: float) -> None:
        r, ramp, hold = smooth_change(to_speed - self.V, rate, jerk)
        if r == 0.0:
            return
        self.t = self.append(self.p.speed, rate_profile(self.V, r, ramp, hold))

    def climb_to(self, k: Table, target: float, gamma_c: float, pitch_rate: float,
                 pitch_accel: float, max_load: float, key_alt: str, key_angle: str) -> None:
        """Climb or descend at constant speed to ``target`` altitude with angle |gamma_c|.

        Angles in rad, rates in rad/s. The flight path pitches up (down) along a smooth rate
        profile, holds |gamma_c| and pitches back to level; the hold time is solved so the
        altitude change int V sin(gamma) dt equals the request, and gamma_c is lowered by
        bisection when the two transitions alone would overshoot.
        """
        V = self.V
        dh = target - self.h
        if dh == 0.0:
            return
        if V <= 0.0:
            raise k.error(key_alt, "cannot change altitude at zero speed")
        sgn = 1.0 if dh > 0 else -1.0
        gmax = abs(gamma_c)
        if gmax <= 0.0 or gmax > math.radians(MAX_GAMMA_DEG):
            raise k.error(key_angle, f"flight-path angle must be in (0, {MAX_GAMMA_DEG:g}] deg, "
                          f"got {math.degrees(gmax):g}")
        self.check_pitch_load(k, V, pitch_rate, pitch_accel, max_load, sgn)
        t0 = self.t

        def transitions(g: float) -> tuple[float, list, list]:
            r, ramp, hold = smooth_change(sgn * g, pitch_rate, pitch_accel)
            up = rate_profile(0.0, r, ramp, hold)
            down = rate_profile(sgn * g, -r, ramp, hold)
            # altitude of the two transitions at constant V (symmetric)
            tmp = Channel("gamma")
            for dt, c in up:
                tmp.append(dt, c)
            T = up[-1][0]
            x, w = np.polynomial.legendre.leggauss(16)
            n = max(1, int(math.ceil(T / 2.0)))
            edges = np.linspace(0.0, T, n + 1)
            a, b = edges[:-1, None], edges[1:, None]
            tt = 0.5 * (a + b) + 0.5 * (b - a) * x
            gg = tmp.evaluate(tt.ravel(), 0)[0].reshape(tt.shape)
            h_up = float(np.sum(0.5 * (b - a) * w * V * np.sin(gg)))
            gg_dn = sgn * g - gg  # down transition mirrors the up one
            h_dn = float(np.sum(0.5 * (b - a) * w * V * np.sin(gg_dn)))
            return h_up + h_dn, up, down

        h_tr, up, down = transitions(gmax)
        hold_time = (dh - h_tr) / (V * math.sin(sgn * gmax))
        if hold_time < 0.0:
            lo, hi = 0.0, gmax
            for _ in range(80):
                mid = 0.5 * (lo + hi)
                if abs(transitions(mid)[0]) < abs(dh):
                    lo = mid
                else:
                    hi = mid
            gmax = 0.5 * (lo + hi)
            h_tr, up, down = transitions(gmax)
            hold_time = max(0.0, (dh - h_tr) / (V * math.sin(sgn * gmax)))
        t_up_end = self.append(self.p.gamma, up, t0)
        self.p.gamma.append(t_up_end, [sgn * gmax])
        self.t = self.append(self.p.gamma, down, t_up_end + hold_time)
        self.h = self.h + self.climb_integral(t0, self.t)

    def check_pitch_load(self, k: Table, V: float, pitch_rate: float, pitch_accel: float,
                         max_load: float, sgn: float) -> None:
        """Peak load factor n = 1 + V q / g of the pitch transitions (q in rad/s)."""
        g = self.p.g_ref
        q = pitch_rate
        if 1.0 + V * q / g > max_load:
            raise k.error("pitch_rate", f"load factor {1.0 + V * q / g:.2f} g exceeds "
                          f"max_load {max_load:g} g at {V:g} m/s")

    def check_ground(self, k: Table, key: str) -> None:
        if self.h < self.p.ground_alt - 1e-6:
            raise k.error(key, f"altitude {self.h:.1f} m goes below the ground "
                          f"({self.p.ground_alt:g} m)")


def _seg_hold(pl: _Planner, k: Table) -> None:
    if abs(pl.V) > 1e-9:
        raise k.error("duration", f"hold needs the vehicle at rest (speed {pl.V:g} m/s); "
                      "use 'straight' to fly on")
    pl.t += _duration_or_until(pl, k, k.one_of("duration", "until"))


def _duration_or_until(pl: _Planner, k: Table, key: str) -> float:
    if key == "duration":
        return k.positive("duration")
    until = k.number("until")
    if until <= pl.t:
        raise k.error("until", f"until {until:g} s is not after the segment start {pl.t:.3f} s")
    return until - pl.t


def _seg_speed(pl: _Planner, k: Table, kind: str) -> None:
    to = k.positive("to_speed", allow_zero=True)
    rate = k.positive("rate")
    jerk = k.positive("jerk")
    if kind == "accelerate" and to < pl.V - 1e-9:
        raise k.error("to_speed", f"accelerate to {to:g} m/s but the speed is already {pl.V:g} m/s")
    if kind == "decelerate" and to > pl.V + 1e-9:
        raise k.error("to_speed", f"decelerate to {to:g} m/s but the speed is only {pl.V:g} m/s")
    if to <= 0.0 and not pl.on_ground():
        raise k.error("to_speed", "cannot stop in the air (altitude above the ground)")
    pl.speed_change(k, to, rate, jerk)


def _seg_straight(pl: _Planner, k: Table) -> None:
    key = k.one_of("duration", "distance", "until")
    if key != "distance":
        pl.t += _duration_or_until(pl, k, key)
    else:
        d = k.positive("distance")
        if pl.V <= 0.0:
            raise k.error("distance", "straight for a distance needs a non-zero speed")
        pl.t += d / pl.V


def _seg_climb(pl: _Planner, k: Table, kind: str) -> None:
    target = k.number("to_alt")
    key = k.one_of("angle", "rate")
    V = pl.V
    if V <= 0.0:
        raise k.error("to_alt", f"{kind} needs a non-zero speed")
    if key == "angle":
        gamma = math.radians(k.positive("angle"))
    else:
        rate = k.positive("rate")
        if rate >= V:
            raise k.error("rate", f"climb rate {rate:g} m/s is not below the speed {V:g} m/s")
        gamma = math.asin(rate / V)
    if kind == "climb" and target <= pl.h:
        raise k.error("to_alt", f"climb to {target:g} m but the altitude is already {pl.h:.1f} m")
    if kind == "descend" and target >= pl.h:
        raise k.error("to_alt", f"descend to {target:g} m but the altitude is only {pl.h:.1f} m")
    if target < pl.p.ground_alt:
        raise k.error("to_alt", f"altitude {target:g} m is below the ground ({pl.p.ground_alt:g} m)")
    if kind == "descend" and target < pl.p.ground_alt + GROUND_TOL:
        raise k.error("to_alt", "descend to the ground with 'land', not 'descend'")
    pl.climb_to(k, target, gamma, math.radians(k.positive("pitch_rate")),
                math.radians(k.positive("pitch_accel")), k.positive("max_load"), "to_alt", key)


def _direction(k: Table, default: str = "right") -> float:
    d = k.string("direction", None) or default
    if d not in ("right", "left"):
        raise k.error("direction", f"expected 'right' or 'left', got {d!r}")
    return 1.0 if d == "right" else -1.0


def _seg_turn(pl: _Planner, k: Table) -> None:
    V = pl.V
    g = pl.p.g_ref
    how = k.one_of("bank", "rate")
    if V <= 0.0:
        raise k.error(how, "impossible turn: the vehicle is not moving")
    if pl.on_ground():
        raise k.error(how, "impossible turn: coordinated turns need the vehicle airborne")
    if how == "bank":
        bank = math.radians(k.positive("bank"))
        if bank >= math.radians(89.0):
            raise k.error("bank", f"impossible turn: bank {math.degrees(bank):g} deg (must be < 89)")
        rate = g * math.tan(bank) / V
    else:
        rate = math.radians(k.positive("rate"))
        bank = math.atan(V * rate / g)
    load = 1.0 / math.cos(bank)
    max_load = k.positive("max_load")
    if load > max_load:
        raise k.error(how, f"impossible turn: load factor {load:.2f} g exceeds max_load "
                      f"{max_load:g} g (bank {math.degrees(bank):.1f} deg at {V:g} m/s)")
    roll_rate = math.radians(k.positive("roll_rate"))
    ramp = SMOOTHSTEP_PEAK * bank / roll_rate
    rate_dot = rate / ramp * SMOOTHSTEP_PEAK
    amount = k.one_of("heading_change", "to_heading", "duration")
    if amount == "duration":
        sgn = _direction(k)
        dur = k.positive("duration")
        hold = dur - 2.0 * ramp
        if hold < 0.0:
            raise k.error("duration", f"impossible turn: {dur:g} s is shorter than the roll-in "
                          f"and roll-out time {2 * ramp:.2f} s")
        r = sgn * rate
    else:
        if amount == "heading_change":
            change = math.radians(k.number("heading_change"))
            if "direction" in k:
                raise k.error("direction", "not used with 'heading_change' (its sign turns)")
        else:
            target = math.radians(k.number("to_heading"))
            delta = (target - pl.chi) % (2 * math.pi)
            if "direction" in k:
                sgn = _direction(k)
                change = delta if sgn > 0 else delta - 2 * math.pi
            else:
                change = delta if delta <= math.pi else delta - 2 * math.pi
        r, ramp, hold = smooth_change(change, rate, rate_dot)
        if r == 0.0:
            return
    pl.t = pl.append(pl.p.course, rate_profile(pl.chi, r, ramp, hold))


def _seg_roll(pl: _Planner, k: Table) -> None:
    if pl.V <= 0.0 or pl.on_ground():
        raise k.error("angle", "a roll needs the vehicle airborne")
    angle = math.radians(k.positive("angle"))
    sgn = _direction(k)
    r, ramp, hold = smooth_change(sgn * angle, math.radians(k.positive("rate")),
                                  math.radians(k.positive("roll_accel")))
    q0 = pl.p.roll_extra.value(pl.t)
    pl.t = pl.append(pl.p.roll_extra, rate_profile(q0, r, ramp, hold))


def _seg_pullup(pl: _Planner, k: Table) -> None:
    V = pl.V
    angle = k.number("angle")
    if V <= 0.0 or pl.on_ground():
        raise k.error("angle", "a pull-up needs the vehicle airborne")
    if angle == 0.0 or abs(angle) > MAX_GAMMA_DEG:
        raise k.error("angle", f"flight-path angle must be non-zero and within +-{MAX_GAMMA_DEG:g} "
                      f"deg, got {angle:g}")
    gam = math.radians(angle)
    pitch_rate = math.radians(k.positive("pitch_rate"))
    pitch_accel = math.radians(k.positive("pitch_accel"))
    pl.check_pitch_load(k, V, pitch_rate, pitch_accel, k.positive("max_load"), 1.0)
    hold_at = k.positive("hold", allow_zero=True)
    r, ramp, hold = smooth_change(gam, pitch_rate, pitch_accel)
    t0 = pl.t
    t1 = pl.append(pl.p.gamma, rate_profile(0.0, r, ramp, hold), t0)
    pl.p.gamma.append(t1, [gam])
    pl.t = pl.append(pl.p.gamma, rate_profile(gam, -r, ramp, hold), t1 + hold_at)
    pl.h += pl.climb_integral(t0, pl.t)
    pl.check_ground(k, "angle")


def _seg_takeoff(pl: _Planner, k: Table) -> None:
    if not pl.on_ground():
        raise k.error("to_height", f"takeoff starts on the ground; the altitude is {pl.h:.1f} m "
                      f"above ground_alt {pl.p.ground_alt:g} m")
    vr = k.positive("rotate_speed")
    if pl.V >= vr:
        raise k.error("rotate_speed", f"already at {pl.V:g} m/s, not below rotate_speed {vr:g}")
    pl.speed_change(k, vr, k.positive("accel"), k.positive("jerk"))
    pl.climb_to(k, pl.p.ground_alt + k.positive("to_height"),
                math.radians(k.positive("climb_angle")), math.radians(k.positive("pitch_rate")),
                math.radians(k.positive("pitch_accel")), 9.0, "to_height", "climb_angle")


def _seg_land(pl: _Planner, k: Table) -> None:
    if pl.on_ground() or pl.V <= 0.0:
        raise k.error("glide_angle", "land needs the vehicle airborne")
    va = k.positive("approach_speed")
    if pl.V > va:
        pl.speed_change(k, va, k.positive("decel"), k.positive("jerk"))
    elif pl.V < va:
        pl.speed_change(k, va, k.positive("decel"), k.positive("jerk"))
    pl.climb_to(k, pl.p.ground_alt, math.radians(k.positive("glide_angle")),
                math.radians(k.positive("pitch_rate")), math.radians(k.positive("pitch_accel")),
                9.0, "glide_angle", "glide_angle")
    pl.h = pl.p.ground_alt  # quadrature residual of the glide (< 1e-6 m)
    pl.speed_change(k, 0.0, k.positive("brake"), k.positive("jerk"))


HANDLERS = {
    "hold": lambda pl, k: _seg_hold(pl, k),
    "accelerate": lambda pl, k: _seg_speed(pl, k, "accelerate"),
    "decelerate": lambda pl, k: _seg_speed(pl, k, "decelerate"),
    "straight": lambda pl, k: _seg_straight(pl, k),
    "climb": lambda pl, k: _seg_climb(pl, k, "climb"),
    "descend": lambda pl, k: _seg_climb(pl, k, "descend"),
    "turn": lambda pl, k: _seg_turn(pl, k),
    "roll": lambda pl, k: _seg_roll(pl, k),
    "pull-up": lambda pl, k: _seg_pullup(pl, k),
    "takeoff": lambda pl, k: _seg_takeoff(pl, k),
    "land": lambda pl, k: _seg_land(pl, k),
}


def resolve_profile_path(name_or_path: str | Path) -> Path:
    """A TOML path, or the name of a shipped profile in ``scenarios/library/profiles``."""
    return resolve_file(name_or_path, LIBRARY, "profile")


def load_profile(name_or_path: str | Path) -> Plan:
    """Read and plan a TOML profile.

    Parameters
    ----------
    name_or_path : str or Path
        A profile file or the name of a shipped profile.

    Returns
    -------
    Plan
        The initial state and the segments (SI), ready for the generator.

    Raises
    ------
    navsofe.errors.ScenarioError
        One line naming the file, the segment and the key.
    """
    path = resolve_profile_path(name_or_path)
    return plan_profile(read_toml(path, style=NAMED), str(path))


def plan_profile(spec: dict, source: str = "<profile>") -> Plan:
    """Plan a profile given as a dictionary (the parsed TOML).

    Parameters
    ----------
    spec : dict
        The profile's tables (docs/profgen.md); quantities carry units.
    source : str
        How messages name it.

    Returns
    -------
    Plan
        The initial state and the segments (SI).

    Raises
    ------
    navsofe.errors.ScenarioError
        One line naming the file, the segment and the key.
    """
    src = ConfigSource(source, style=NAMED)
    src.table(spec, "", TOP_KEYS, noun="top-level key")
    init = spec.get("initial")
    if not isinstance(init, dict):
        raise src.error("missing [initial] table")
    all_keys = {key for keys in SEGMENT_KEYS.values() for key in keys}
    defaults = src.table(spec.get("defaults", {}), "[defaults]", all_keys)
    ki = src.table(init, "[initial]", INITIAL_KEYS, unlisted={"type"}, defaults=[INITIAL_KEYS])
    lat = ki.number("lat")
    lon = ki.number("lon")
    if abs(lat) > 89.0:
        raise ki.error("lat", f"latitude {lat:g} deg is outside [-89, 89]")
    alt = ki.number("alt")
    speed = ki.positive("speed", allow_zero=True)
    ground = ki.number("ground_alt", None)
    if ground is None:  # at rest: on the ground; moving: airborne over the ellipsoid
        ground = alt if speed == 0.0 else min(0.0, alt)
    if alt < ground:
        raise ki.error("alt", f"altitude {alt:g} m is below the ground ({ground:g} m)")
    if speed > 0 and alt <= ground + GROUND_TOL:
        raise ki.error("speed", "a moving start must be airborne (alt above ground_alt)")
    name = spec.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise src.error("'name' must be a string")
    desc = spec.get("description", "")
    plan = Plan(
        name=name, source=source, lat0=math.radians(lat), lon0=math.radians(lon), alt0=alt,
        wander0=math.radians(ki.number("wander_angle")), ground_alt=ground,
        g_ref=float(earth.normal_gravity(math.radians(lat), 0.0)),
        speed=Channel.constant("speed", speed), gamma=Channel.constant("gamma", 0.0),
        course=Channel.constant("course", math.radians(ki.number("heading"))),
        roll_extra=Channel.constant("roll_extra", 0.0), description=str(desc),
    )
    segs = spec.get("segment", [])
    if not isinstance(segs, list) or not segs:
        raise src.error("no [[segment]] tables")
    pl = _Planner(plan)
    for i, seg in enumerate(segs, start=1):
        src.table(seg, f"segment {i}")
        kind = seg.get("type")
        if kind is None:
            raise src.error("missing segment type", f"segment {i}", "type")
        if not isinstance(kind, str) or kind not in HANDLERS:
            raise src.error(f"unknown segment type {kind!r} (expected one of {', '.join(SEGMENT_KEYS)})",
                            f"segment {i}", "type")
        spec_k = SEGMENT_KEYS[kind]
        k = src.table(seg, f"segment {i} ({kind})", spec_k, unlisted={"type"},
                      defaults=[{key: v for key, v in defaults.items() if key in spec_k}, spec_k])
        t0 = pl.t
        HANDLERS[kind](pl, k)
        pl.check_ground(k, "type")
        plan.segments.append(Segment(i, kind, t0, pl.t))
    plan.duration = pl.t
    if plan.duration <= 0.0:
        raise src.error("the profile has zero duration")
    return plan
