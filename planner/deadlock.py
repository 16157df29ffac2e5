"""The step planner's deadlock state machine: how a robot that stops making progress gets
going again.

Deadlocks are detected from progress, not from the step limit: a robot whose distance to
its current target has dropped by less than ``stuck_progress`` steps over the last
``stuck_window`` steps is stuck, and then

* if a teammate is close in front of it (two robots blocking each other, or a robot parked
  on its goal in the way), the one with lower priority *yields*: it gets a temporary goal,
  the nearest free point (by exact shortest path) off the other robot's shortest path,
  and holds it until the other has passed (or a timeout);
* if it is within one step of its goal and no teammate is in the way, it is held back by
  the repulsion of an obstacle next to the goal: it takes the step onto the goal as soon
  as that move is feasible (``final``);
* otherwise it is trapped by obstacles (the ``paper`` variant's greedy goal term in a
  concave pocket): it follows *sub-goals*, the successive waypoints of its exact
  shortest path, until the goal is in plain sight.

Both resolutions are recorded as events, so a run reports how often each happened.

Each robot is in one :class:`Mode`; :class:`DeadlockResolution` moves robots between modes
and is mixed into :class:`planner.step_planner.StepPlanner`, whose state it reads and
changes (the attributes annotated on the class; and its ``arrived``, ``_target``,
``_distance``, ``_subgoal``, ``_remaining`` and ``_priority``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from khsim.base import events
from planner.geometry import norm2, point_segment_distance
from planner.names import Variant
from planner.state import PlannerState


class Mode(StrEnum):
    """What a robot is doing about its goal."""

    NORMAL = "normal"  # heading for its goal
    SUBGOAL = "subgoal"  # following its shortest path's waypoints (trapped by obstacles)
    YIELD = "yield"  # making way for a teammate, at a temporary goal
    FINAL = "final"  # within a step of its goal: takes the step onto it when feasible


class EventKind(StrEnum):
    """What a run's events record (``PlanResult.events``; counted by the paper harness)."""

    YIELD = "yield"  # ``robot`` makes way for ``other``
    RELEASE = "release"  # ``robot`` stops making way for ``other``
    SUBGOAL = "subgoal"
    SUBGOAL_DONE = "subgoal-done"  # the goal is in plain sight again
    FINAL = "final"


_EVENT_TEXT = {
    EventKind.YIELD: "makes way for robot {other}",
    EventKind.RELEASE: "stops making way for robot {other}",
    EventKind.SUBGOAL: "follows sub-goals",
    EventKind.SUBGOAL_DONE: "sees its goal again",
    EventKind.FINAL: "takes the final step",
}


@dataclass
class Event:
    step: int
    robot: int
    kind: EventKind
    other: int = -1


@dataclass
class RobotState:
    goal: NDArray
    mode: Mode = Mode.NORMAL
    target: NDArray | None = None  # yield point
    yield_to: int = -1
    yield_steps: int = 0
    yield_min_dist: float = np.inf
    history: list[float] = field(default_factory=list)
    last_move: NDArray = field(default_factory=lambda: np.zeros(2))
    d_cache: tuple[NDArray, float, NDArray] | None = None  # (pos, D, first waypoint)
    d_next: tuple[NDArray, float, NDArray] | None = None  # D at the planned move


