"""``navsofe report FILE.nc [FILE2.nc ...] --out report.html``: one self-contained HTML study report."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="write one self-contained HTML report of results, sweep and budget files",
                       description="One HTML page (plots embedded, no network needed): provenance, the scenario "
                                   "text, the summary tables, budget tables and sandpiles, sweep plots, sigma plots.")
    p.add_argument("files", nargs="+", type=Path, help="navsofe netCDF files (run, sweep or budget)")
    p.add_argument("--out", type=Path, required=True, help="the HTML file to write")
    p.add_argument("--title", help="the page title (default: names the files)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from navsofe.plotting.report import build_report

    out = build_report(args.files, args.out, args.title)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB, {len(args.files)} files)")
    return 0
