"""The names a planner is chosen by (its algorithm, its fitness variant) and the paper
harness's experiments; the step limit of a planned run.

They are what the CLI's options take and what recordings and ``results.csv`` hold, so they
are :class:`~enum.StrEnum` members: equal to (and printed, hashed and JSON-encoded as)
their strings. No numpy or numba here: the CLI imports this module to build its options.
"""

from __future__ import annotations

from enum import StrEnum


class Algorithm(StrEnum):
    """What chooses each robot's next move."""

    IPSO_IGSA = "ipso-igsa"  # the paper's hybrid of improved PSO and improved GSA
    IPSO = "ipso"  # the hybrid's PSO half alone (C4 = 0)
    IGSA = "igsa"  # the hybrid's GSA half alone (C3 = 0)
    PSO = "pso"  # Shi & Eberhart's classic PSO (a reference)
    GSA = "gsa"  # Rashedi et al.'s GSA (a reference)
    STRAIGHT = "straight"  # no optimiser: head for the goal (planner.hil.factory)
    ORCA = "orca"  # no optimiser: RVO2's ORCA, a baseline (planner.orca; sweeps only)


OPTIMISERS = (Algorithm.IPSO_IGSA, Algorithm.IPSO, Algorithm.IGSA, Algorithm.PSO, Algorithm.GSA)
PAPER_ALGORITHMS = (Algorithm.IPSO_IGSA, Algorithm.IPSO, Algorithm.IGSA)  # the paper compares
DRIVE_ALGORITHMS = (*PAPER_ALGORITHMS, Algorithm.STRAIGHT)  # khsim drive, run --planner


# The most planning steps a run takes: khsim paper's runs, sweeps (ORCA: seconds, one step
# each) and the HIL executive (khsim drive, run --planner; --max-steps changes it there).
MAX_STEPS = 400


class Variant(StrEnum):
    """The fitness's goal term."""

    PAPER = "paper"  # straight-line distance to the goal, as published
    GEODESIC = "geodesic"  # cost-to-go on the visibility graph (exact shortest distance)


class Coordination(StrEnum):
    """How robots of one step resolve each other (``PlannerConfig.coordination``)."""

    RULES = "rules"  # one batch, pairwise repair, the deadlock rules (yield, sub-goals)
    RESERVE = "reserve"  # fixed priorities, planned in order, reservations along paths
    SPACETIME = "spacetime"  # whole trajectories planned in space and time, waiting first


def default_coordination(variant: str) -> Coordination:
    """The coordination a planner of ``variant`` gets unless told otherwise: ``spacetime``
    for ``geodesic`` (shorter paths, at least as safe over serial: docs/planner.md), the
    paper's deadlock rules for ``paper``, so that the reproduction stays one."""
    return Coordination.RULES if Variant(variant) is Variant.PAPER else Coordination.SPACETIME


class RankOrder(StrEnum):
    """Which robots ``reserve`` ranks first (``PlannerConfig.reserve_order``)."""

    LONGEST = "longest"  # the longest shortest path first: the run's length is never delayed
    SHORTEST = "shortest"  # the shortest first: short paths, which weigh most in ratios, run free


class Experiment(StrEnum):
    """The paper harness's experiments (``khsim paper --experiments``; planner.paper)."""

    TABLE1 = "table1"  # the paper's map, every variant x algorithm: Tables 3-5, Figs. 14-15
    ROBOTS = "robots"  # the same map with 1-10 robots: Table 6, Fig. 13
    CLUTTER = "clutter"  # random clutter maps, IPSO-IGSA: Table 8
