"""Benchmark: single-point positioning speed, with and without fault detection and exclusion.

* SPP epochs per second on the shipped RINEX data (``../shared/data``): ARL1 (dual-frequency,
  SP3 orbits, 120 epochs, 8-11 satellites) and GEONET 0759 (single-frequency, broadcast
  orbits, Klobuchar, 120 epochs), each with the default FDE (``fde = "iterative"``, RMS test;
  no epoch of these files fails it, so this is the cost of testing) and with ``raim = False``.
* One synthetic epoch of 20 satellites with 5 faulty pseudoranges (18-110 m on 0.5-m noise,
  chi-square test): the time of the iterative exclusion, which removes all five in 5 re-solves,
  and of the exhaustive search stopped at its limit (``max_subsets``, default 2000 subset
  solutions; C(20, 5) = 15,504 subsets would be needed).

Run: ``python benchmarks/spp.py [--repeat N]``. The last line reads
``spp_fde=<epochs/s> spp_nofde=<epochs/s> fde_20sat_5faults=<ms> exhaustive_limit=<ms>``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "gnss"))

from fde_helpers import synthetic_epoch  # noqa: E402

from navsofe.gnss.ephemeris import BroadcastEphemeris, PreciseEphemeris  # noqa: E402
from navsofe.gnss.spp import SppOptions, solve_epoch, solve_spp  # noqa: E402
from navsofe.io.rinex import read_rinex_nav, read_rinex_obs  # noqa: E402
from navsofe.io.sp3 import read_sp3  # noqa: E402

DATA = Path(os.environ.get("NAVSOFE_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
FAULTS = {2: 18.0, 5: 30.0, 9: 45.0, 13: 70.0, 17: 110.0}


def best(f, repeat: int) -> float:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return min(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    print(f"machine: {platform.machine()} {os.cpu_count()} cores; load {os.getloadavg()[0]:.2f}")
    arl = DATA / "GPSTk-ARL1-rinex-2015"
    geo = DATA / "RTKLIB-test-rinex-GEONET-2005"
    obs_a = read_rinex_obs(arl / "arlm200b.15o")
    sp3 = PreciseEphemeris(read_sp3(arl / "test_input_sp3_nav_2015_200.sp3"))
    obs_g = read_rinex_obs(geo / "07590920.05o")
    nav_g = read_rinex_nav(geo / "07590920.05n")
    bro = BroadcastEphemeris(nav_g)
    ion = dict(ion_alpha=nav_g.attrs.get("ion_alpha"), ion_beta=nav_g.attrs.get("ion_beta"))
    rates = {}
    for raim in (True, False):
        oa = SppOptions(dual_frequency=True, elevation_mask=0.0, weighting="none", met=(20, 1013, 50), raim=raim)
        og = SppOptions(raim=raim, **ion)
        ta = best(lambda oa=oa: solve_spp(obs_a, sp3, oa), a.repeat)
        tg = best(lambda og=og: solve_spp(obs_g, bro, og), a.repeat)
        n = obs_a.sizes["time"] + obs_g.sizes["time"]
        rates[raim] = n / (ta + tg)
        print(f"{'FDE on ' if raim else 'FDE off'}: ARL1 {obs_a.sizes['time'] / ta:7.0f} epochs/s, "
              f"GEONET 0759 {obs_g.sizes['time'] / tg:7.0f} epochs/s, both {rates[raim]:7.0f} epochs/s")
    svs, pr, sig, src = synthetic_epoch(20, FAULTS, seed=1)
    opts = SppOptions(weighting="sigma", troposphere="none", ionosphere="none", elevation_mask=0.0, fde_test="chi2",
                      doppler=False, apply_tgd=False)
    sol = solve_epoch(1.3e9, svs, pr, src, opts, sigma=sig)
    assert sorted(sol.excluded) == sorted(svs[list(FAULTS)]), sol.excluded
    t_it = best(lambda: solve_epoch(1.3e9, svs, pr, src, opts, sigma=sig), max(a.repeat, 20))
    from dataclasses import replace

    ex = replace(opts, fde="exhaustive")
    t_ex = best(lambda: solve_epoch(1.3e9, svs, pr, src, ex, sigma=sig), 1)
    sol_ex = solve_epoch(1.3e9, svs, pr, src, ex, sigma=sig)
    print(f"20 satellites, 5 faults: iterative {t_it * 1e3:.2f} ms ({sol.solves} re-solves, all 5 excluded); "
          f"exhaustive {t_ex * 1e3:.0f} ms for {sol_ex.solves} subsets ({'valid' if sol_ex.valid else 'stopped at the limit'})")
    assert np.isfinite(t_it)
    print(f"spp_fde={rates[True]:.0f} spp_nofde={rates[False]:.0f} fde_20sat_5faults={t_it * 1e3:.2f} "
          f"exhaustive_limit={t_ex * 1e3:.0f}")


if __name__ == "__main__":
    main()
