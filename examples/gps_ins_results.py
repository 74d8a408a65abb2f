"""The numbers of docs/gps-ins.md: results table and the thesis's observability observations.

Run: ``.venv/bin/python examples/gps_ins_results.py [--tuning]`` (covariance analyses of the shipped
gps-ins-* scenarios; about two minutes on the 2-core dev box, most of it the two 2-hour fighter runs).
Prints Markdown tables.
"""

from __future__ import annotations

import tomllib

import numpy as np

import navsofe
from navsofe.frames import DCM_LITTON_FROM_GPS
from navsofe.scenarios.loader import build_scenario, resolve_scenario_path

FT = 0.3048
POS = ("lat_error", "lon_error", "alt_error")
VEL = ("vel_east_error", "vel_north_error", "vel_up_error")


def load(name: str, **gps_options):
    """A shipped scenario, optionally with changed options of its gps model."""
    if not gps_options:
        return navsofe.load_scenario(name)
    path = resolve_scenario_path(name)
    with open(path, "rb") as fh:
        spec = tomllib.load(fh)
    for m in spec["truth"]["models"]:
        if m["model"] == "gps":
            m.setdefault("options", {}).update(gps_options)
    return build_scenario(spec, str(path))


def sigmas(ds, t: float) -> list[float]:
    at = ds.sel(time=t, method="nearest")
    return [float(at[f"sigma_{n}"]) for n in POS + VEL]


def sat_los(sc, ds, t: float) -> list[tuple[int, int, float, float]]:
    """(channel, PRN, sigma along the line of sight, rms sigma across it) [ft] at the end."""
    gps = sc.truth.dynamics.parts[1]
    P = ds["restart_p_filter"].values
    names = list(ds["state"].values)
    r, _ = gps.nominal.ecef(t)
    sats = gps.channel_satellites(t)
    s, _ = gps.satellites(t, sats, r)
    out = []
    for k in range(gps.n_channels):
        idx = [names.index(f"gps.ch{k + 1}.sat_{a}") for a in "xyz"]
        B = P[np.ix_(idx, idx)]
        u = DCM_LITTON_FROM_GPS @ ((s[k] - r) / np.linalg.norm(s[k] - r))
        along = float(u @ B @ u)
        across = (float(np.trace(B)) - along) / 2.0
        out.append((k + 1, int(gps.channel_prns(t)[k]), np.sqrt(along) / FT, np.sqrt(across) / FT))
    return out


def last_change(sc, ch: int, t_end: float) -> float:
    gps = sc.truth.dynamics.parts[1]
    times = [t for t in gps.reset_times() if t <= t_end and gps.changed[gps._grid_index(t), ch - 1]]
    return max(times, default=0.0)


def tuning_table() -> None:
    """The §5.2.1 tunings as FILTER changes against the untuned truth: filter-computed and true σ."""
    print("| filter tuning (truth: gps-ins-static) | scenario | lat filter / true | lon filter / true "
          "| v_E filter / true | v_N filter / true |")
    print("|---|---|---|---|---|---|")
    for label, name in (("untuned (matched)", "gps-ins-static"),
                        ("atmosphere τ 100 s", "gps-ins-static-filter-atm100"),
                        ("atmosphere τ 50 s, Q 0.03 ft²/s, R_PR 250 ft²", "gps-ins-static-filter-atm50")):
        at = navsofe.run(name, mode="covariance", progress=False).sel(time=2280.0)
        cells = [f"{float(at[f'sigma_filter_{n}']):.3g} / {float(at[f'sigma_{n}']):.3g}"
                 for n in ("lat_error", "lon_error", "vel_east_error", "vel_north_error")]
        print(f"| {label} | `{name}` | " + " | ".join(cells) + " |")


def main() -> None:
    import sys

    if "--tuning" in sys.argv:
        tuning_table()
        return
    rows = [
        ("INS alone (baro only)", "gps-ins-static-ins-only"),
        ("GPS/INS", "gps-ins-static"),
        ("atmosphere τ 100 s", "gps-ins-static-atm100"),
        ("atmosphere τ 50 s, Q 0.03 ft²/s, R_PR 250 ft²", "gps-ins-static-atm50"),
        ("bias + drift per satellite", "gps-ins-static-biasdrift"),
    ]
    print("| case | scenario | t [s] | lat | lon | alt [ft] | v_E | v_N | v_U [ft/s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    results = {}
    for label, name in rows:
        ds = navsofe.run(name, mode="covariance", progress=False)
        results[name] = ds
        for t, when in ((480.0, "end of alignment"), (2280.0, "after 30 min")):
            v = sigmas(ds, t)
            print(f"| {label}, {when} | `{name}` | {t:.0f} | " + " | ".join(
                f"{x:.3g}" for x in v) + " |")
    print()
    tuning_table()
    fighter = navsofe.run("gps-ins-fighter", mode="covariance", progress=False)
    for t, when in ((480.0, "end of alignment"), (2280.0, "30 min of flight"), (7680.0, "end of flight")):
        v = sigmas(fighter, t)
        print(f"| GPS/INS fighter, {when} | `gps-ins-fighter` | {t:.0f} | " + " | ".join(
            f"{x:.3g}" for x in v) + " |")

    print("\nCode loop (prior sigma 0.5 ft): filter sigma at the end [ft]")
    for name, ds in (("gps-ins-static", results["gps-ins-static"]), ("gps-ins-fighter", fighter)):
        tend = float(ds["time"].values[-1])
        vals = [float(ds["sigma_filter"].sel(state=f"gps.ch{k}.code", time=tend)) / FT for k in range(1, 5)]
        print(f"- {name}: " + ", ".join(f"ch{k + 1} {v:.4f}" for k, v in enumerate(vals)))
    nav = results["gps-ins-static"]
    res = nav["residual_sigma"].values
    typ = nav["update_type"].values
    print(f"- pseudorange residual sigma (static, last): {res[typ == 'pseudorange'][-1] / FT:.1f} ft "
          f"(R^1/2 = {np.sqrt(1026):.1f} ft)")

    print("\nSatellite-position errors (prior 5 ft per axis): sigma along / across the line of sight [ft]")
    print("| case | channel | PRN | tracked since [s] | along LOS | across LOS |")
    print("|---|---|---|---|---|---|")
    cases = [
        ("static, satellites frozen (the seed's simulation)", load("gps-ins-static", frozen_satellites=True)),
        ("static, moving satellites", navsofe.load_scenario("gps-ins-static")),
        ("fighter flight, satellites frozen (aircraft motion only)", load("gps-ins-fighter", frozen_satellites=True)),
        ("fighter flight, moving satellites", navsofe.load_scenario("gps-ins-fighter")),
    ]
    for label, sc in cases:
        moving = not sc.truth.dynamics.parts[1].frozen_satellites
        ds = fighter if sc.name == "gps-ins-fighter" and moving else navsofe.run(sc, mode="covariance", progress=False)
        tend = float(ds["time"].values[-1])
        for ch, prn, along, across in sat_los(sc, ds, tend):
            since = max(last_change(sc, ch, tend), 490.0)
            print(f"| {label} | {ch} | {prn} | {since:.0f} | {along:.2f} | {across:.2f} |")


if __name__ == "__main__":
    main()
