"""The game controls: what a page may do to the run it shows, and how each is done.

* :class:`ServerControls` (``khsim view SCENARIO``, ``serve --view``, ``run --planner
  --view``): the firmware server's own controls (pause, single ticks, speed-up, teleport,
  manual drive), each reported by the server as an event and so recorded. A virtual
  clock has no speed-up (it follows the serial traffic): the view paces it instead with
  a :class:`Throttle` in the server's tick hook (the run stays the same run, only slower
  in wall time).
* :class:`LoopControls` (``khsim run --view``, the wander): the run loop's own
  :class:`~khsim.sinks.live.loop_control.LoopControl`, shared with Foxglove's controls.
* :class:`Controls` itself (``drive --view``): watching, plus what a :class:`Steering`
  adds.

A planned run (``run --planner``, ``drive``) is steered between planner steps by a
:class:`Steering` (:mod:`khsim.sinks.steering`), which wraps the step planner: pause holds the
executive after the step it is in (the robots stand, no exchange moves the virtual clock),
``.`` lets one
planner step through, and right-click goals go to the planner (``set_goal``) before
the next step. Elsewhere a goal set in the page is recorded as an event and drawn, and
no planner takes it.

Every control the server does not report itself is reported with
:func:`khsim.base.events.emit`, so it is a ``/log`` event in the recording as well.
Methods may block (the view server runs them in a worker thread) and raise
:class:`ViewCommandError` with the reason a page shows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_emu.clock import MAX_SPEEDUP
from khsim.base import events
from khsim.base.body import MAX_SPEED_UNITS
from khsim.base.errors import KhsimError, ScenarioError
from khsim.sim.scenario import Scenario
from khsim.sim.scenario.placement import PlacementError, checked_pose
from khsim.sinks.steering import Steering, SteeringError
from khsim.sinks.view import edit

if TYPE_CHECKING:
    from firmware_emu.server import Server
    from khsim.sinks.live.loop_control import LoopControl

JSON = dict[str, Any]
MAX_DRIVE = MAX_SPEED_UNITS  # speed units, as the BIOS's D clamps them
MIN_SPEED, MAX_SPEED = 0.05, MAX_SPEEDUP
GOAL_SAME_MM = 0.1  # a draft's goal this close to the one in force is the same goal (0.1 mm saves)
OPS = ("pause", "resume", "step", "speed", "teleport", "drive", "goal", "start", "stop")


class ViewCommandError(SteeringError):
    """A page's request that cannot be done; the reason goes back to the page."""


class Throttle:
    """Paces a simulation to at most ``speed`` x real time (None: as fast as it goes).

    Call it with the simulated time at every tick, in the simulation's thread; it sleeps
    as much as needed. A simulation slower than asked is never hurried: the pace restarts
    from where it stands when it falls a quarter second behind (after a pause, say)."""

    def __init__(self, speed: float | None = 1.0) -> None:
        self.speed = speed
        self._base: tuple[float, float] | None = None

    def set(self, speed: float | None) -> None:
        self.speed = speed
        self._base = None

    def __call__(self, t_sim: float) -> None:
        speed = self.speed
        if speed is None:
            return
        now = time.monotonic()
        if self._base is None:
            self._base = (t_sim, now)
            return
        t0, w0 = self._base
        ahead = (t_sim - t0) / speed - (now - w0)
        if ahead > 0:
            time.sleep(min(ahead, 0.25))
        elif ahead < -0.25:
            self._base = (t_sim, now)


def _finite(*values: Any) -> tuple[float, ...]:
    """Numbers as JSON numbers only: a string, ``true`` or ``null`` is refused."""
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        raise ViewCommandError(f"expected numbers, got {values!r}")
    try:
        out = tuple(float(v) for v in values)
    except OverflowError:
        raise ViewCommandError(f"expected numbers a float can hold, got {values!r}") from None
    if not all(math.isfinite(v) for v in out):
        raise ViewCommandError(f"expected finite numbers, got {values!r}")
    return out


# (server, goals) -> an autopilot: ``start(name)``, ``stop()``, ``running``, ``controllers``
AutopilotFactory = Callable[[Any, Callable[[], list[Any]]], Any]


