"""The numbers of docs/seed-reproduction.md: the seed's own runs (Hirning 1990, §4.3, §4.4.3,
§5.2) from the shipped seed-* scenarios, beside every quantitative statement of the thesis.

    .venv/bin/python examples/seed_reproduction.py            # all (about 3 min on the 2-core VM)
    .venv/bin/python examples/seed_reproduction.py --only 4.3 # one section: 4.3, 4.4.3, quant, 5.2

Each line prints a statement's key, navsofe's number and the scenario/command that produced it.
"""

from __future__ import annotations

import argparse

import numpy as np

import navsofe

FT = 0.3048


def _p(key: str, text: str) -> None:
    print(f"{key:28s} {text}")


def section_43() -> None:
    ds = navsofe.run("seed-4.3-gps-alone", progress=False)
    t = ds["time"].values
    names = [str(s) for s in ds["state"].values]
    var = (ds["sigma_filter"].values / FT) ** 2
    col = {n: var[:, names.index(n)] for n in names}
    b, d = np.sqrt(col["gps.clock_bias"]), col["gps.clock_drift"]
    _p("4.3 drift variance", f"{d.min():.6g} .. {d.max():.6g} ft^2/s^2 over the hour")
    i1, i2 = np.searchsorted(t, 1800.0), len(t) - 1
    _p("4.3 bias slope", f"sigma_b(3600 s) = {b[-1]:.5g} ft; slope 1800-3600 s = {(b[i2] - b[i1]) / (t[i2] - t[i1]):.5g} ft/s")
    atm, code = col["gps.ch1.atm"], col["gps.ch1.code"]
    k500 = np.searchsorted(t, 500.0)
    _p("4.3 atm transient", f"P(0) = {atm[0]:.4g}, P(500 s) = {atm[k500]:.4f}, P(1000 s) = {atm[2 * k500]:.4f}, P(3600 s) = {atm[-1]:.6f} ft^2")
    _p("4.3 code transient", f"P(0) = {code[0]:.4g}, P(10 s) - 0.25 = {code[1] - 0.25:.3g} ft^2")
    sat = np.array([col[f"gps.ch1.sat_{a}"] for a in "xyz"])
    _p("4.3 satellite variances", f"{sat.min():.6g} .. {sat.max():.6g} ft^2")
    per = ("atm", "code", "sat_x", "sat_y", "sat_z")
    spread = max(np.abs(col[f"gps.ch{k}.{s}"] - col[f"gps.ch1.{s}"]).max() for k in range(2, 5) for s in per)
    _p("4.3 channels identical", f"max difference between channels {spread:.3g} ft^2")


def _nav(ds, t0: float = 480.0):
    return ds["time"].values > t0


def _residuals(ds, kind: str, t_min: float = 0.0):
    ty = ds["update_type"].values.astype(str)
    sel = (ty == kind) & (ds["update_time"].values > t_min)
    return (sel, ds["residual_mean"].values[sel], ds["residual_sigma"].values[sel],
            ds["update_component"].values.astype(str)[sel])


def _multiple(r_ft: np.ndarray) -> int:
    """The largest power of two (ft) every value is a multiple of."""
    step = 1
    while step < 2**12 and np.allclose(r_ft / (2 * step), np.round(r_ft / (2 * step)), atol=1e-6, rtol=0):
        step *= 2
    return step if np.allclose(r_ft / step, np.round(r_ft / step), atol=1e-6, rtol=0) else 0


