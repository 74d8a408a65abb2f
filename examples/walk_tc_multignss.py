"""The walk, tightly coupled, with each set of decodable constellations (docs/real-data.md).

Runs the shipped ``walk-tc`` configuration with ``[gnss] constellations`` = G, GE, GC and GEC
(GPS LNAV, Galileo I/NAV and BeiDou D1 ephemerides decoded from the u-blox RXM-SFRBX; one
receiver clock plus an inter-system bias state per further system, navsofe.ins.tight), once
with all raw GNSS and once with the configuration's two 15-s outages, and prints the
satellites used and the errors against the RTK-fixed reference epochs.

    python examples/walk_tc_multignss.py            # the eight runs
    python examples/walk_tc_multignss.py --table    # GEC from an observation table (DataFrame)
"""

from __future__ import annotations

import sys

import numpy as np

from navsofe.analysis.evaluation import evaluate
from navsofe.scenarios.processing import config_table, load_config, run_process


def satellites_used(ds) -> tuple[list[str], float]:
    """(the satellites with pseudorange updates, median number per update epoch)."""
    pr = ds["innov_kind"].values == "pr"
    svs = ds["innov_component"].values[pr]
    _, per_epoch = np.unique(ds["innov_t"].values[pr], return_counts=True)
    return sorted(set(svs.tolist())), float(np.median(per_epoch))


def main() -> None:
    for systems in ("G", "GE", "GC", "GEC"):
        for outages in (False, True):
            cfg = load_config("walk-tc")
            cfg["gnss"]["constellations"] = systems
            res = run_process(cfg, outages=outages)
            ds, ref = res.solution, res.reference
            a = {}
            for suf, name in (("", "forward"), ("_smoothed", "smoothed")):
                ev = evaluate(ds, ref["t"], ref["lat"], ref["lon"], ref["alt"], np.asarray(ds.attrs["lever_arm_b"]),
                              res.outages, suf, ref["q"] == 1)
                a |= {f"eval_{name}_{k}": v for k, v in ev.summary.items()}
            used, med = satellites_used(ds)
            if not outages:
                print(f"{systems:4s} all GNSS: {len(used)} satellites ({' '.join(used)}), median {med:.0f} per epoch; "
                      f"forward H/V RMS {a['eval_forward_horizontal_rms_m']:.2f} / {a['eval_forward_vertical_rms_m']:.2f} m, "
                      f"smoothed {a['eval_smoothed_horizontal_rms_m']:.2f} / {a['eval_smoothed_vertical_rms_m']:.2f} m")
            else:
                print(f"{systems:4s} outages : end-of-outage horizontal RMS forward "
                      f"{a['eval_forward_outage_end_horizontal_rms_m']:.2f} m (max "
                      f"{a['eval_forward_outage_end_horizontal_max_m']:.2f}), smoothed "
                      f"{a['eval_smoothed_outage_end_horizontal_rms_m']:.2f} m; drift over the outages forward "
                      f"{a['eval_forward_outage_drift_horizontal_rms_m']:.2f} m RMS")


def observation_table(systems: str = "GEC"):
    """The walk's raw epochs as a user's observation table: one row per satellite and epoch with
    the pseudorange, range rate and satellite state at transmission (the layout of
    navsofe.io.observation_table), computed here from the decoded ephemerides."""
    import pandas as pd

    from navsofe.gpstime import gps_seconds_to_datetime64
    from navsofe.ins.settings import GnssSettings
    from navsofe.ins.tight import TightInput
    from navsofe.io.ubx import read_ubx

    log = read_ubx(config_table(load_config("walk-tc"), "gnss").file("ubx", search_parents=True))
    inp = TightInput.from_observations(log.rawx, log.navigation, GnssSettings(systems=systems))
    rows = [dict(time=str(gps_seconds_to_datetime64(ep.t)), system=s[0], prn=int(s[1:]), pseudorange=ep.pr[i],
                 range_rate=ep.rr[i], sat_x=ep.pos_s[i, 0], sat_y=ep.pos_s[i, 1], sat_z=ep.pos_s[i, 2],
                 sat_vx=ep.vel_s[i, 0], sat_vy=ep.vel_s[i, 1], sat_vz=ep.vel_s[i, 2], sat_clock=ep.clk_s[i],
                 sat_clock_rate=ep.clkr_s[i]) for ep in inp.epochs for i, s in enumerate(ep.svs)]
    return pd.DataFrame(rows)


def from_table() -> None:
    """walk-tc-gec again, its GNSS input an observation table given as a DataFrame."""
    import navsofe

    df = observation_table()
    cfg = load_config("walk-tc-gec")
    del cfg["gnss"]["ubx"]
    cfg["observations"] = {}
    run = navsofe.process(cfg, observations=df, outages=False)
    f, s = run.evaluation["forward"].summary, run.evaluation["smoothed"].summary
    print(f"GEC  from an observation table ({len(df)} rows): forward H/V RMS {f['horizontal_rms_m']:.2f} / "
          f"{f['vertical_rms_m']:.2f} m, smoothed {s['horizontal_rms_m']:.2f} / {s['vertical_rms_m']:.2f} m")


if __name__ == "__main__":
    if "--table" in sys.argv[1:]:
        from_table()
    else:
        main()
