"""Steering a planned run from a live view: pause and single steps between planner steps,
new goals before the next one.

A closed-loop HIL executive cannot be paused under its feet: with the virtual clock a
frozen world answers its polls at once, and its own count of wire time soon says a robot
that cannot move has failed to reach its target. So a planned run (``run --planner``,
``demo``, ``drive``) pauses *between* planner steps instead: :class:`Steering` wraps the
step planner and holds the executive at the top of the next step (the robots stand, no
exchange moves the virtual clock). :class:`SteeredServer` is the firmware server as the
live views see it for such a run: its ``pause``, ``resume`` and ``step_ticks`` act on the
steering, everything else (teleport, the clock, the links) is the server's. Both the
Foxglove sink and the browser view control a planned run through it. Each control is an
event (:mod:`khsim.base.events`), so it is recorded.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

from khsim.base import events
from khsim.base.errors import KhsimError
from khsim.sim.scenario import Scenario

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from firmware_emu.server import Server
    from planner.hil.executive import StepPlannerLike


class SteeringError(KhsimError):
    """A steering request that cannot be done (not paused, a planner without goals)."""


class Steering:
    """A step planner wrapped for the page: pause and single steps between planner steps,
    new goals before the next one (``planner.set_goal(i, (x, y))``).

    The executive asks ``at_goal`` at the top of every step (where this waits while the
    run is paused), then ``next_waypoints``, then ``at_goal`` again for its report (which
    never waits): so a pause holds the robots still between two steps, and Ctrl-C during
    a pause ends the run as it always does."""

    def __init__(self, planner: StepPlannerLike, scenario: Scenario) -> None:
        self.planner = planner
        self.scenario = scenario
        self.paused = False
        self._steps = 0
        self._goals: dict[int, tuple[float, float]] = {}
        self._lock = threading.Lock()
        self._armed = True  # the next at_goal is the top of a step
        self._released = False  # after Ctrl-C in a pause: never hold the executive again
        self.accepts_goals = callable(getattr(planner, "set_goal", None))

    def __getattr__(self, name: str) -> Any:  # last_info, algorithm, ...: the planner's
        return getattr(self.__dict__["planner"], name)

    def at_goal(self, positions: NDArray[np.float64]) -> NDArray[np.bool_]:
        if self._armed:
            self._gate()
        else:
            self._armed = True
        return self.planner.at_goal(positions)

    def next_waypoints(self, positions: NDArray[np.float64]) -> NDArray[np.float64]:
        self._armed = False
        return self.planner.next_waypoints(positions)

    def _gate(self) -> None:
        try:
            while self.paused and not self._released:
                self._apply_goals()
                if self._steps > 0:
                    self._steps -= 1
                    break
                time.sleep(0.02)
        except KeyboardInterrupt:
            self._released = True
            raise
        self._apply_goals()

    def _apply_goals(self) -> None:
        if not self._goals:
            return
        with self._lock:
            goals, self._goals = self._goals, {}
        for i, xy in goals.items():
            self.planner.set_goal(i, xy)
            events.emit("goal", f"goal set to ({xy[0]:.1f}, {xy[1]:.1f}) mm", robot=i)

    def pause(self) -> None:
        if not self.paused:
            self.paused = True
            events.emit("paused", "run paused (the robots stop after this planner step)")

    def resume(self) -> None:
        if self.paused:
            self._steps = 0
            self.paused = False
            events.emit("resumed", "run resumed")

    def step(self) -> None:
        if not self.paused:
            raise SteeringError("single steps need a paused run: pause it first")
        self._steps += 1
        events.emit("stepped", "one planner step")

    def set_goal(self, i: int, xy: tuple[float, float]) -> str:
        if not self.accepts_goals:
            raise SteeringError("this planner takes no new goals")
        with self._lock:
            self._goals[i] = xy
        return "goal taken at the next planner step"


class SteeredServer:
    """A firmware server whose pause, resume and single steps steer a planned run."""

    def __init__(self, server: Server, steering: Steering) -> None:
        self._server = server
        self.steering = steering

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["_server"], name)

    @property
    def paused(self) -> bool:
        return self.steering.paused

    def pause(self) -> None:
        self.steering.pause()

    def resume(self) -> None:
        self.steering.resume()

    def step_ticks(self, n: int = 1) -> float:
        """One planner step (whatever ``n``: a planned run moves in whole steps)."""
        self.steering.step()
        return self._server.sim_time()
