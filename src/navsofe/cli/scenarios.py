"""``navsofe scenarios``: list the shipped scenarios."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenarios", help="list the shipped scenarios")
    p.add_argument("--path", action="store_true", help="print the scenario files' paths too")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from navsofe.scenarios.catalog import library_dir, list_scenarios

    items = list_scenarios()
    width = max((len(n) for n, _ in items), default=4)
    for name, desc in items:
        line = f"{name:<{width}}  {desc}"
        if args.path:
            line += f"  [{library_dir() / (name + '.toml')}]"
        print(line)
    return 0
