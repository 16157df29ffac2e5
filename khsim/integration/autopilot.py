"""Built-in controllers a page may start on an idle served table (``khsim view SCENARIO``).

A served world stands still until a program holds its robots' serial links. The page
says so and offers these, which run in this process as clients of those very links
(in-process clients for ``inproc``, the ptys or TCP ports otherwise), so every exchange
goes over the emulated serial protocol and is recorded like any client's:

* ``wander``: the Braitenberg avoidance of :mod:`khsim.sim.wander`, one thread per robot
  reading ``N`` and setting ``D`` (about 20 readings a second per robot at 9600 baud);
* ``planner``: the IPSO-IGSA executive of ``khsim drive`` (the default algorithm, fitness
  and coordination), heading every robot for its goal (the scenario's, or one set with a
  right-click). Its odometry starts from the poses the robots stand at when it starts.

At most one runs at a time, only while no other client holds a link; ``stop`` ends it
(the wander at once, the planner after the step it is in) and every robot is sent
``D,0,0``. Starting and ending are events of the run (``controller``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
from collections.abc import Callable
from typing import Any

from khsim.base import events
from khsim.base.errors import KhsimError

CONTROLLERS = ("wander", "planner")
LINK_TIMEOUT_S = 2.0  # a reply slower than this ends the controller (the link is gone)


class AutopilotError(KhsimError):
    """A controller that cannot be started or stopped here; the reason is for the page."""


class _Stopped(Exception):
    """Raised inside the planner's step when the page asked it to stop."""


