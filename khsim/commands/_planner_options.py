"""The planner options shared by ``khsim drive`` and ``khsim run --planner``."""

from __future__ import annotations

from typing import Any

from khsim import argtypes

ALGORITHMS = ("ipso-igsa", "ipso", "igsa", "straight")
VARIANTS = ("geodesic", "paper")


def add_planner_arguments(parser: Any, flag: str = "--algorithm") -> None:
    """The planner options shared by ``drive`` and ``run --planner``."""
    if flag == "--algorithm":
        parser.add_argument(
            "--algorithm",
            choices=ALGORITHMS,
            default="ipso-igsa",
            help="optimiser of the step planner (default ipso-igsa); straight: head for "
            "the goal ignoring everything (link bring-up, bumper tests)",
        )
        parser.add_argument(
            "--seed", type=argtypes.seed, default=0, help="planner seed (default 0)"
        )
    parser.add_argument(
        "--variant",
        choices=VARIANTS,
        default="geodesic",
        help="fitness variant: geodesic (cost-to-go on the visibility graph) or paper "
        "(straight-line goal term, as published); default geodesic",
    )
    parser.add_argument(
        "--max-steps", type=argtypes.positive_int, default=None, help="planning step limit"
    )
    parser.add_argument(
        "--step-mm",
        type=float,
        default=None,
        help="planner step length, mm (default: the planner's table default)",
    )
