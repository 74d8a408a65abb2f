"""Numbers of the GPS error model and its measurements, as printed in the seed, converted once.

Every value is written in the seed's own unit (ft, ft/s, ft^2/s) and converted to SI (m, s)
here; nothing else in navsofe converts GPS-model parameters. Sources: seed §4.1.1-4.1.4
(states, P0, Q), eqs 4.1-4.6 (F, Q), §4.4.2 (measurement noise: eq 4.21 pseudorange, eq 4.30
delta-range and the 0.5 ft^2 of §4.4.3, eq 4.33 baro), §5.2.1 (tuning experiments).
"""

from __future__ import annotations

from navsofe import earth

FT = earth.FOOT  #: metres per foot

# ----- user clock (§4.1.1, eq 4.1): bias and drift, no driving noise ----------------------
CLOCK_BIAS_VAR0 = 9e14 * FT**2  #: P0 of the clock bias, 9e14 ft^2
CLOCK_DRIFT_VAR0 = 9e10 * FT**2  #: P0 of the clock drift, 9e10 ft^2/s^2

# ----- per channel (§4.1.2-4.1.4, eqs 4.2-4.4) ----------------------------------------------
ATM_TAU = 500.0  #: atmospheric delay correlation time [s] (eq 4.2)
ATM_Q = 0.004 * FT**2  #: atmospheric driving-noise PSD, 0.004 ft^2/s (eq 4.2)
ATM_VAR0 = 1.0 * FT**2  #: atmospheric P0, 1 ft^2
CODE_TAU = 1.0  #: code-loop correlation time [s] (eq 4.3)
CODE_Q = 0.5 * FT**2  #: code-loop driving-noise PSD, 0.5 ft^2/s (eq 4.3)
CODE_VAR0 = 0.25 * FT**2  #: code-loop P0, 0.25 ft^2
SAT_VAR0 = 25.0 * FT**2  #: satellite-position random bias P0 per ECEF axis, 25 ft^2 (eq 4.4)

# ----- measurement noise (§4.4.2) -----------------------------------------------------------
PSEUDORANGE_R = 1026.0 * FT**2  #: eq 4.21, 1026 ft^2 (Martin 15:118)
DELTA_RANGE_R = 0.16 * FT**2  #: eq 4.30, 0.16 ft^2
BARO_R = 1e-4 * FT**2  #: eq 4.33, 0.0001 ft^2

# ----- tuning experiments (§5.2.1) ----------------------------------------------------------
# The §5.2.1 tuning values (tau 100 s and 50 s, Q 0.03 ft^2/s, R 250 ft^2) are written once, in
# the scenario files gps-ins-static-{atm100,atm50} and gps-ins-static-filter-{atm100,atm50}.
#: The per-satellite bias-plus-drift pair of §5.2.1 has no numbers in the seed; navsofe's
#: defaults (documented in docs/gps-ins.md): 100 ft and 0.1 ft/s initial sigma, no noise.
SV_BIAS_VAR0 = 100.0**2 * FT**2
SV_DRIFT_VAR0 = 0.1**2 * FT**2

# ----- receiver error models beyond the seed (docs/gps-ins.md §10-§13); navsofe's defaults -------
IONO_TAU = 1800.0  #: ionospheric zenith-delay correlation time [s] (navsofe's choice)
TROPO_TAU = 3600.0  #: tropospheric zenith-delay correlation time [s] (navsofe's choice)
MULTIPATH_TAU = 100.0  #: code multipath correlation time [s] (navsofe's choice: a static antenna)
SA_SIGMA = 23.0  #: selective availability sigma [m] (Brown & Hwang's second-order Markov SA model)
SA_OMEGA = 0.012  #: its natural frequency [rad/s]
SA_DAMPING = 2.0**-0.5  #: its damping ratio (PSD 2 sqrt(2) w0^3 sigma^2 / (w^4 + w0^4))

#: Default receiver: four channels used by the filter (seed §4: 22 states), 5 deg mask.
N_CHANNELS = 4
MASK_ANGLE_DEG = 5.0
