"""The walk, tightly coupled, with each set of decodable constellations (docs/real-data.md).

Runs the shipped ``walk-tc`` configuration with ``[gnss] constellations`` = G, GE, GC and GEC
(GPS LNAV, Galileo I/NAV and BeiDou D1 ephemerides decoded from the u-blox RXM-SFRBX; one
receiver clock plus an inter-system bias state per further system, navsofe.ins.tight), once
with all raw GNSS and once with the configuration's two 15-s outages, and prints the
satellites used and the errors against the RTK-fixed reference epochs.

    python examples/walk_tc_multignss.py
"""

from __future__ import annotations

import numpy as np

from navsofe.analysis.evaluation import evaluate
from navsofe.scenarios.processing import load_config, run_process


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


if __name__ == "__main__":
    main()
