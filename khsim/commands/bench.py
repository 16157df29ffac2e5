"""``khsim bench WHAT``: benchmarks, each printing ratios against a baseline measured in the
same run. Each benchmark lives in ``khsim/benchmarks/<what>.py`` with ``HELP``,
``add_arguments(parser)`` and ``main(args) -> int``."""

from __future__ import annotations

import argparse
import importlib
import pkgutil

from khsim import benchmarks

HELP = "run a benchmark (sim, serial, render, planner)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bench", metavar="WHAT", required=True)
    for info in sorted(pkgutil.iter_modules(benchmarks.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"khsim.benchmarks.{info.name}")
        p = sub.add_parser(info.name, help=module.HELP, description=module.HELP)
        p.add_argument("--json", action="store_true", help="one JSON object per line")
        module.add_arguments(p)
        p.set_defaults(_bench_main=module.main)


def main(args: argparse.Namespace) -> int:
    return int(args._bench_main(args) or 0)
