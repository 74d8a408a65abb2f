"""The 93 states of the Litton LN-93/LN-94 INS error truth model (seed Table 3.1, Appendix A).

Order and subvectors follow the seed exactly (state k of the seed is index k-1 here):

* δx1 (1-13)  general errors: position angles δθ, platform angles δφ, velocity errors δV,
  the baro-inertial vertical channel (δh, δh_L, δS3, δS4);
* δx2 (14-29) correlated errors (first-order Markov) and trends;
* δx3 (30-47) gyro bias errors (random constants);
* δx4 (48-69) accelerometer bias errors (random constants);
* δx5 (70-75) accelerometer and gyro initial thermal transients (first-order Markov);
* δx6 (76-93) gyro compliance terms (random constants).

Model units: SI (m, m/s, m/s^2, rad, rad/s, s), as for every navsofe model; the seed's
table values (ft, arcsec, deg/h, μg, ...) are converted once in ``parameters.py``.
Every state is an error "computed minus true" (Appendix A: "vector angle from true to
computer frame", "error in computed velocity"). The seed symbol of each state is kept in
``SEED_SYMBOLS``; the OCR resolutions of the names are documented in docs/ln93-model.md.
"""

from __future__ import annotations

from navsofe.estimation.system import State, StateSpace

#: (name, unit, group, seed symbol, description) for seed states 1..93.
_TABLE: list[tuple[str, str, str, str, str]] = [
    # --- δx1: general errors (Table A.1) ---
    ("dtheta_x", "rad", "general", "δθ_x", "x-component of the vector angle from true to computer frame"),
    ("dtheta_y", "rad", "general", "δθ_y", "y-component of the vector angle from true to computer frame"),
    ("dtheta_z", "rad", "general", "δθ_z", "z-component of the vector angle from true to computer frame"),
    ("dphi_x", "rad", "general", "δφ_x", "x-component of the vector angle from true to platform frame"),
    ("dphi_y", "rad", "general", "δφ_y", "y-component of the vector angle from true to platform frame"),
    ("dphi_z", "rad", "general", "δφ_z", "z-component of the vector angle from true to platform frame"),
    ("dV_x", "m/s", "general", "δV_x", "x-component (true frame) of the error in computed velocity"),
    ("dV_y", "m/s", "general", "δV_y", "y-component (true frame) of the error in computed velocity"),
    ("dV_z", "m/s", "general", "δV_z", "z-component (true frame) of the error in computed velocity"),
    ("dh", "m", "general", "δh", "error in vehicle altitude above the reference ellipsoid"),
    ("dh_L", "m", "general", "δh_L", "error in lagged inertial altitude"),
    ("dS3", "m/s^2", "general", "δS3", "error in vertical channel aiding state S3 (acceleration)"),
    ("dS4", "m", "general", "δS4", "error in vertical channel aiding state S4 (altitude)"),
    # --- δx2: correlated errors and trends (Table A.2) ---
    ("b_xc", "rad/s", "correlated", "b_xc", "x gyro correlated drift rate (Markov, 10 min)"),
    ("b_yc", "rad/s", "correlated", "b_yc", "y gyro correlated drift rate (Markov, 10 min)"),
    ("b_zc", "rad/s", "correlated", "b_zc", "z gyro correlated drift rate (Markov, 10 min)"),
    ("nabla_xc", "m/s^2", "correlated", "∇_xc", "x accelerometer and velocity quantizer correlated noise (Markov, 5 min)"),
    ("nabla_yc", "m/s^2", "correlated", "∇_yc", "y accelerometer and velocity quantizer correlated noise (Markov, 5 min)"),
    ("nabla_zc", "m/s^2", "correlated", "∇_zc", "z accelerometer and velocity quantizer correlated noise (Markov, 5 min)"),
    ("dg_x", "m/s^2", "correlated", "δg_x", "x-component (true frame) of the gravity vector error (Markov in distance, 20 nmi)"),
    ("dg_y", "m/s^2", "correlated", "δg_y", "y-component (true frame) of the gravity vector error (Markov in distance, 20 nmi)"),
    ("dg_z", "m/s^2", "correlated", "δg_z", "z-component (true frame) of the gravity vector error (Markov in distance, 20 nmi)"),
    ("dh_c", "m", "correlated", "δh_c", "barometer correlated bias error (Markov, 600 s)"),
    ("b_xt", "rad/s^2", "trend", "b_xt", "x gyro drift trend (drift = b_xt * t)"),
    ("b_yt", "rad/s^2", "trend", "b_yt", "y gyro drift trend (drift = b_yt * t)"),
    ("b_zt", "rad/s^2", "trend", "b_zt", "z gyro drift trend (drift = b_zt * t)"),
    ("nabla_xt", "m/s^3", "trend", "∇_xt", "x accelerometer bias trend (bias = ∇_xt * t)"),
    ("nabla_yt", "m/s^3", "trend", "∇_yt", "y accelerometer bias trend (bias = ∇_yt * t)"),
    ("nabla_zt", "m/s^3", "trend", "∇_zt", "z accelerometer bias trend (bias = ∇_zt * t)"),
    # --- δx3: gyro bias errors (Table A.3) ---
    ("b_x", "rad/s", "gyro_bias", "b_x", "x gyro drift rate repeatability"),
    ("b_y", "rad/s", "gyro_bias", "b_y", "y gyro drift rate repeatability"),
    ("b_z", "rad/s", "gyro_bias", "b_z", "z gyro drift rate repeatability"),
    ("S_gx", "1", "gyro_bias", "S_gx", "x gyro scale factor error"),
    ("S_gy", "1", "gyro_bias", "S_gy", "y gyro scale factor error"),
    ("S_gz", "1", "gyro_bias", "S_gz", "z gyro scale factor error"),
    ("chi_1", "rad", "gyro_bias", "χ1", "x gyro misalignment about the y-axis (senses ω_z)"),
    ("chi_2", "rad", "gyro_bias", "χ2", "y gyro misalignment about the x-axis (senses ω_z)"),
    ("chi_3", "rad", "gyro_bias", "χ3", "z gyro misalignment about the x-axis (senses ω_y)"),
    ("nu_1", "rad", "gyro_bias", "ν1", "x gyro misalignment about the z-axis (senses ω_y)"),
    ("nu_2", "rad", "gyro_bias", "ν2", "y gyro misalignment about the z-axis (senses ω_x)"),
    ("nu_3", "rad", "gyro_bias", "ν3", "z gyro misalignment about the y-axis (senses ω_x)"),
    ("D_xxx", "s/rad", "gyro_bias", "D_xxx", "x gyro scale factor non-linearity (drift = D ω_x^2)"),
    ("D_yyy", "s/rad", "gyro_bias", "D_yyy", "y gyro scale factor non-linearity (drift = D ω_y^2)"),
    ("D_zzz", "s/rad", "gyro_bias", "D_zzz", "z gyro scale factor non-linearity (drift = D ω_z^2)"),
    ("SQb_x", "1", "gyro_bias", "SQb_x", "x gyro scale factor asymmetry (drift = 0.5 SQb |ω_x|)"),
    ("SQb_y", "1", "gyro_bias", "SQb_y", "y gyro scale factor asymmetry (drift = 0.5 SQb |ω_y|)"),
    ("SQb_z", "1", "gyro_bias", "SQb_z", "z gyro scale factor asymmetry (drift = 0.5 SQb |ω_z|)"),
    # --- δx4: accelerometer bias errors (Table A.4) ---
    ("nabla_bx", "m/s^2", "accel_bias", "∇_bx", "x accelerometer bias repeatability"),
    ("nabla_by", "m/s^2", "accel_bias", "∇_by", "y accelerometer bias repeatability"),
    ("nabla_bz", "m/s^2", "accel_bias", "∇_bz", "z accelerometer bias repeatability"),
    ("S_Ax", "1", "accel_bias", "S_Ax", "x accelerometer and velocity quantizer scale factor error"),
    ("S_Ay", "1", "accel_bias", "S_Ay", "y accelerometer and velocity quantizer scale factor error"),
    ("S_Az", "1", "accel_bias", "S_Az", "z accelerometer and velocity quantizer scale factor error (on A_z', gravity removed)"),
    ("SQA_x", "1", "accel_bias", "SQA_x", "x accelerometer and velocity quantizer scale factor asymmetry"),
    ("SQA_y", "1", "accel_bias", "SQA_y", "y accelerometer and velocity quantizer scale factor asymmetry"),
    ("SQA_z", "1", "accel_bias", "SQA_z", "z accelerometer and velocity quantizer scale factor asymmetry (on |A_z'|)"),
    ("f_xx", "s^2/m", "accel_bias", "f_xx", "x accelerometer error coefficient of A_x^2"),
    ("f_yy", "s^2/m", "accel_bias", "f_yy", "y accelerometer error coefficient of A_y^2"),
    ("f_zz", "s^2/m", "accel_bias", "f_zz", "z accelerometer error coefficient of A_z'^2"),
    ("f_xy", "s^2/m", "accel_bias", "f_xy", "x accelerometer error coefficient of A_x A_y"),
    ("f_xz", "s^2/m", "accel_bias", "f_xz", "x accelerometer error coefficient of A_x A_z"),
    ("f_yx", "s^2/m", "accel_bias", "f_yx", "y accelerometer error coefficient of A_y A_x"),
    ("f_yz", "s^2/m", "accel_bias", "f_yz", "y accelerometer error coefficient of A_y A_z"),
    ("f_zx", "s^2/m", "accel_bias", "f_zx", "z accelerometer error coefficient of A_z A_x"),
    ("f_zy", "s^2/m", "accel_bias", "f_zy", "z accelerometer error coefficient of A_z A_y"),
    ("mu_1", "rad", "accel_bias", "μ1", "x accelerometer misalignment about the z-axis (senses A_y)"),
    ("mu_2", "rad", "accel_bias", "μ2", "y accelerometer misalignment about the z-axis (senses A_x)"),
    ("mu_3", "rad", "accel_bias", "μ3", "z accelerometer misalignment, senses A_y (seed: 'about Y-axis'; see docs)"),
    ("sigma_3", "rad", "accel_bias", "σ3", "z accelerometer misalignment, senses A_x (seed: 'about X-axis'; see docs)"),
    # --- δx5: thermal transients (Table A.5) ---
    ("nabla_xq", "m/s^2", "thermal", "∇_xq", "x accelerometer bias thermal transient (Markov, 60 s)"),
    ("nabla_yq", "m/s^2", "thermal", "∇_yq", "y accelerometer bias thermal transient (Markov, 60 s)"),
    ("nabla_zq", "m/s^2", "thermal", "∇_zq", "z accelerometer bias thermal transient (Markov, 60 s)"),
    ("b_xq", "rad/s", "thermal", "b_xq", "x gyro initial drift rate thermal transient (Markov, 600 s)"),
    ("b_yq", "rad/s", "thermal", "b_yq", "y gyro initial drift rate thermal transient (Markov, 600 s)"),
    ("b_zq", "rad/s", "thermal", "b_zq", "z gyro initial drift rate thermal transient (Markov, 600 s)"),
    # --- δx6: gyro compliance (Table A.6), F_<gyro><accel axis><rate axis>: drift = F A_j ω_k ---
    ("F_xyx", "s^2/m", "compliance", "F_xyx", "x gyro compliance, drift = F A_y ω_x"),
    ("F_xyy", "s^2/m", "compliance", "F_xyy", "x gyro compliance, drift = F A_y ω_y"),
    ("F_xyz", "s^2/m", "compliance", "F_xyz", "x gyro compliance, drift = F A_y ω_z"),
    ("F_xzy", "s^2/m", "compliance", "F_xzy", "x gyro compliance, drift = F A_z ω_y"),
    ("F_xzx", "s^2/m", "compliance", "F_xxx (OCR)", "x gyro compliance, drift = F A_z ω_x"),
    ("F_xzz", "s^2/m", "compliance", "F_xxx (OCR)", "x gyro compliance, drift = F A_z ω_z"),
    ("F_yxx", "s^2/m", "compliance", "F_yxx", "y gyro compliance, drift = F A_x ω_x"),
    ("F_yxz", "s^2/m", "compliance", "F_yxx (OCR)", "y gyro compliance, drift = F A_x ω_z"),
    ("F_yxy", "s^2/m", "compliance", "F_yyx (OCR)", "y gyro compliance, drift = F A_x ω_y"),
    ("F_yzx", "s^2/m", "compliance", "F_yyx (OCR)", "y gyro compliance, drift = F A_z ω_x"),
    ("F_yzz", "s^2/m", "compliance", "F_yxx (OCR)", "y gyro compliance, drift = F A_z ω_z"),
    ("F_yzy", "s^2/m", "compliance", "F_yyx (OCR)", "y gyro compliance, drift = F A_z ω_y"),
    ("F_zxy", "s^2/m", "compliance", "F_zxy", "z gyro compliance, drift = F A_x ω_y"),
    ("F_zxz", "s^2/m", "compliance", "F_zxx (OCR)", "z gyro compliance, drift = F A_x ω_z"),
    ("F_zxx", "s^2/m", "compliance", "F_zxx", "z gyro compliance, drift = F A_x ω_x"),
    ("F_zyx", "s^2/m", "compliance", "F_zyx", "z gyro compliance, drift = F A_y ω_x"),
    ("F_zyy", "s^2/m", "compliance", "F_zyy", "z gyro compliance, drift = F A_y ω_y"),
    ("F_zyz", "s^2/m", "compliance", "F_zyx (OCR)", "z gyro compliance, drift = F A_y ω_z"),
]

