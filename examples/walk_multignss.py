"""The rtklibexplorer walk by single-point positioning with every decodable constellation.

The u-blox log's RXM-SFRBX gives GPS LNAV, Galileo I/NAV and BeiDou D1 ephemerides
(navsofe.io.ubx_gnss); RXM-RAWX gives the codes. Each system set is solved with one receiver
clock per system (ionosphere-free pairs: GPS L1/L2C, Galileo E1/E5a, BeiDou B1C/B2a) and
compared with the receiver's RTK-fixed epochs (.pos, MSL heights + N = -21.39 m).

    python examples/walk_multignss.py [../shared/data]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from navsofe import earth
from navsofe.gnss.spp import SppOptions, solve_spp
from navsofe.gnss.systems import MultiEphemeris
from navsofe.gpstime import datetime64_to_gps_seconds
from navsofe.io.pos import read_pos
from navsofe.io.ubx import read_ubx


def walk_spp(data: Path, systems: str):
    """(horizontal errors [m], satellites used per epoch, mean ENU error) at the RTK-fixed epochs."""
    d = data / "rtklibexplorer-GNSS_IMU" / "walk_0827"
    log = read_ubx(d / "gnss_1730.ubx")
    src = MultiEphemeris.from_tables({k: v for k, v in log.navigation.items() if k in systems})
    opts = SppOptions(systems=systems, dual_frequency=True, elevation_mask=np.deg2rad(10.0), sigma_a=0.5,
                      sigma_b=0.5, ionosphere="none", apply_tgd=False, fde_test="chi2", doppler=False)
    sol = solve_spp(log.rawx, src, opts)
    ref = read_pos(d / "gnss_1730_sf.pos", height_reference="msl", geoid_undulation=-21.39)
    ts, tr = datetime64_to_gps_seconds(sol["time"].values), datetime64_to_gps_seconds(ref["time"].values)
    i = np.searchsorted(tr, ts - 1e-3).clip(0, len(tr) - 1)
    ok = (np.abs(tr[i] - ts) < 1e-3) & (ref["q"].values[i] == 1) & (sol["valid"].values == 1)
    e = earth.enu_offset(sol["lat"].values[ok], sol["lon"].values[ok], sol["height"].values[ok],
                         ref["lat"].values[i[ok]], ref["lon"].values[i[ok]], ref["height"].values[i[ok]])
    return np.hypot(e[:, 0], e[:, 1]), sol["nsat"].values[ok], e.mean(axis=0), e


if __name__ == "__main__":
    data = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[2] / "shared" / "data"
    for systems in ("G", "GE", "GC", "GEC"):
        h, n, m, e = walk_spp(data, systems)
        print(f"{systems:4s}: {len(h)} RTK-fixed epochs, satellites used median {np.median(n):.0f} "
              f"(min {n.min()}, max {n.max()}), horizontal RMS {np.sqrt(np.mean(h**2)):.2f} m, "
              f"vertical RMS {np.sqrt(np.mean(e[:, 2]**2)):.2f} m, mean ENU ({m[0]:+.1f}, {m[1]:+.1f}, {m[2]:+.1f}) m")
