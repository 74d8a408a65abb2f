"""``navsofe spp``: single-point positioning of a RINEX observation file.

    navsofe spp OBS --nav NAV | --sp3 SP3 [--dual-frequency] --out FILE.nc

writes per epoch ``ecef_x``, ``ecef_y``, ``ecef_z`` [m], ``clock_bias`` [m], ``nsat``, ``gdop``,
``pdop`` (and more, see :mod:`navsofe.gnss.spp`) over ``time`` (GPST) to a NetCDF file.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from navsofe.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "spp",
        help="single-point GPS positioning of a RINEX observation file",
        description="Single-point GPS positioning (weighted least squares, RAIM, DOPs, Doppler velocity) "
                    "from a RINEX observation file with broadcast (--nav) or precise (--sp3) orbits.",
    )
    p.add_argument("obs", help="RINEX 2/3 observation file")
    p.add_argument("--nav", help="RINEX navigation file (broadcast ephemerides; Klobuchar and T_GD)")
    p.add_argument("--sp3", help="SP3 precise orbit/clock file (with --nav too: T_GD and Klobuchar from it)")
    p.add_argument("--dual-frequency", action="store_true", help="ionosphere-free L1/L2 code combination")
    p.add_argument("--systems", default="G",
                   help="satellite systems, RINEX letters: G GPS, R GLONASS, E Galileo, C BeiDou (e.g. GREC; default G). "
                        "Other systems than GPS need a RINEX 3 navigation file; one receiver clock per system")
    p.add_argument("--out", required=True, help="output NetCDF file (.nc)")
    p.add_argument("--mask", type=float, default=5.0, help="elevation mask [deg] (default 5)")
    p.add_argument("--weighting", choices=["elevation", "cn0", "none"], default="elevation",
                   help="measurement weighting: sigma^2 = a^2 + b^2/sin^2(el), or a^2 + b^2 10^((45 - C/N0)/10) "
                        "(needs S1/S1C), or none (default: elevation)")
    p.add_argument("--troposphere", choices=["saastamoinen", "none"], default="saastamoinen")
    p.add_argument("--ionosphere", choices=["klobuchar", "none"], default="klobuchar",
                   help="single-frequency ionosphere model (needs ION ALPHA/BETA from --nav)")
    p.add_argument("--met", help="surface weather at the receiver 'T_degC,P_hPa,RH_pct' "
                                 "(default: standard atmosphere at the receiver height)")
    p.add_argument("--no-raim", action="store_true", help="disable fault detection and exclusion")
    p.add_argument("--rms-limit", type=float, default=6.5, help="RAIM post-fit RMS limit [m] (default 6.5)")
    p.add_argument("--fde", choices=["iterative", "exhaustive"], default="iterative",
                   help="fault exclusion: worst standardised residual out, re-solve, test again (default); or "
                        "PRSolve's exhaustive subset search, at most --max-subsets subset solutions per epoch")
    p.add_argument("--fde-test", choices=["rms", "chi2"], default="rms",
                   help="detection test: post-fit RMS > --rms-limit (default, PRSolve) or chi-square at --p-fa")
    p.add_argument("--p-fa", type=float, default=1e-3, help="false-alarm probability of the chi-square test")
    p.add_argument("--max-subsets", type=int, default=2000, help="limit of the exhaustive search (default 2000)")
    p.add_argument("--robust", action="store_true", help="Huber IRLS before the test (down-weights outliers)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from navsofe.gnss.ephemeris import BroadcastEphemeris, PreciseEphemeris
    from navsofe.gnss.spp import SppOptions, solve_spp
    from navsofe.io.rinex import read_rinex_nav, read_rinex_obs
    from navsofe.io.sp3 import read_sp3

    if not args.nav and not args.sp3:
        raise UserError("spp: give --nav NAV (broadcast ephemerides) or --sp3 SP3 (precise orbits)")
    for f in [args.obs, args.nav, args.sp3]:
        if f and not Path(f).is_file():
            raise UserError(f"spp: no such file: {f}")
    out = Path(args.out)
    if out.suffix != ".nc":
        raise UserError(f"spp: --out {out}: expected a .nc file name")
    met = None
    if args.met:
        try:
            met = tuple(float(v) for v in args.met.split(","))
            if len(met) != 3:
                raise ValueError
        except ValueError:
            raise UserError(f"spp: --met {args.met!r}: expected 'T_degC,P_hPa,RH_pct'") from None
    if not 0.0 < args.p_fa < 1.0:
        raise UserError(f"spp: --p-fa {args.p_fa}: expected a probability between 0 and 1")
    if args.max_subsets < 1:
        raise UserError(f"spp: --max-subsets {args.max_subsets}: expected a positive number")
    if not 0.0 <= args.mask < 90.0:
        raise UserError(f"spp: --mask {args.mask}: expected 0 <= mask < 90 degrees")
    systems = "".join(dict.fromkeys(args.systems.upper()))
    if not systems or any(c not in "GREC" for c in systems):
        raise UserError(f"spp: --systems {args.systems!r}: expected letters of G, R, E, C (e.g. GREC)")
    obs = read_rinex_obs(args.obs, systems=systems)
    if args.weighting == "cn0" and not any(c in obs for c in ("S1", "S1C", "S1W", "S1P")):
        raise UserError(f"spp: {args.obs}: --weighting cn0 needs a C/N0 observation (S1 or S1C); the file has none")
    if systems == "G":
        nav = read_rinex_nav(args.nav) if args.nav else None
        broadcast = BroadcastEphemeris(nav) if nav is not None else None
    else:
        from navsofe.gnss.systems import MultiEphemeris
        from navsofe.io.rinex_nav3 import read_rinex3_nav

        if not args.nav:
            raise UserError(f"spp: --systems {systems}: give --nav with a RINEX 3 navigation file")
        tables = read_rinex3_nav(args.nav)
        missing = [c for c in systems if c not in tables]
        if missing:
            raise UserError(f"spp: {args.nav}: no navigation records for system(s) {''.join(missing)} "
                            f"(it has {''.join(tables)})")
        nav = tables.get("G")
        broadcast = MultiEphemeris.from_tables({c: tables[c] for c in systems})
    source = PreciseEphemeris(read_sp3(args.sp3)) if args.sp3 else broadcast
    opts = SppOptions(
        dual_frequency=args.dual_frequency,
        elevation_mask=np.deg2rad(args.mask),
        weighting=args.weighting,
        troposphere=args.troposphere,
        ionosphere=args.ionosphere,
        met=met,
        raim=not args.no_raim,
        rms_limit=args.rms_limit,
        systems=systems, fde=args.fde, fde_test=args.fde_test, p_fa=args.p_fa, max_subsets=args.max_subsets, robust=args.robust,
        ion_alpha=None if nav is None else nav.attrs.get("ion_alpha"),
        ion_beta=None if nav is None else nav.attrs.get("ion_beta"),
    )
    sol = solve_spp(obs, source, opts, tgd_source=broadcast)
    sol.attrs["navigation_file"] = str(args.nav or "")
    sol.attrs["sp3_file"] = str(args.sp3 or "")
    from navsofe.io.results import write_results

    try:
        write_results(sol, out)
    except OSError as exc:
        raise UserError(f"spp: cannot write {out}: {exc}") from None
    ok = int(sol["valid"].sum())
    print(f"navsofe spp: {ok}/{sol.sizes['time']} epochs solved -> {out}")
    return 0 if ok else 1
