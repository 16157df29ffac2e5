"""The planner options shared by ``khsim drive`` and ``khsim run --planner``."""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum
from typing import Any

from khsim.base import argtypes
from planner.names import DRIVE_ALGORITHMS, Algorithm, Coordination, Variant


def names(members: Iterable[StrEnum]) -> list[str]:
    """``choices=`` for argparse: the plain strings (its errors print them with repr)."""
    return [m.value for m in members]


def add_planner_arguments(parser: Any, flag: str = "--algorithm") -> None:
    """The planner options shared by ``drive`` and ``run --planner``."""
    if flag == "--algorithm":
        parser.add_argument(
            "--algorithm",
            choices=names(DRIVE_ALGORITHMS),
            default=Algorithm.IPSO_IGSA.value,
            help="optimiser of the step planner (default ipso-igsa); straight: head for "
            "the goal ignoring everything (link bring-up, bumper tests)",
        )
        parser.add_argument(
            "--seed", type=argtypes.seed, default=0, help="planner seed, %(type)s (default 0)"
        )
    parser.add_argument(
        "--variant",
        choices=names(Variant),
        default=Variant.GEODESIC.value,
        help="fitness variant: geodesic (cost-to-go on the visibility graph) or paper "
        "(straight-line goal term, as published); default geodesic",
    )
    parser.add_argument(
        "--coordination",
        choices=names(Coordination),
        default=None,
        help="how robots resolve each other: spacetime (whole trajectories in space and "
        "time, waiting first), rules (one batch, yields) or reserve (fixed priorities, "
        "reservations along the shortest paths); default spacetime with the geodesic "
        "variant, rules with paper",
    )
    parser.add_argument(
        "--max-steps",
        type=argtypes.planner_steps,
        default=None,
        help="planning step limit, %(type)s",
    )
    parser.add_argument(
        "--step-mm",
        type=argtypes.step_mm,
        default=None,
        help="planner step length, %(type)s (default: the planner's table default)",
    )