class Autopilot:
    """Starts and stops one built-in controller on ``server``'s links (a firmware
    ``Server``); ``goals()`` gives the goals in force (robot i's, or None)."""

    controllers = CONTROLLERS  # what a page may start

    def __init__(self, server: Any, goals: Callable[[], list[Any]]) -> None:
        self.server = server
        self.goals = goals
        self.running: str | None = None
        # the executive's on_step(step, positions, waypoints, info), for the page's waypoints
        self.on_step: Callable[..., Any] | None = None
        # when the run is recorded: a new on_step per planner started, writing its steps
        # into the recording (whose sinks, the page's among them, get them too)
        self.recording: Callable[[], Callable[..., Any]] | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()

    def start(self, name: Any) -> str:
        """Start controller ``name`` (one of :data:`CONTROLLERS`); a line for the page."""
        if name not in CONTROLLERS:
            raise AutopilotError(f"no controller {name!r} (built in: {', '.join(CONTROLLERS)})")
        with self._lock:
            if self.running is not None:
                raise AutopilotError(f"{self.running} is running already: stop it first")
            held = [lk.robot_id for lk in self.server.links if lk.transport.connected]
            if held:
                raise AutopilotError(
                    f"a client holds robot {held[0]}'s link: it drives the robots, not the page"
                )
            goals = self.goals()
            if name == "planner" and None in goals:
                i = goals.index(None)
                raise AutopilotError(f"robot {i} has no goal: set one (select it, right-click)")
            robots = self._open_links()
            self._stop.clear()
            self.running = name
            run = self._wander if name == "wander" else self._planner
            self._threads = [threading.Thread(target=run, args=(robots, goals), daemon=True)]
            self._threads[0].start()
        text = "every robot steers itself" if name == "wander" else "every robot heads for its goal"
        events.emit("controller", f"{name} started from the page: {text}")
        return f"{name} started"

    def stop(self) -> str:
        """Ask the running controller to stop; returns at once."""
        if self.running is None:
            raise AutopilotError("no controller is running")
        self._stop.set()
        return f"{self.running} stopping"

    def close(self, timeout: float = 5.0) -> None:
        """Stop and wait for the controller's threads."""
        self._stop.set()
        for t in self._threads:
            t.join(timeout)

    # ---------------------------------------------------------------- the links

    def _open_links(self) -> list[Any]:
        from planner.hil.khepera import Khepera, open_port

        robots: list[Any] = []
        try:
            for i, lk in enumerate(self.server.links):
                if hasattr(lk.transport, "client"):
                    raw = self.server.client(i, LINK_TIMEOUT_S)
                else:
                    raw = open_port(lk.transport.port, self.server.baud or 9600, LINK_TIMEOUT_S)
                try:
                    robots.append(Khepera(raw, baud=self.server.baud, timeout=LINK_TIMEOUT_S))
                except BaseException:
                    raw.close()
                    raise
        except (KhsimError, OSError) as err:
            _close_all(robots)
            raise AutopilotError(f"cannot open the robots' links: {err}") from None
        return robots

    def _finish(self, robots: list[Any], text: str) -> None:
        for robot in robots:
            with contextlib.suppress(Exception):  # (a link already gone: termios.error too)
                robot.stop()
        _close_all(robots)
        name, self.running = self.running, None
        events.emit("controller", f"{name} {text}")

    # ---------------------------------------------------------------- the controllers

    def _wander(self, robots: list[Any], goals: list[Any]) -> None:
        workers = [
            threading.Thread(target=self._wander_one, args=(r,), daemon=True) for r in robots
        ]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        self._finish(robots, "stopped" if self._stop.is_set() else "ended: a link was lost")

    def _wander_one(self, robot: Any) -> None:
        from khsim.sim.wander import wander_speeds

        try:
            while not self._stop.is_set():
                left, right = wander_speeds([robot.read_proximity()])[0]
                robot.set_speed_mm_s(float(left), float(right))
        except Exception:  # a link gone (KhsimError, OSError, termios.error): all stop
            self._stop.set()

    def _planner(self, robots: list[Any], goals: list[Any]) -> None:
        from planner.hil import Executive, ExecutiveConfig, KnownMap, build_planner

        scenario = self.server.sim.scenario
        poses = self.server.call(lambda sim: sim.poses())
        starts = [tuple(float(v) for v in p) for p in poses]
        here = dataclasses.replace(
            scenario,
            robots=tuple(
                dataclasses.replace(r, start=(x, y, 0.0), goal=tuple(g))
                for r, (x, y, _), g in zip(scenario.robots, starts, goals, strict=True)
            ),
        )
        try:
            step_planner = _Stoppable(build_planner(here), self._stop)
            config = ExecutiveConfig(clock=self.server.clock.kind, baud=self.server.baud or 9600)
            executive = Executive(
                robots,
                starts,
                step_planner,
                config,
                on_step=self.recording() if self.recording is not None else self.on_step,
                goals=goals,
                known_map=KnownMap.from_scenario(scenario),
            )
            result = executive.run()
        except _Stopped:
            self._finish(robots, "stopped")
            return
        except Exception as err:  # a link gone at shutdown, a planner failure: said, not raised
            self._finish(robots, f"failed: {err}")
            return
        summary = result.summary()
        reached = summary.get("robots_at_goal", summary.get("at_goal"))
        self._finish(robots, f"ended after {executive.steps} steps" + _reached(reached))


def _reached(value: Any) -> str:
    if isinstance(value, list):
        return f": {sum(bool(v) for v in value)} of {len(value)} robots at their goals"
    if isinstance(value, int):
        return f": {value} robots at their goals"
    return ""


class _Stoppable:
    """A step planner that raises :class:`_Stopped` at its next step once ``stop`` is set."""

    def __init__(self, planner: Any, stop: threading.Event) -> None:
        self._planner = planner
        self._stop_event = stop

    def next_waypoints(self, positions: Any) -> Any:
        if self._stop_event.is_set():
            raise _Stopped()
        return self._planner.next_waypoints(positions)

    def at_goal(self, positions: Any) -> Any:
        return self._planner.at_goal(positions)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._planner, name)


def _close_all(robots: list[Any]) -> None:
    for robot in robots:
        with contextlib.suppress(Exception):
            robot.close()
