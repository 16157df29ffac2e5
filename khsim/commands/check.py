"""``khsim check FILE...``: validate scenario files (or built-in names).

Prints ``FILE: ok (N obstacles, M robots)`` for each valid one; the first invalid one
stops with ``khsim: error: FILE: field: reason`` and exit status 2.
"""

from __future__ import annotations

import argparse

from khsim.scenario import load_scenario

HELP = "validate scenario files: FILE: ok, or FILE: field: reason and exit 2"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scenarios", nargs="+", metavar="SCENARIO", help="a .toml file or a built-in name"
    )


def main(args: argparse.Namespace) -> int:
    for source in args.scenarios:
        s = load_scenario(source)  # raises ScenarioError -> "khsim: error: ..." and exit 2
        print(f"{source}: ok ({len(s.obstacles)} obstacles, {len(s.robots)} robots)")
    return 0