class Controls:
    """Watching only, plus what ``steering`` (a planned run) adds; goals without a
    planner are recorded as events."""

    def __init__(self, scenario: Scenario, steering: Steering | None = None) -> None:
        self.scenario = scenario
        self.steering = steering
        self.goal_scenario = scenario  # the validator's view: goals set so far

    # -- what the page is told --------------------------------------------------------
    def capabilities(self) -> dict[str, bool]:
        s = self.steering is not None
        return {
            "pause": s,
            "step": s,
            "speed": False,
            "teleport": False,
            "drive": False,
            "goal": True,
            "planner_goals": bool(s and self.steering.accepts_goals),
            "start": False,
        }

    def note(self) -> str:
        """One line for the page about what cannot be done here, and why."""
        if self.steering is not None:
            return "planned run: pause and '.' act between planner steps"
        return "watching only: this run takes no controls"

    def status(self) -> JSON:
        paused = bool(self.steering and self.steering.paused)
        return {"paused": paused, "speed": None, "step_unit": self._step_unit()}

    def _step_unit(self) -> str:
        return "planner step" if self.steering is not None else "tick"

    def held(self) -> np.ndarray | None:
        """Per robot: 1 where a client holds its serial link (None: no links here)."""
        return None

    def controllers(self) -> tuple[str, ...]:
        """The built-in controllers a page may start here (``start``)."""
        return ()

    # -- the controls -----------------------------------------------------------------
    def run(self, op: str, args: JSON) -> JSON:
        """Do ``op`` with ``args`` (checked here); returns a reply for the page."""
        if op not in OPS:
            raise ViewCommandError(f"unknown control {op!r}")
        need = {"resume": "pause", "stop": "start"}.get(op, op)
        if not self.capabilities().get(need, False):
            raise ViewCommandError(f"{op} is not available here ({self.note()})")
        if op in ("pause", "resume"):
            getattr(self, op)()
        elif op == "step":
            self.step(int(_finite(args.get("n", 1))[0]))
        elif op == "speed":
            speed = args.get("speed")
            self.set_speed(None if speed is None else _speed(speed))
        elif op == "teleport":
            i = self._robot(args)
            x, y, h = self._check_place(i, args.get("x"), args.get("y"), args.get("heading", 0.0))
            self.teleport(i, x, y, h)
            return {"pose": [x, y, h]}
        elif op in ("start", "stop"):
            return {"note": self.start(args.get("controller")) if op == "start" else self.stop()}
        elif op == "drive":
            i = self._robot(args)
            left, right = (int(v) for v in _finite(args.get("left"), args.get("right")))
            if max(abs(left), abs(right)) > MAX_DRIVE:
                raise ViewCommandError(f"drive speeds are -{MAX_DRIVE}..{MAX_DRIVE}")
            self.drive(i, left, right)
        else:
            i = self._robot(args)
            x, y = _finite(args.get("x"), args.get("y"))
            return {"note": self.set_goal(i, x, y)}
        return {}

    def _robot(self, args: JSON) -> int:
        i = args.get("robot")
        n = len(self.scenario.robots)
        if not (isinstance(i, int) and not isinstance(i, bool) and 0 <= i < n):
            raise ViewCommandError(f"no robot {i!r} (robots 0..{n - 1})")
        return i

    def _check_place(self, i: int, x: Any, y: Any, heading: Any) -> tuple[float, float, float]:
        """The one placement rule (:mod:`khsim.sim.scenario.placement`); the pose to use."""
        try:
            return checked_pose(self.scenario, i, x, y, heading)
        except PlacementError as err:
            raise ViewCommandError(str(err)) from None

    def pause(self) -> None:
        self.steering.pause()

    def resume(self) -> None:
        self.steering.resume()

    def step(self, n: int) -> None:
        self.steering.step()

    def set_speed(self, speed: float | None) -> None:
        raise ViewCommandError("no speed control here")

    def teleport(self, i: int, x: float, y: float, heading: float) -> None:
        raise ViewCommandError("no teleport here")

    def drive(self, i: int, left: int, right: int) -> None:
        raise ViewCommandError("no manual drive here")

    def start(self, controller: Any) -> str:
        raise ViewCommandError("no built-in controller can be started here")

    def stop(self) -> str:
        raise ViewCommandError("no built-in controller runs here")

    def set_goal(self, i: int, x: float, y: float) -> str:
        try:
            scenario = edit.with_goal(self.goal_scenario, i, (x, y))
        except ScenarioError as err:
            raise ViewCommandError(f"{err.field}: {err.reason}") from None
        if self.steering is not None and self.steering.accepts_goals:
            note = self.steering.set_goal(i, (x, y))
        else:
            events.emit(
                "goal",
                f"goal set to ({x:.1f}, {y:.1f}) mm (recorded only: no planner in this "
                "process takes goals live)",
                robot=i,
            )
            note = "goal recorded (no planner here takes it)"
        self.goal_scenario = scenario
        return note

    def apply(self, draft: Scenario) -> JSON:
        """Edit mode's "apply to the running table": ``draft`` (checked by the scenario
        validator) gives the robots their starts (teleported there, by the placement rule
        of the running table) and its goals. A running world keeps its table, obstacles,
        lamps and objects: a change to those is named in the answer, not made."""
        n = len(self.scenario.robots)
        if len(draft.robots) != n:
            raise ViewCommandError(
                f"the draft has {len(draft.robots)} robots, the running table {n}: robots "
                "cannot be added or removed while it runs (save the draft and run it)"
            )
        done: list[str] = []
        if self.capabilities().get("teleport"):
            for i, r in enumerate(draft.robots):
                x, y, h = self._check_place(i, r.start[0], r.start[1], math.radians(r.start[2]))
                self.teleport(i, x, y, h)
            done.append(f"{n} robots put at their starts")
        for i, r in enumerate(draft.robots):
            old = self.goal_scenario.robots[i].goal
            if r.goal is not None and (old is None or math.dist(r.goal, old) > GOAL_SAME_MM):
                self.set_goal(i, float(r.goal[0]), float(r.goal[1]))
                done.append(f"robot {i}'s goal set")
        kept = _static_changes(self.scenario, draft)
        events.emit("applied", "edits applied from the page: " + (", ".join(done) or "nothing"))
        return {"applied": done, "not_applied": kept, "pose_changes": bool(done)}

    def close(self) -> None:
        """Undo whatever the controls hooked into the run."""