def section_443() -> None:
    mc = navsofe.run("seed-4.4.3-static", progress=False)
    cov = navsofe.run("seed-4.4.3-static", mode="covariance", progress=False)
    t = mc["time"].values
    nav = _nav(mc)
    rej = {k: int(mc["rejected"].values[mc["update_type"].values.astype(str) == k].sum()) for k in ("pseudorange", "delta_range", "baro")}
    n = {k: int((mc["update_type"].values.astype(str) == k).sum()) for k in rej}
    _p("4.4.3 discarded", f"rejected at 10 sigma: {rej} of {n}")
    sel, r, s, comp = _residuals(mc, "pseudorange", 490.0)
    x = r / s
    _p("4.4.3 PR residuals", f"mean r/sigma {x.mean():+.3f}, max |r|/sigma {np.abs(x).max():.2f}, rms r {np.sqrt(np.mean(r**2)) / FT:.1f} ft, sigma {np.median(s) / FT:.1f} ft (after the first epoch)")
    _, rall, _, call = _residuals(mc, "pseudorange")
    steps = {str(c): _multiple(rall[call == c] / FT) for c in sorted(set(call))}
    _p("4.4.3 PR quantisation", f"every residual a multiple of (ft): {steps}")
    sel, r, s, comp = _residuals(mc, "delta_range", 490.0)
    per = {str(c): round(float(np.mean(r[comp == c] / s[comp == c])), 3) for c in sorted(set(comp))}
    _p("4.4.3 DR residuals", f"mean r/sigma per channel {per}, max |r|/sigma {np.abs(r / s).max():.2f}")
    for v in ("lon_error", "lat_error", "alt_error", "vel_east_error", "vel_north_error", "vel_up_error"):
        e = mc[f"mean_{v}"].values[nav]
        sf = mc[f"sigma_filter_{v}"].values[nav]
        _p(f"4.4.3 {v}", f"max |e| {np.abs(e).max():.3g}, mean {e.mean():+.3g} ({e.mean() / sf.mean():+.2f} sigma), mean sigma {sf.mean():.3g} [ft, ft/s]")
    a = mc["mean_alt_error"].values[nav]
    _p("4.4.3 alt oscillation", f"lag-1 autocorrelation of the 10-s altitude errors {np.corrcoef(a[:-1], a[1:])[0, 1]:+.2f}")
    slat = cov["sigma_filter_lat_error"].values
    tc = cov["time"].values
    final = slat[-1]
    settled = tc[np.nonzero(np.abs(slat - final) > 0.1 * final)[0][-1] + 1]
    _p("4.4.3 lat settling", f"filter sigma_lat {slat[tc == 480][0]:.2f} ft at 480 s, within 10 % of its final {final:.2f} ft from {settled:.0f} s ({(settled - 480) / 60:.1f} min into navigation)")
    lat = mc["mean_lat_error"].values
    lat_nav = lat[nav]
    first_half = np.abs(lat_nav[: len(lat_nav) // 3]).max()
    _p("4.4.3 lat single run", f"|lat error| at 480 s {abs(lat[t == 480][0]):.1f} ft; max over the first 10 min {first_half:.1f} ft, over the last 20 min {np.abs(lat_nav[len(lat_nav) // 3:]).max():.1f} ft")
    names = [str(x) for x in mc["state"].values]

    def err(name):
        return mc["error_mean"].values[:, names.index(name)]

    def sig(name):
        return mc["sigma_filter"].values[:, names.index(name)]

    code_sig = [sig(f"gps.ch{k}.code")[-1] / FT for k in range(1, 5)]
    code_err = np.sqrt(np.mean(np.concatenate([err(f"gps.ch{k}.code")[nav] for k in range(1, 5)]) ** 2)) / FT
    _p("4.4.3 code loop", f"filter sigma at the end {min(code_sig):.5f}-{max(code_sig):.5f} ft; rms estimation error {code_err:.3f} ft (prior 0.5 ft)")
    atm = err("gps.ch1.atm")[nav] / FT
    _p("4.4.3 atmosphere", f"ch1 estimation error mean {atm.mean():+.3f} ft, std {atm.std():.3f} ft, filter sigma {sig('gps.ch1.atm')[-1] / FT:.3f} ft")
    for k in range(1, 5):
        e0 = np.array([err(f"gps.ch{k}.sat_{a}")[t == 480][0] for a in "xyz"]) / FT
        e1 = np.array([err(f"gps.ch{k}.sat_{a}")[-1] for a in "xyz"]) / FT
        sd = np.array([err(f"gps.ch{k}.sat_{a}")[nav].std() for a in "xyz"]) / FT
        _p(f"4.4.3 sat errors ch{k}", f"X_l Y_l Z_l at 480 s {np.round(e0, 2)}, at the end {np.round(e1, 2)}, std over navigation {np.round(sd, 2)} ft")
    cb = err("gps.clock_bias") / FT
    i490 = np.searchsorted(t, 490.0)
    _p("4.4.3 clock", f"|clock-bias error| at 480 s {abs(cb[t == 480][0]):.3g} ft, at 490 s {abs(cb[i490]):.3g} ft, max after 500 s {np.abs(cb[t >= 500]).max():.3g} ft")


def section_quant() -> None:
    """Quantisation: the shipped float32, a 4-ft step, none; the nominal filter (one gain
    sequence, so the three runs see the same noise and gains and differ only by the rounding)."""
    out = {}
    for q in ("float32", 4 * FT, None):
        sc = navsofe.load_scenario("seed-4.4.3-static")
        sc.filter.linearization = "nominal"
        sc.truth.measurement("pseudorange").quantization = q
        out[q] = navsofe.run(sc, progress=False)
    ref = out[None]
    sel, r0, s0, _ = _residuals(ref, "pseudorange", 490.0)
    for q in ("float32", 4 * FT):
        sel, r, s, comp = _residuals(out[q], "pseudorange", 490.0)
        d = (r - r0) / FT
        _, rall, _, call = _residuals(out[q], "pseudorange")
        steps = sorted({_multiple(rall[call == c] / FT) for c in set(call)})
        dlat = np.abs(out[q]["mean_lat_error"].values - ref["mean_lat_error"].values).max()
        dlon = np.abs(out[q]["mean_lon_error"].values - ref["mean_lon_error"].values).max()
        _p(f"quant {q if isinstance(q, str) else '4 ft'}",
           f"multiples of {steps} ft; residual change rms {np.sqrt(np.mean(d**2)):.2f} ft (two uniform roundings of the step: sqrt(q^2/6)); "
           f"rms residual {np.sqrt(np.mean(r**2)) / FT:.2f} vs {np.sqrt(np.mean(r0**2)) / FT:.2f} ft; max position change lat {dlat:.2f} lon {dlon:.2f} ft")


def section_52() -> None:
    for name in ("seed-5.2-first-attempt", "seed-5.2-biasdrift", "seed-5.2-atm100", "seed-5.2-atm50"):
        cov = navsofe.run(name, mode="covariance", progress=False)
        mc = navsofe.run(name, progress=False)
        t = cov["time"].values
        ty = mc["update_type"].values.astype(str)
        pr = ty == "pseudorange"
        sel, r, s, comp = _residuals(mc, "pseudorange", 500.0)  # after the first two epochs (clock)
        half = mc["update_time"].values[sel] > 0.5 * (mc["update_time"].values[sel].min() + t[-1])
        rt = np.median(cov["residual_sigma_true"].values[cov["update_type"].values.astype(str) == "pseudorange"]) / FT
        rf = np.median(cov["residual_sigma"].values[cov["update_type"].values.astype(str) == "pseudorange"]) / FT
        _p(name, f"rejected {int(mc['rejected'].values[pr].sum())} of {int(pr.sum())} pseudoranges; residual sigma true {rt:.0f} ft, filter {rf:.0f} ft")
        _p(name + " run", f"max |r| {np.abs(r).max() / FT:.0f} ft, rms first/second half {np.sqrt(np.mean(r[~half]**2)) / FT:.0f}/{np.sqrt(np.mean(r[half]**2)) / FT:.0f} ft")
        for v in ("lat_error", "lon_error"):
            st, sf = cov[f"sigma_{v}"].values, cov[f"sigma_filter_{v}"].values
            e = mc[f"mean_{v}"].values
            _p(name + f" {v}", f"true sigma {st[t == 480][0]:.1f} -> {st[-1]:.1f} ft, filter sigma {sf[-1]:.1f} ft; the run {e[-1]:+.1f} ft at the end")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("4.3", "4.4.3", "quant", "5.2"))
    a = ap.parse_args()
    for key, fn in (("4.3", section_43), ("4.4.3", section_443), ("quant", section_quant), ("5.2", section_52)):
        if a.only in (None, key):
            fn()


if __name__ == "__main__":
    main()
