"""``navsofe profile PROFILE --out FILE.nc``: generate a trajectory with PROFGEN."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "profile", help="generate a trajectory and ideal IMU data from a flight profile",
        description="Generate a trajectory (position, velocity, attitude, rates, specific force "
                    "and ideal IMU increments) from a TOML flight profile or the name of a "
                    "shipped profile (e.g. fighter-45n). See docs/profgen.md.")
    p.add_argument("profile", help="profile TOML file or shipped profile name")
    p.add_argument("--out", type=Path, required=True, help="output netCDF file")
    p.add_argument("--rate", type=float, default=1.0,
                   help="trajectory output rate [Hz] (default 1; must divide --imu-rate)")
    p.add_argument("--imu-rate", type=float, default=100.0,
                   help="rate of the ideal IMU increments [Hz] (default 100)")
    p.add_argument("--csv", type=Path, metavar="FILE.csv",
                   help="also write CSV (the IMU increments go to FILE_imu.csv)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from navsofe.errors import UserError
    from navsofe.io.trajectory import write_trajectory, write_trajectory_csv
    from navsofe.trajectory.generator import generate_profile

    for name in ("rate", "imu_rate"):
        v = getattr(args, name)
        if not v > 0:
            raise UserError(f"--{name.replace('_', '-')} must be positive, got {v:g}")
    try:
        ds = generate_profile(args.profile, rate=args.rate, imu_rate=args.imu_rate)
    except ValueError as exc:  # rate not dividing imu_rate
        raise UserError(f"--rate/--imu-rate: {exc}") from None
    write_trajectory(ds, args.out)
    print(f"wrote {args.out} ({ds.attrs['profile']}: {ds.attrs['duration_s']:.1f} s, "
          f"{ds.sizes['time']} samples at {args.rate:g} Hz, {ds.sizes['time_imu']} IMU "
          f"increments at {args.imu_rate:g} Hz)")
    if args.csv:
        files = write_trajectory_csv(ds, args.csv)
        print("wrote " + ", ".join(str(f) for f in files))
    return 0