def _static_changes(running: Scenario, draft: Scenario) -> list[str]:
    """What of ``draft`` a running world cannot take (its table and fixed things)."""
    out = []
    if (draft.width, draft.height) != (running.width, running.height):
        out.append("the table's size")
    for what, a, b in (
        ("obstacles", running.obstacles, draft.obstacles),
        ("lamps", running.lights, draft.lights),
        ("objects", running.objects, draft.objects),
    ):
        if _rounded_things(a) != _rounded_things(b):
            out.append(what)
    return out


def _rounded_things(things: Any) -> list[str]:
    return [edit.rounded_text(t) for t in things]


def _speed(value: Any) -> float:
    (speed,) = _finite(value)
    if not MIN_SPEED <= speed <= MAX_SPEED:
        raise ViewCommandError(f"speed must be {MIN_SPEED:g}..{MAX_SPEED:g} x real time")
    return speed


class ServerControls(Controls):
    """A firmware server's controls (``firmware_emu.server.Server``)."""

    def __init__(
        self,
        server: Server,
        scenario: Scenario,
        steering: Steering | None = None,
        speed: float | None = 1.0,
        autopilot: AutopilotFactory | None = None,
    ) -> None:
        """``autopilot(server, goals)``: what runs the page's built-in controllers on an
        idle table (:class:`khsim.integration.autopilot.Autopilot`, given by the command
        line; the view itself knows no client of the links)."""
        super().__init__(scenario, steering)
        self.server = server
        self.realtime = server.clock.kind == "realtime"
        self.throttle: Throttle | None = None
        self._undo: Callable[[], None] | None = None
        self.autopilot: Any = None
        if steering is None and autopilot is not None:  # an idle table: the page may start one
            self.autopilot = autopilot(server, self._goals)
        if not self.realtime:
            from khsim.sinks.recording.session import chain_hook

            self.throttle = Throttle(speed)
            throttle = self.throttle
            self._undo = chain_hook(server, "on_step", lambda sim: throttle(sim.time))

    def capabilities(self) -> dict[str, bool]:
        caps = super().capabilities()
        caps.update(pause=True, step=True, speed=True, teleport=True)
        caps["drive"] = self.steering is None  # a planned run's executive holds every link
        caps["start"] = self.autopilot is not None
        return caps

    def note(self) -> str:
        if self.steering is not None:
            return "planned run: the executive drives every robot; pause and '.' act between planner steps"
        return "keys drive the selected robot while no client holds its link"

    def controllers(self) -> tuple[str, ...]:
        return tuple(self.autopilot.controllers) if self.autopilot is not None else ()

    def status(self) -> JSON:
        paused = self.server.paused or bool(self.steering and self.steering.paused)
        if self.realtime:
            speed = float(getattr(self.server.clock, "speedup", 1.0))
        else:
            speed = self.throttle.speed if self.throttle else None
        running = self.autopilot.running if self.autopilot is not None else None
        return {
            "paused": paused,
            "speed": speed,
            "step_unit": self._step_unit(),
            "controller": running,
        }

    def _goals(self) -> list[Any]:
        return [r.goal for r in self.goal_scenario.robots]

    def start(self, controller: Any) -> str:
        try:
            return self.autopilot.start(controller)
        except KhsimError as err:
            raise ViewCommandError(str(err)) from None

    def stop(self) -> str:
        try:
            return self.autopilot.stop()
        except KhsimError as err:
            raise ViewCommandError(str(err)) from None

    def held(self) -> np.ndarray | None:
        links = list(self.server.links)
        return np.array([bool(lk.transport.connected) for lk in links], dtype=np.uint8)

    def pause(self) -> None:
        (self.steering.pause if self.steering else self.server.pause)()

    def resume(self) -> None:
        (self.steering.resume if self.steering else self.server.resume)()

    def step(self, n: int) -> None:
        if self.steering is not None:
            self.steering.step()
            return
        try:
            self.server.step_ticks(n)
        except KhsimError as err:
            raise ViewCommandError(str(err)) from None

    def set_speed(self, speed: float | None) -> None:
        if self.realtime:
            if speed is None:
                speed = MAX_SPEED
            try:
                self.server.set_speedup(speed)
            except KhsimError as err:
                raise ViewCommandError(str(err)) from None
            return
        assert self.throttle is not None
        self.throttle.set(speed)
        shown = "as fast as it goes" if speed is None else f"at most {speed:g}x real time"
        events.emit("speedup", f"virtual clock paced {shown} (by the view)")

    def teleport(self, i: int, x: float, y: float, heading: float) -> None:
        try:
            self.server.teleport(i, x, y, heading)
        except KhsimError as err:
            raise ViewCommandError(str(err)) from None

    def drive(self, i: int, left: int, right: int) -> None:
        try:
            self.server.drive(i, left, right)
        except KhsimError as err:
            raise ViewCommandError(str(err)) from None

    def close(self) -> None:
        if self.autopilot is not None:
            self.autopilot.close()
        if self._undo is not None:
            self._undo()
            self._undo = None


