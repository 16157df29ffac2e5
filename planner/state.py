"""What the step planner's mixins read of it: :class:`PlannerState` declares the
:class:`planner.step_planner.StepPlanner` attributes that the deadlock rules
(:mod:`planner.deadlock`), the reservations (:mod:`planner.coordination`) and the
space-time plan (:mod:`planner.spacetime`) use. Declarations only: the step planner sets
them."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from planner.deadlock import RobotState
    from planner.step_planner import PlannerConfig, PlanningWorld


class PlannerState:
    """The step planner's state as its mixins see it."""

    cfg: PlannerConfig
    world: PlanningWorld
    n: int
    pos: NDArray  # (R, 2) current positions
    goals: NDArray  # (R, 2)
    robots: list[RobotState]
    step_index: int
