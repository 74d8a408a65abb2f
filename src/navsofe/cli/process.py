"""``navsofe process``: INS/GNSS processing of recorded data configured by a TOML file.

    navsofe process CONFIG.toml --out FILE.nc [--pos FILE.pos] [--kml FILE.kml]
                    [--no-outages | --outages] [--forward]
    navsofe process CONFIG.toml --calibrate-noise [--imu-only] [--summary FILE.json]

CONFIG is a file or the name of a shipped configuration (``drive_0708-lc``, ``walk-tc``); the
format is in ``docs/real-data.md``. The solution (position, velocity, attitude with sigma,
sensor-error estimates, innovations; forward filter and RTS smoothed) goes to a NetCDF file
with ``navsofe_kind = "solution"``; when the GNSS file is an RTK solution it is also the
reference, and the errors against it (with the simulated outages) are printed; a ``[reference]``
table names a separate reference trajectory (``.pos`` or a table, with its lever arm and time
offset) to evaluate against instead (:mod:`navsofe.scenarios.user_data`).

``--calibrate-noise`` runs the all-GNSS forward filter repeatedly and prints the IMU white-noise
densities, the scale of the receiver's GNSS sigma (``[gnss] sigma_scale``; fixed with
``--imu-only``) and the GNSS velocity latency that maximise the likelihood of its own GNSS
innovations (:mod:`navsofe.ins.calibration`), as TOML lines for the configuration; it never
simulates outages nor evaluates against the reference.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from navsofe.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "process",
        help="INS/GNSS processing of recorded data (loosely/tightly coupled EKF + RTS smoother)",
        description="Closed-loop error-state INS/GNSS filter and RTS smoother over recorded IMU and GNSS data, "
                    "configured by a TOML file (docs/real-data.md).",
    )
    p.add_argument("config", help="processing configuration (TOML file, or the name of a shipped one)")
    p.add_argument("--out", help="output NetCDF file (.nc); required unless --calibrate-noise")
    p.add_argument("--pos", help="also write the solution as an RTKLIB .pos file (antenna position)")
    p.add_argument("--kml", help="also write the track as KML")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--outages", dest="outages", action="store_true", default=None,
                   help="simulate the GNSS outages of [outages] even if not enabled there")
    g.add_argument("--no-outages", dest="outages", action="store_false", help="use all GNSS")
    p.add_argument("--forward", action="store_true", help="export the forward-filter solution (default: smoothed)")
    p.add_argument("--summary", help="write the evaluation (or calibration) summary as JSON to this file")
    p.add_argument("--calibrate-noise", action="store_true",
                   help="calibrate the IMU white noise and GNSS velocity latency on the all-GNSS innovations "
                        "(maximum likelihood) and print them; processes nothing else")
    p.add_argument("--imu-only", action="store_true",
                   help="with --calibrate-noise: keep [gnss] sigma_scale fixed (calibrate only the IMU white noise "
                        "and the latency)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from navsofe.ins.solution import antenna_track
    from navsofe.io.results import netcdf_write_engine
    from navsofe.io.solution import best_suffix, write_kml, write_pos
    from navsofe.scenarios.processing import load_config, run_process
    from navsofe.scenarios.user_data import evaluate_run, evaluation_line

    if args.calibrate_noise:
        return _calibrate(args)
    if args.out is None:
        raise UserError("process: --out FILE.nc is required (unless --calibrate-noise)")
    out = Path(args.out)
    if out.suffix != ".nc":
        raise UserError(f"process: --out {out}: expected a .nc file name")
    cfg = load_config(args.config)
    res = run_process(cfg, outages=args.outages)
    run_ = evaluate_run(cfg, res)  # against [reference], else the fixes' RTK-fixed epochs
    ds, summary = run_.solution, run_.summary
    for name, ev in run_.evaluation.items():
        print(evaluation_line(name, ev.summary, run_.reference))
    kinds = ds["innov_kind"].values
    for k in np.unique(kinds):
        m = kinds == k
        z = ds["innov_value"].values[m] / ds["innov_sigma"].values[m]
        print(f"innovations {k:9s}: {m.sum():6d}, normalised RMS {np.sqrt(np.mean(z**2)):.2f}, "
              f"rejected {int((ds['innov_accepted'].values[m] == 0).sum())}")
    ds.to_netcdf(out, engine=netcdf_write_engine())
    print(f"wrote {out}")
    suf = best_suffix(ds, "" if args.forward else None)
    track = antenna_track(ds, suf) if args.pos or args.kml else None
    if args.pos:
        print(f"wrote {write_pos(ds, args.pos, suf, position=track, point='antenna')}")
    if args.kml:
        print(f"wrote {write_kml(ds, args.kml, suf, position=track)}")
    if args.summary:
        Path(args.summary).write_text(json.dumps(summary, indent=1, default=float))
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    import numpy as np

    from navsofe.ins.calibration import calibrate_process_noise
    from navsofe.scenarios.processing import load_config, process_settings, read_inputs

    cfg = load_config(args.config)
    settings = process_settings(cfg)
    cal, v = calibrate_process_noise(read_inputs(cfg, settings), settings, gnss_scale=not args.imu_only,
                                     progress=print, max_runs=45 if not args.imu_only else 40)
    deg = 180.0 / np.pi
    gs = "" if args.imu_only else f"; GNSS sigma scale {cal.scales[2]:.3f} x the receiver's"
    print(f"calibrated (maximum likelihood of the all-GNSS innovations, {len(cal.runs)} runs, "
          f"{'converged' if cal.converged else 'NOT converged'}): scales gyro {cal.scales[0]:.3f}, "
          f"accel {cal.scales[1]:.3f} x the static Allan white noise{gs}; -lnL {cal.nll:.1f}; "
          + ", ".join(f"{k} normalised RMS {r:.3f}" for k, r in cal.normalised_rms.items()))
    print("[imu]")
    print("gyro_noise = [" + ", ".join(f'"{x * deg:.4g} deg/s/sqrt(Hz)"' for x in v["gyro_noise"]) + "]")
    print("accel_noise = [" + ", ".join(f'"{x:.4g} m/s^2/sqrt(Hz)"' for x in v["accel_noise"]) + "]")
    print("[gnss]")
    print(f'vel_latency = "{v["vel_latency"]:.4f} s"')
    if "sigma_scale" in v:
        print(f'sigma_scale = {v["sigma_scale"]:.4g}')
    names = ["gyro_scale", "accel_scale"] + ([] if args.imu_only else ["sigma_scale"]) + [
        "vel_latency", "nll", "normalised_rms"]
    if args.summary:
        Path(args.summary).write_text(json.dumps(
            {"values": v, "scales": cal.scales.tolist(), "nll": cal.nll, "normalised_rms": cal.normalised_rms,
             "converged": cal.converged,
             "runs": [dict(zip(names, r, strict=True)) for r in cal.runs]}, indent=1, default=float))
    return 0
