"""A synthetic GNSS epoch for the fault-exclusion tests and the SPP benchmark: satellites spread
over the sky of a receiver, exact pseudoranges (no atmosphere, clocks zero) plus white noise and
chosen faults, and an orbit source that returns the fixed satellite positions."""

from __future__ import annotations

import numpy as np

from navsofe.earth import C_LIGHT, geodetic_to_ecef
from navsofe.frames import dcm_nav_from_gps
from navsofe.gnss.ephemeris import SatState
from navsofe.gnss.geometry import sagnac_rotate

RX = geodetic_to_ecef(np.deg2rad(40.0), np.deg2rad(-105.0), 1600.0)
CLOCK = 1234.5  # receiver clock bias [m]


class FixedSatellites:
    """An orbit source (``state(sv, t)``) with fixed ECEF positions and zero clocks."""

    def __init__(self, svs, pos):
        self.index = {s: i for i, s in enumerate(svs)}
        self.pos = np.asarray(pos, dtype=float)

    def state(self, sv, t):
        sv = np.atleast_1d(np.asarray(sv).astype(str))
        i = np.array([self.index[s] for s in sv])
        n = len(i)
        return SatState(self.pos[i].copy(), np.zeros((n, 3)), np.zeros(n), np.zeros(n), np.zeros(n),
                        np.ones(n, bool), np.full(n, -1))


def synthetic_epoch(n: int = 20, faults: dict[int, float] | None = None, sigma: float = 0.5, seed: int = 1,
                    systems: str = "G", isb: tuple = ()):
    """(svs, pseudoranges [m], sigma [m], source) for ``n`` satellites at elevations 10-85 deg;
    ``faults`` maps satellite index -> bias [m]; ``isb`` the clock offsets of the further systems [m]."""
    rng = np.random.default_rng(seed)
    el = np.deg2rad(rng.uniform(10.0, 85.0, n))
    az = np.deg2rad(np.linspace(0.0, 360.0, n, endpoint=False) + rng.uniform(0, 10, n))
    lat, lon = np.deg2rad(40.0), np.deg2rad(-105.0)
    c_ne = dcm_nav_from_gps(lat, lon).T  # ENU -> ECEF
    u_enu = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=1)
    u = u_enu @ c_ne.T
    # range to a 26,560-km orbit along u
    r0 = np.linalg.norm(RX)
    b = RX @ u.T
    rng_m = -b + np.sqrt(b**2 - r0**2 + 26_560e3**2)
    pos_rx_frame = RX + u * rng_m[:, None]
    # the source holds positions at transmission in the ECEF frame of transmission
    tau = rng_m / C_LIGHT
    pos = sagnac_rotate(pos_rx_frame, -tau)
    svs = np.array([f"{systems[k % len(systems)]}{k + 1:02d}" for k in range(n)])
    clock = np.array([CLOCK + (0.0 if k % len(systems) == 0 else isb[k % len(systems) - 1]) for k in range(n)])
    pr = rng_m + clock + rng.normal(0.0, sigma, n)
    for k, f in (faults or {}).items():
        pr[k] += f
    return svs, pr, np.full(n, sigma), FixedSatellites(svs, pos)
