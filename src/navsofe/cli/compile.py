"""``navsofe compile``: compile the numba kernels now (normally done at install or in the background)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compile", help="compile the numba kernels into numba's cache (once per install)",
                       description="Call every compiled kernel once so that later runs load it from numba's on-disk "
                                   "cache instead of compiling it (navsofe.kernels).")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from navsofe.kernels import warm_up

    rep = warm_up(verbose=True)
    print(f"navsofe kernels ready in {rep['seconds']:.1f} s ({len(rep['compiled'])} kernel types compiled, the "
          f"others loaded from numba's cache); stamp {rep['stamp']}")
    return 0