N_STATES = 93
assert len(_TABLE) == N_STATES

#: Local state names in seed order (index k-1 is seed state k).
NAMES: list[str] = [row[0] for row in _TABLE]
#: Seed symbol of each state (as printed, with the OCR'd ones marked).
SEED_SYMBOLS: list[str] = [row[3] for row in _TABLE]
#: Subvector slices δx1..δx6 (0-based, end exclusive).
SUBVECTORS: dict[str, slice] = {
    "dx1": slice(0, 13),
    "dx2": slice(13, 29),
    "dx3": slice(29, 47),
    "dx4": slice(47, 69),
    "dx5": slice(69, 75),
    "dx6": slice(75, 93),
}


def idx(name: str) -> int:
    """0-based index of a local state name."""
    return NAMES.index(name)


def state_space(prefix: str = "ins") -> StateSpace:
    """The 93 LN-93 states as a :class:`~navsofe.estimation.system.StateSpace`.

    Parameters
    ----------
    prefix : str
        Names are ``<prefix>.<name>``.

    Returns
    -------
    StateSpace
        The states in seed order (Appendix A), with their units and groups.
    """
    return StateSpace([State(n, u, g, d) for n, u, g, _s, d in _TABLE], prefix=prefix)


def _budget_group(name: str) -> tuple[str, str]:
    """(initial group, process group) of an LN-93 state for error budgets."""
    if name.startswith(("dtheta", "dphi", "dV_")) or name == "dh":
        noise = "gyro_noise" if name.startswith("dphi") else "accel_noise" if name.startswith("dV_") else "navigation"
        return "navigation", noise
    if name in ("dh_L", "dS3", "dS4"):
        group = "vertical_channel"
    elif name.startswith("dg_"):
        group = "gravity"
    elif name == "dh_c":
        group = "baro"
    elif name.startswith("F_"):
        group = "gyro_compliance"
    elif name.startswith(("b_", "b")) and not name.startswith("nabla"):
        group = "gyro_drift"
    elif name.startswith("nabla"):
        group = "accel_bias"
    elif name.startswith(("S_g", "D_", "SQb")):
        group = "gyro_scale_factor"
    elif name.startswith(("chi", "nu")):
        group = "gyro_misalignment"
    elif name.startswith(("S_A", "SQA", "f_")):
        group = "accel_scale_factor"
    elif name.startswith(("mu", "sigma")):
        group = "accel_misalignment"
    else:  # pragma: no cover - every state is listed above
        raise ValueError(f"no budget group for {name}")
    return group, group


#: (initial, process) error-budget group of each state, seed order.
BUDGET_GROUPS: list[tuple[str, str]] = [_budget_group(n) for n in NAMES]


def budget_groups(prefix: str = "ins") -> tuple[list[str], list[str]]:
    """Per state (seed order) the error-budget group of its initial error and of its noise,
    as ``<prefix>.<group>``: navigation (tilts, velocity, altitude), vertical_channel,
    gravity, baro, gyro_drift (correlated, trend, repeatability, thermal), accel_bias (the same
    kinds), gyro/accel scale_factor (with non-linearity and asymmetry), gyro/accel
    misalignment, gyro_compliance; the white noise of the tilts and velocities is gyro_noise
    and accel_noise."""
    p = f"{prefix}." if prefix else ""
    return [p + a for a, _ in BUDGET_GROUPS], [p + b for _, b in BUDGET_GROUPS]
