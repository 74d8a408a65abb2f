"""Robustness study: single versus double precision, U-D versus conventional versus Joseph.

For ``ln93-static-nav`` (alignment, then 10 h unaided) and ``gps-ins-static`` (115 states,
alignment, then 30 min of GPS updates), covariance mode, matched filter, four forms of the
filter's covariance in float64 and float32:

* ``U-D carried``: U-D factors carried through the run (path ``ud-carried``; in float32 the
  scaled factors of :mod:`navsofe.estimation.scaled_ud`), Bierman updates (seed §2.7.2);
* ``U-D re-formed``: P factored at each update epoch and re-formed (the seed's MSOFE procedure,
  path ``event-loop``, ``update = "ud"``);
* ``conventional``: P in covariance form, P+ = P - u u^T / s (seed eq 2.33; path
  ``covariance-form``, ``update = "joseph"``, what the Joseph form reduces to for the optimal gain);
* ``Joseph``: the Joseph form on the event loop (path ``event-loop``, ``update = "joseph"``).

Per run: the form the run ended in, the smallest eigenvalue of the final P and of its
correlation matrix (P scaled to unit diagonal: dimensionless, negative = not positive
definite), the count of non-positive innovation variances, NaN sigmas, and the worst sigma
difference from the float64 U-D reference over every output and every state whose sigma is
significant there (above 1e-6 of that state's largest sigma and above 1e-20 SI).

Run: ``python benchmarks/float32_robustness.py [--scenarios NAME ...]``; prints a Markdown table
(the one in docs/engine.md). The conclusions are held in reduced form by
tests/estimation/test_float32_robustness.py.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import navsofe
from navsofe.estimation.covariance import run_covariance

VARIANTS = [("U-D carried", "ud", "ud-carried"), ("U-D re-formed", "ud", "event-loop"),
            ("conventional", "joseph", "covariance-form"), ("Joseph", "joseph", "event-loop")]


def significant(ref: np.ndarray) -> np.ndarray:
    """Outputs x states where the reference sigma is significant (see the module docstring)."""
    peak = ref.max(axis=0, keepdims=True)
    return (ref > 1e-6 * peak) & (ref > 1e-20)


def worst_sigma_difference(sig: np.ndarray, ref: np.ndarray) -> float:
    """max |sigma - sigma_ref| / sigma_ref over the significant reference sigmas (inf if NaN)."""
    ok = significant(ref)
    if np.isnan(sig[ok]).any():
        return float("inf")
    return float(np.max(np.abs(sig[ok] - ref[ok]) / ref[ok]))


def eig_summary(P: np.ndarray) -> tuple[float, float]:
    """(smallest eigenvalue of P, smallest eigenvalue of its correlation matrix)."""
    P = 0.5 * (P + P.T)
    d = np.sqrt(np.clip(np.diagonal(P), 0, None))
    keep = d > 0
    C = P[np.ix_(keep, keep)] / np.outer(d[keep], d[keep])
    return float(np.linalg.eigvalsh(P)[0]), float(np.linalg.eigvalsh(C)[0])


def study(name: str) -> list[dict]:
    """Every variant of ``name`` in both precisions, with its figures."""
    sc = navsofe.load_scenario(name)
    rows, ref = [], None
    for dtype in (np.float64, np.float32):
        for label, update, path in VARIANTS:
            sc.filter.dtype, sc.filter.update, sc.filter.path = dtype, update, path
            t = time.perf_counter()
            res = run_covariance(sc.problem())
            el = time.perf_counter() - t
            sig = res.sigma_filter
            if ref is None:
                ref = sig
            lam, lam_c = eig_summary(res.final["p_filter"])
            rows.append({"scenario": name, "precision": np.dtype(dtype).name, "form": label,
                         "ended": res.form or "", "lam_min": lam, "lam_corr": lam_c,
                         "nonpos": res.nonpositive_innovations, "nan": int(np.isnan(sig).sum()),
                         "worst": worst_sigma_difference(sig, ref), "time": el})
    return rows


def table(rows: list[dict]) -> str:
    out = ["| scenario | precision | form | smallest eigenvalue of P | of its correlation matrix | "
           "non-positive h P h^T + r | NaN sigmas | worst sigma difference from float64 U-D | ran as | time [s] |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['scenario']} | {r['precision']} | {r['form']} | {r['lam_min']:.3g} | {r['lam_corr']:.3g} | "
                   f"{r['nonpos']} | {r['nan']} | {r['worst']:.2g} | {r['ended']} | {r['time']:.1f} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["ln93-static-nav", "gps-ins-static"])
    args = ap.parse_args()
    rows = [r for name in args.scenarios for r in study(name)]
    print(table(rows))


if __name__ == "__main__":
    main()
