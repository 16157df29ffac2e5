"""What an executive run did: per-robot reports (all from odometry) and the link's cost."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from khsim.base.body import BODY_RADIUS_MM


@dataclass
class RobotReport:
    """One robot's account of a run, all from odometry."""

    final_pose: tuple[float, float, float]
    goal: tuple[float, float] | None
    path_length_mm: float = 0.0
    turns: int = 0
    safety_stops: int = 0  # drives stopped by the IR bumper (D,0,0)
    withheld: int = 0  # drives not started: the bumper still saw something ahead
    held: int = 0  # drives stopped (or not started): a robot the bumper stopped was on their way
    blocked: bool = False  # the last drive ended in a safety stop

    @property
    def goal_error_mm(self) -> float | None:
        if self.goal is None:
            return None
        return math.hypot(self.final_pose[0] - self.goal[0], self.final_pose[1] - self.goal[1])


class LinkLoss(NamedTuple):
    """Why a run ended early: robot ``robot``'s link (``port``) failed; ``reason`` says how."""

    robot: int | None
    port: str
    reason: str

    def describe(self) -> str:
        who = "a robot" if self.robot is None else f"robot {self.robot}"
        return f"{who} ({self.port}): {self.reason}"


@dataclass
class ExecutionResult:
    """What a run did: steps, success, per-robot reports, and the link's cost."""

    steps: int
    success: bool
    at_goal: list[bool]
    robots: list[RobotReport]
    trajectory: list[NDArray[np.float64]] = field(default_factory=list)  # (n, 2) per step
    min_separation_mm: float = math.inf  # odometry, step and phase ends and drive sweeps
    exchanges: int = 0
    exchanges_by_command: dict[str, int] = field(default_factory=dict)
    line_time_s: float = 0.0  # summed wire time of every exchange (8N2 at config.baud)
    interrupted: bool = False
    stalled: bool = False  # ended early: no robot moved for ``max_idle_steps`` steps
    link_lost: LinkLoss | None = None  # ended early: a link failed; the others were stopped

    @property
    def safety_stops(self) -> int:
        return sum(r.safety_stops for r in self.robots)

    def summary(self) -> dict[str, Any]:
        """A JSON-friendly digest (what ``khsim drive --json`` prints last)."""
        return {
            "steps": self.steps,
            "success": self.success,
            "interrupted": self.interrupted,
            "stalled": self.stalled,
            "link_lost": None if self.link_lost is None else self.link_lost.describe(),
            "at_goal": self.at_goal,
            "final_positions": [
                [round(r.final_pose[0], 2), round(r.final_pose[1], 2)] for r in self.robots
            ],
            "goal_errors_mm": [
                None if r.goal_error_mm is None else round(r.goal_error_mm, 2) for r in self.robots
            ],
            "path_lengths_mm": [round(r.path_length_mm, 2) for r in self.robots],
            "turns": [r.turns for r in self.robots],
            "safety_stops": [r.safety_stops for r in self.robots],
            "withheld_drives": [r.withheld for r in self.robots],
            "held_drives": [r.held for r in self.robots],
            "min_separation_mm": _finite(self.min_separation_mm),
            "collisions": self.odometry_collisions(),
            "exchanges": self.exchanges,
            "exchanges_by_command": dict(sorted(self.exchanges_by_command.items())),
            "line_time_s": round(self.line_time_s, 3),
        }

    def odometry_collisions(self, radius: float = BODY_RADIUS_MM) -> int:
        """Robot pairs whose odometry discs overlapped at some recorded instant (0 or 1:
        the minimum separation only tells whether it happened)."""
        return int(self.min_separation_mm < 2.0 * radius - 1e-6)


def _finite(v: float) -> float | None:
    return round(v, 2) if math.isfinite(v) else None
