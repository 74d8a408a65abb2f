"""Litton LN-93/LN-94 93-state INS error truth model (seed ch. III, Appendices A-D, F).

Scenario files name it ``model = "ln93"``. Options (all optional):

* ``p0``: ``"static"`` (default) or ``"fighter"`` -- the Appendix B initial-σ column;
* ``vertical_cycle``: period of the vertical-channel Δ0 algorithm (eq 3.14), s, default 1;
* ``latitude_deg``, ``longitude_deg``, ``altitude_m``, ``yaw_deg``: a static position, used
  only when the scenario gives no trajectory;
* ``attitude_terms``: true to add the second-order attitude terms (the specific force resolved
  by the erroneous attitude) to the model's trajectory dependence, default false (MSOFE's:
  the specific force is the true trajectory's). Used by a nonlinear truth
  (``[truth] dynamics = "nonlinear"``) and by the EKF of a filter sharing the model.

Public names: :class:`LN93Dynamics`, :func:`build`, :func:`static_trajectory`,
:func:`state_space`, ``NAMES`` (local state names in seed order).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import xarray as xr

from navsofe import earth
from navsofe.config import Table, options_table
from navsofe.errors import ScenarioError
from navsofe.models.registry import register_model

from .model import LN93Dynamics, trajectory_terms
from .parameters import P0_SETS
from .states import NAMES, SEED_SYMBOLS, SUBVECTORS, state_space

__all__ = [
    "LN93Dynamics",
    "NAMES",
    "SEED_SYMBOLS",
    "SUBVECTORS",
    "build",
    "state_space",
    "static_trajectory",
    "trajectory_terms",
]

_OPTIONS = {"p0", "vertical_cycle", "latitude_deg", "longitude_deg", "altitude_m", "yaw_deg", "attitude_terms"}


def static_trajectory(
    lat: float, lon: float = 0.0, alt: float = 0.0, yaw: float = 0.0, wander_angle: float = 0.0
) -> xr.Dataset:
    """A one-sample stationary trajectory with the generator's variable names.

    The body is level; it rotates with the Earth (omega_ib^b = C_t^b Omega^t) and senses
    f^t = (0, 0, g) with g the WGS-84 normal gravity.

    Parameters
    ----------
    lat : float
        Latitude [rad].
    lon : float
        Longitude [rad].
    alt : float
        Height [m].
    yaw : float
        Yaw [rad].
    wander_angle : float
        Wander angle alpha [rad].

    Returns
    -------
    xarray.Dataset
        One time sample (SI).
    """
    from navsofe import frames

    c_tl = frames.dcm_litton_from_true(lat, lon, wander_angle)
    c_tb = frames.dcm_body_from_true(0.0, 0.0, yaw)
    g = float(earth.normal_gravity(lat, alt))
    omega_t = earth.OMEGA * c_tl[1, :]
    f_t = np.array([0.0, 0.0, g])
    one = np.ones(1)
    ds = xr.Dataset(
        {
            "lat": ("time", lat * one), "lon": ("time", lon * one), "alt": ("time", alt * one),
            "wander_angle": ("time", wander_angle * one),
            "vel_east": ("time", 0 * one), "vel_north": ("time", 0 * one), "vel_up": ("time", 0 * one),
            "vel_t": (("time", "axis"), np.zeros((1, 3))),
            "roll": ("time", 0 * one), "pitch": ("time", 0 * one), "yaw": ("time", yaw * one),
            "roll_rate": ("time", 0 * one), "pitch_rate": ("time", 0 * one), "yaw_rate": ("time", 0 * one),
            "omega_ib_b": (("time", "axis"), (c_tb @ omega_t)[None, :]),
            "f_b": (("time", "axis"), (c_tb @ f_t)[None, :]),
            "f_t": (("time", "axis"), f_t[None, :]),
            "gravity": ("time", g * one),
        },
        coords={"time": np.zeros(1), "axis": ["x", "y", "z"]},
    )
    return ds


def _number(options: Table, key: str, default: float) -> float:
    """The plain number ``options[key]`` (TOML integer or float; the reader refuses NaN, inf and
    strings), else ``default``."""
    if isinstance(options.get(key), str):
        raise options.error(key, f"expected a finite plain number (no unit: the key names it), got {options[key]!r}")
    return options.number(key, default)


@register_model("ln93")
def build(trajectory: xr.Dataset | None, options: Mapping[str, Any] | None) -> LN93Dynamics:
    """Model factory of ``model = "ln93"`` (the 93-state INS error model, seed ch. III).

    Parameters
    ----------
    trajectory : xarray.Dataset or None
        The scenario's trajectory (None: a static position from the options).
    options : mapping
        The options of the module docstring.

    Returns
    -------
    LN93Dynamics
        The model: F(t) from the trajectory (seed eqs 3.1-3.14, Appendix A), Q and P0
        (Appendix B).

    Raises
    ------
    navsofe.errors.ScenarioError
        An unknown option or a bad value (one line naming the option).
    """
    options = options_table(options, "ln93", _OPTIONS)
    p0 = options.choice("p0", tuple(P0_SETS), "static")
    cycle = options.positive("vertical_cycle", 1.0)
    attitude_terms = bool(options.boolean("attitude_terms", False))
    if trajectory is None:
        if "latitude_deg" not in options:
            raise ScenarioError(
                "ln93: needs a trajectory, or option 'latitude_deg' (with optional "
                "'longitude_deg', 'altitude_m', 'yaw_deg') for a static position"
            )
        lat = _number(options, "latitude_deg", 0.0)
        if not -90.0 < lat < 90.0:
            raise options.error("latitude_deg", f"must be strictly between -90 and 90, got {lat!r}")
        trajectory = static_trajectory(
            np.radians(lat),
            np.radians(_number(options, "longitude_deg", 0.0)),
            _number(options, "altitude_m", 0.0),
            np.radians(_number(options, "yaw_deg", 0.0)),
        )
    elif any(k in options for k in ("latitude_deg", "longitude_deg", "altitude_m", "yaw_deg")):
        raise ScenarioError("ln93: option 'latitude_deg' etc. only apply without a trajectory")
    try:
        dyn = LN93Dynamics(trajectory, p0=p0, vertical_cycle=cycle)
    except (KeyError, ValueError) as exc:
        raise ScenarioError(f"ln93: bad trajectory: {exc}") from None
    dyn.attitude_terms = attitude_terms
    return dyn