class DeadlockResolution(PlannerState):
    """Progress watch and resolutions (yield, sub-goals, final step); see the module doc."""

    events: list[Event]

    def _detect(self, active: NDArray) -> None:
        cfg = self.cfg
        w = cfg.stuck_window
        for i in np.flatnonzero(active):
            rb = self.robots[i]
            rb.history.append(self._remaining(i))
            if len(rb.history) <= w:
                continue
            if rb.history[-1 - w] - rb.history[-1] >= cfg.stuck_progress * cfg.step:
                continue
            self._resolve(i)
            rb.history.clear()

    def _blocker(self, i: int) -> int:
        """The teammate close in front of robot i, or -1."""
        p = self.pos[i]
        _, wp = self._distance(i)
        ahead = wp - p
        near = 2 * self.cfg.radius + 2 * self.cfg.step
        best, best_d = -1, np.inf
        for j in range(self.n):
            if j == i:
                continue
            d = float(norm2(self.pos[j] - p))
            if d < near and d < best_d and float(np.dot(self.pos[j] - p, ahead)) > -0.25 * d:
                best, best_d = j, d
        return best

    def _resolve(self, i: int) -> None:
        rb = self.robots[i]
        if rb.mode == Mode.NORMAL and norm2(self.pos[i] - rb.goal) <= self.cfg.step:
            # Stalled within a step of the goal (F2 holds back a robot whose goal is a few
            # mm from an obstacle): from now on it takes the step onto the goal when feasible.
            rb.mode = Mode.FINAL
            self._note(Event(self.step_index, i, EventKind.FINAL))
            return
        j = self._blocker(i)
        if j < 0:
            if rb.mode == Mode.NORMAL:
                rb.mode = Mode.SUBGOAL
                self._note(Event(self.step_index, i, EventKind.SUBGOAL))
            return
        rj = self.robots[j]
        patience = 3 * self.cfg.stuck_window
        if rj.mode == Mode.YIELD and rj.yield_to == i:
            if rb.mode == Mode.NORMAL and self.cfg.variant == Variant.PAPER:
                # j makes way and i still stalls: the greedy goal term holds it against an
                # obstacle (j only happened to be near), so i follows sub-goals.
                rb.mode = Mode.SUBGOAL
                self._note(Event(self.step_index, i, EventKind.SUBGOAL))
                return
            if rj.yield_steps < patience:
                return  # j is already making way
            self._release(j)  # it did not help: swap roles
            self._start_yield(i, j)
            return
        if rb.mode == Mode.YIELD and rb.yield_to == j:
            self._start_yield(i, j)  # a fresh spot, away from j's current path
            return
        prio = self._priority()
        arrived_j = bool(self.arrived()[j]) and rj.mode != Mode.YIELD
        if arrived_j or prio[i] >= prio[j]:
            self._start_yield(j, i)
        else:
            self._start_yield(i, j)

    def _note(self, event: Event) -> None:
        """Keep ``event`` (``PlanResult.events``) and report it (``khsim.base.events``)."""
        self.events.append(event)
        text = _EVENT_TEXT[event.kind].format(other=event.other)
        text += f" at planning step {event.step}"
        events.emit(str(event.kind), text, robot=event.robot)

    def _release(self, i: int) -> None:
        rb = self.robots[i]
        q = rb.yield_to
        rb.mode, rb.target, rb.yield_to = Mode.NORMAL, None, -1
        rb.d_cache, rb.history = None, []
        self._note(Event(self.step_index, i, EventKind.RELEASE, q))

    def _start_yield(self, y: int, q: int) -> None:
        """Robot y makes way for robot q: go to the nearest point off q's shortest path."""
        cfg = self.cfg
        r = cfg.radius
        _, path = self.world.graph.shortest_path(self.pos[q], self._target(q))
        if len(path) == 0:
            path = np.stack([self.pos[q], self._target(q)])
        rings = np.arange(2, 25) * r
        ang = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        cand = self.pos[y] + np.stack(
            [np.outer(rings, np.cos(ang)).ravel(), np.outer(rings, np.sin(ang)).ravel()], 1
        )
        clear_graph = self.world.graph
        ok = clear_graph.in_free(cand)
        # Clear of q's path by a body width and of every other robot and goal.
        d_path = _point_polyline_distance(cand, path)
        ok &= d_path >= 3.0 * r
        others = np.delete(np.arange(self.n), [y])
        if len(others):
            d_rob = norm2(cand[:, None, :] - self.pos[others][None]).min(axis=1)
            d_goal = norm2(cand[:, None, :] - self.goals[others][None]).min(axis=1)
            ok &= (d_rob >= 2.5 * r) & (d_goal >= 2.5 * r)
        if not ok.any():
            return
        cand = cand[ok]
        travel = self.world.graph.cost_to_go(self.pos[y]).query(cand)
        # Prefer spots reached in a straight line clear of every teammate: a spot behind
        # the robot it makes way for cannot be reached (that robot is in the way).
        direct = self.world.graph.visible(self.pos[y][None], cand)[0]
        if len(others):
            gap = point_segment_distance(self.pos[others][None], self.pos[y], cand[:, None, :])
            direct &= gap.min(axis=1) >= 2.0 * r * (1.0 + cfg.fitness.contact_margin)
        if (direct & np.isfinite(travel)).any():
            travel = np.where(direct, travel, np.inf)
        k = int(np.argmin(travel))
        if not np.isfinite(travel[k]):
            return
        rb = self.robots[y]
        again = rb.mode == Mode.YIELD and rb.yield_to == q
        rb.mode, rb.target, rb.yield_to = Mode.YIELD, cand[k].copy(), q
        # A fresh spot for the same teammate keeps the count: the other robot's patience
        # runs out and the roles swap, rather than one robot re-yielding forever.
        rb.yield_steps = rb.yield_steps if again else 0
        rb.yield_min_dist = np.inf
        rb.d_cache, rb.history = None, []
        self._note(Event(self.step_index, y, EventKind.YIELD, q))

    def _update_modes(self) -> None:
        r = self.cfg.radius
        for i, rb in enumerate(self.robots):
            if rb.mode == Mode.SUBGOAL:
                if norm2(self._subgoal(i) - rb.goal) < 1e-9:
                    rb.mode = Mode.NORMAL
                    rb.history = []
                    self._note(Event(self.step_index, i, EventKind.SUBGOAL_DONE))
            elif rb.mode == Mode.YIELD:
                q = rb.yield_to
                rb.yield_steps += 1
                dq = float(norm2(self.pos[q] - rb.target))
                rb.yield_min_dist = min(rb.yield_min_dist, dq)
                passed = dq > rb.yield_min_dist + 2 * r and dq > 4 * r
                q_done = bool(self.arrived()[q]) and self.robots[q].mode != Mode.YIELD
                timeout = rb.yield_steps > 40
                if passed or q_done or timeout:
                    self._release(i)


def _point_polyline_distance(p: NDArray, path: NDArray) -> NDArray:
    if len(path) == 1:
        return norm2(p - path[0])
    a, b = path[:-1], path[1:]
    return point_segment_distance(p[:, None, :], a[None], b[None]).min(axis=1)
