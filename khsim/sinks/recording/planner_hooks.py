"""Recording what the planner and the executive do: one ``/planner/steps`` message per
robot per step (waypoint, best fitness, optimiser), the waypoint paths for Foxglove, the
odometry poses when no simulator is watched (``khsim drive``), and the final metrics.

::

    hook = PlannerRecorder(recorder, clock=server.sim_time, optimiser="ipso-igsa")
    Executive(..., on_step=hook)            # or chain it with another on_step
    hook.finish(result.summary())           # /metrics
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from khsim.sinks.recording import foxglove

if TYPE_CHECKING:
    from khsim.sinks.recording.writer import Recorder

StepHook = Callable[[int, Any, Any, dict[str, Any]], Any]


class PlannerRecorder:
    """An executive ``on_step`` hook that writes planner steps into ``recorder``."""

    def __init__(
        self,
        recorder: Recorder,
        clock: Callable[[], float],
        optimiser: str,
        record_poses: bool = False,
    ) -> None:
        self.recorder = recorder
        self.clock = clock
        self.optimiser = optimiser
        self.record_poses = record_poses
        self.paths: list[list[tuple[float, float]]] = []

    def __call__(self, step: int, positions: Any, waypoints: Any, info: dict[str, Any]) -> None:
        t = float(self.clock())
        wps = np.asarray(waypoints, dtype=float)
        pos = np.asarray(positions, dtype=float)
        if not self.paths:
            self.paths = [[(float(x), float(y))] for x, y in pos]
        best = info.get("best_fitness")
        best_arr = np.full(len(wps), math.nan) if best is None else np.asarray(best, dtype=float)
        for i, (x, y) in enumerate(wps):
            self.paths[i].append((float(x), float(y)))
            fit = float(best_arr[i]) if i < len(best_arr) else math.nan
            self.recorder.planner_step(
                t,
                i,
                step,
                (float(x), float(y)),
                fit if math.isfinite(fit) else None,
                str(info.get("optimiser", self.optimiser)),
                path=self.paths[i],
            )
        if self.record_poses and "poses" in info:
            self.write_poses(info["poses"], t)

    def write_poses(self, poses: Sequence[Sequence[float]], t: float | None = None) -> None:
        """Write ``/tf`` for every robot's (x_mm, y_mm, heading_rad), at ``t`` or now."""
        t = float(self.clock()) if t is None else t
        clean = [tuple(map(float, p)) for p in poses]
        self.recorder.write("/tf", foxglove.frame_transforms(t, list(range(len(clean))), clean), t)

    def finish(self, summary: dict[str, Any]) -> None:
        """Write ``/metrics``: scalars into ``summary``, per-robot lists into ``per_robot``."""
        scalars, per_robot = split_summary(summary)
        self.recorder.metrics(float(self.clock()), scalars, per_robot)


def split_summary(summary: dict[str, Any]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Scalars stay run-level; equal-length lists become one dict per robot."""
    scalars: dict[str, Any] = {}
    lists: dict[str, Sequence[Any]] = {}
    for key, value in summary.items():
        if isinstance(value, list | tuple):
            lists[key] = value
        elif isinstance(value, dict):
            for k, v in value.items():
                scalars[f"{key}.{k}"] = v
        else:
            scalars[key] = value
    n = max((len(v) for v in lists.values()), default=0)
    per_robot = []
    for i in range(n):
        row: dict[str, Any] = {"robot": i}
        for key, values in lists.items():
            if len(values) != n:
                continue
            v = values[i]
            if isinstance(v, list | tuple):  # e.g. a final position [x, y]
                for j, c in enumerate(v):
                    row[f"{key}[{j}]"] = c
            else:
                row[key] = v
        per_robot.append(row)
    return scalars, per_robot


def chain(*hooks: StepHook | None) -> StepHook:
    """One ``on_step`` calling every non-None hook in order."""
    live = [h for h in hooks if h is not None]

    def call(step: int, positions: Any, waypoints: Any, info: dict[str, Any]) -> None:
        for h in live:
            h(step, positions, waypoints, info)

    return call