class LoopControls(Controls):
    """A loop that steps its own simulation (``khsim run``'s wander), through its
    :class:`khsim.sinks.live.loop_control.LoopControl`: the very object Foxglove's controls
    call, so a pause, a single step or a pace set from any viewer is the run's one state,
    seen the same by every browser tab and by Foxglove."""

    def __init__(self, loop: LoopControl, scenario: Scenario) -> None:
        super().__init__(scenario)
        self.loop = loop

    def capabilities(self) -> dict[str, bool]:
        caps = super().capabilities()
        caps.update(pause=True, step=True, speed=True, teleport=True)
        return caps

    def note(self) -> str:
        return "wander run: every robot steers itself (no manual drive)"

    def status(self) -> JSON:
        return {"paused": bool(self.loop.paused), "speed": self.loop.speedup, "step_unit": "tick"}

    def pause(self) -> None:
        self.loop.pause()

    def resume(self) -> None:
        self.loop.resume()

    def step(self, n: int) -> None:
        self._checked(self.loop.step_ticks, n)

    def set_speed(self, speed: float | None) -> None:
        self._checked(self.loop.set_speedup, speed)

    def teleport(self, i: int, x: float, y: float, heading: float) -> None:
        self._checked(self.loop.teleport, i, x, y, heading)

    @staticmethod
    def _checked(fn: Callable[..., Any], *args: Any) -> Any:
        try:
            return fn(*args)
        except KhsimError as err:
            raise ViewCommandError(str(err)) from None
