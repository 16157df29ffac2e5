"""What the executive drives with, built from a scenario: the start poses and the step
planner (the swarm :class:`planner.step_planner.StepPlanner` behind an adapter, or the
trivial :class:`StraightLinePlanner`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from khsim.base.body import BODY_RADIUS_MM
from planner.hil.executive import ExecutiveError, StepPlannerLike
from planner.names import Algorithm, Variant


def scenario_starts(scenario: Any) -> list[tuple[float, float, float]]:
    """The scenario's start poses as odometry origins (mm, mm, rad)."""
    return scenario.start_poses()


class StraightLinePlanner:
    """The trivial planner: every robot heads straight for its goal, ``step_mm`` at a time.

    It knows no obstacles and no teammates. For bringing up a link or a real robot, and
    for testing the IR safety stop (it drives robots at whatever is in their way).
    """

    def __init__(
        self, goals: Sequence[tuple[float, float]], step_mm: float = 80.0, tolerance_mm: float = 5.0
    ) -> None:
        self.goals = np.asarray(goals, dtype=float).reshape(-1, 2)
        self.step_mm = float(step_mm)
        self.tolerance_mm = float(tolerance_mm)

    def at_goal(self, positions: NDArray[np.float64]) -> NDArray[np.bool_]:
        return np.hypot(*(np.asarray(positions) - self.goals).T) <= self.tolerance_mm

    def set_goal(self, i: int, goal: tuple[float, float]) -> None:
        """Robot ``i`` heads for ``goal`` from the next step on."""
        self.goals[i] = goal

    def current_goals(self) -> list[tuple[float, float]]:
        """The goals in force now (after any ``set_goal``)."""
        return [(float(x), float(y)) for x, y in self.goals]

    def next_waypoints(self, positions: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.asarray(positions, dtype=float)
        d = self.goals - p
        dist = np.hypot(*d.T)[:, None]
        ahead = p + d / np.maximum(dist, 1e-9) * self.step_mm
        return np.where(dist <= self.step_mm, self.goals, ahead)


PLANNING_MARGIN_MM = 3.0  # added to the body radius when planning (execution error budget)
GOAL_TOLERANCE_MM = 3.0  # a robot this close to its goal (by odometry) has arrived


class StepPlannerAdapter:
    """:class:`planner.step_planner.StepPlanner` as the executive asks for it.

    ``last_info`` after each step: the optimiser's name, the fitness variant and the
    planner's events of that step (yield / subgoal ...).
    """

    def __init__(self, step_planner: Any, algorithm: str, variant: str) -> None:
        self.planner = step_planner
        self.algorithm = algorithm
        self.variant = variant
        self.last_info: dict[str, Any] = {}
        self._seen_events = 0

    def next_waypoints(self, positions: NDArray[np.float64]) -> NDArray[np.float64]:
        moves = np.asarray(self.planner.plan_step(positions), dtype=float)
        events = self.planner.events[self._seen_events :]
        self._seen_events = len(self.planner.events)
        self.last_info = {
            "optimiser": self.algorithm,
            "variant": self.variant,
            "events": [(e.robot, e.kind, e.other) for e in events],
        }
        best = getattr(self.planner, "last_best_fitness", None)
        if best is not None:
            self.last_info["best_fitness"] = np.asarray(best, dtype=float)
        return moves

    def at_goal(self, positions: NDArray[np.float64]) -> NDArray[np.bool_]:
        return np.asarray(self.planner.arrived(positions), dtype=bool)

    def set_goal(self, i: int, goal: tuple[float, float]) -> None:
        """Robot ``i`` heads for ``goal`` from the next step on."""
        self.planner.set_goal(i, goal)

    def current_goals(self) -> list[tuple[float, float]]:
        """The goals in force now (after any ``set_goal``)."""
        return [(float(x), float(y)) for x, y in self.planner.goals]


def build_planner(
    scenario: Any,
    algorithm: str = Algorithm.IPSO_IGSA,
    variant: str = Variant.GEODESIC,
    seed: int = 0,
    *,
    step_mm: float | None = None,
    margin_mm: float = PLANNING_MARGIN_MM,
    goal_tolerance_mm: float = GOAL_TOLERANCE_MM,
    coordination: str | None = None,
) -> StepPlannerLike:
    """The step planner for driving ``scenario``'s robots on the table (mm).

    ``algorithm``: ``ipso-igsa``, ``ipso``, ``igsa`` (the swarm step planner) or
    ``straight`` (:class:`StraightLinePlanner`). The swarm planner plans for a Khepera II
    (``BODY_RADIUS_MM``) plus ``margin_mm`` of room for execution error, with its default
    step length (one body diameter) unless ``step_mm`` is given. ``coordination``: None
    for the variant's default (``planner.names.default_coordination``).
    """
    missing = [i for i, r in enumerate(scenario.robots) if r.goal is None]
    if missing:
        raise ExecutiveError(f"scenario {scenario.name!r}: robots {missing} have no goal")
    if algorithm == Algorithm.STRAIGHT:
        goals = [r.goal for r in scenario.robots]
        return StraightLinePlanner(goals, step_mm or 80.0, goal_tolerance_mm)
    from planner.step_planner import PlannerConfig, StepPlanner

    options: dict[str, Any] = {
        "radius": BODY_RADIUS_MM + margin_mm,
        "goal_tol": goal_tolerance_mm,
        "coordination": coordination,
    }
    if step_mm is not None:
        if not step_mm > 0:
            raise ExecutiveError(f"step length must be positive, not {step_mm}")
        options["step"] = float(step_mm)
    try:
        config = PlannerConfig(algorithm=algorithm, variant=variant, **options)
        planner = StepPlanner(scenario, config, rng=np.random.default_rng(seed))
    except ValueError as err:
        raise ExecutiveError(f"cannot plan {scenario.name!r}: {err}") from None
    return StepPlannerAdapter(planner, algorithm, variant)
