"""The HIL executive: carries out planned waypoints on robots over their serial links.

It talks to robots only through :class:`planner.hil.khepera.Khepera` (never through the
simulator), so the same code drives emulated robots on ptys and real ones on
``/dev/ttyUSB*``. Each planning step it:

1. asks the step planner for the next waypoint of every robot, from the odometry poses,
2. turns every robot on the spot towards its waypoint (``C`` with the ``J`` profile),
   waiting until ``K`` reports both wheels on target,
3. drives every robot straight to its waypoint the same way, polling ``N`` while it
   moves: a reading of a front sensor at or above ``safety_threshold`` stops that robot
   at once with ``D,0,0`` (a last-resort bumper: the planner keeps robots clear of
   everything it knows; the bumper is for what it does not know),
4. reads every robot's counters (``H``) and updates its odometry.

Motions of all robots are started together and awaited together, so robots move at the
same time, as on a real table.

Chatter. Every exchange costs wire time (about 20-45 ms each at 9600 baud), so the
executive predicts how long each move takes from the J profile and asks ``K`` only once
that time has passed; ``N`` is polled only while driving (never while turning on the
spot). How it lets time pass depends on the far end's clock (``ExecutiveConfig.clock``):

* ``realtime`` (real robots, ``khsim serve --clock realtime``): it sleeps until the
  predicted end of the earliest move (between ``N`` rounds while driving).
* ``virtual`` (``khsim serve --clock virtual``): simulated time advances only by the wire
  time of exchanges, so sleeping would wait for nothing; instead it counts the wire time
  of its own exchanges (the line time) and, when nothing else needs asking, polls ``K``
  of the robot whose move should end first (which is what moves the clock on).

Either way ``K`` remains the authority: a robot whose predicted time has passed is polled
until it reports on target, and one that never does raises :class:`ExecutiveError`.

Move durations and drive speeds come from :mod:`planner.hil.motion`, the report from
:mod:`planner.hil.result`; :mod:`planner.hil.factory` builds the step planner it drives with.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from khsim.base import events
from khsim.base.body import (
    BODY_RADIUS_MM,
    MM_PER_PULSE,
    SENSE_DT,
    WHEEL_BASE_MM,
)
from khsim.base.errors import KhsimError
from khsim.base.geometry import point_segment_distance
from khsim.base.pacing import DEFAULT_BAUD, wire_time
from khsim.base.signals import deferred_interrupts
from planner.geometry import swept_distance
from planner.hil.khepera import KheperaLinkFailure
from planner.hil.known_map import bumper_sees
from planner.hil.motion import (
    Pace,
    bumper_speed,
    profile_seconds,
    synchronised_moves,
    travelled_pulses,
)
from planner.hil.odometry import Odometry, wrap_angle
from planner.hil.result import ExecutionResult, LinkLoss, RobotReport
from planner.names import MAX_STEPS

CLOCKS = ("realtime", "virtual")


class ExecutiveError(KhsimError):
    """The executive cannot go on (a robot never settles, a planner disagreement...)."""


class StepPlannerLike(Protocol):
    """What the executive needs of a step planner (positions in mm, ``(n, 2)``)."""

    def next_waypoints(self, positions: NDArray[np.float64]) -> NDArray[np.float64]:
        """The next waypoint ``(n, 2)`` of every robot (a robot at its goal stays put)."""
        ...

    def at_goal(self, positions: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Which robots are within the planner's tolerance of their goals."""
        ...


@dataclass
class ExecutiveConfig:
    """How the executive drives. Speeds in the BIOS's units (pulses per 10 ms)."""

    # J max speed while driving; None: the fastest the bumper can stop from in its reach
    # at this link's IR polling rate (see ``bumper_speed``), at most ``turn_speed``.
    drive_speed: int | None = None
    turn_speed: int = 20  # J max speed while turning on the spot (160 mm/s, BIOS default)
    acceleration: int = 128  # J profile acceleration, 3.125 mm/s^2 units (400 mm/s^2)
    # IR reading per sensor (in N's order) that stops a driving robot; 0: not watched.
    # Front pair (±10°): ~200 is 15-20 mm from a wall; the ±45° pair: ~400, which a
    # wall passed alongside or a teammate passing close by does not reach.
    safety_thresholds: tuple[int, ...] = (0, 300, 150, 150, 300, 0, 0, 0)
    turn_tolerance_rad: float = math.radians(1.0)  # smaller heading errors are not turned
    min_move_mm: float = 0.5  # shorter drives are skipped
    max_steps: int = MAX_STEPS
    clock: str = "realtime"  # the far end's clock: "realtime" or "virtual" (see module doc)
    baud: int = DEFAULT_BAUD  # line speed, for the line-time estimate (virtual clock)
    settle_margin_s: float = 0.03  # wait this much beyond a move's predicted end
    give_up_factor: float = 4.0  # a move taking this many times its prediction (+2 s) fails
    max_idle_steps: int = 25  # end the run after this many steps in which no robot moved


StepCallback = Callable[[int, NDArray[np.float64], NDArray[np.float64], dict[str, Any]], Any]


@dataclass
class _Motion:
    end: float  # predicted end, on the pacer's clock
    give_up: float
    stopping: bool = False
    next_ir: float = 0.0  # when N is worth asking again (the IR refreshes every 20 ms)


# A robot the bumper stopped holds every drive whose rest passes closer than two bodies
# and this (the planning margin on both robots' sides, PLANNING_MARGIN_MM).
HOLD_CLEARANCE_MM = 6.0


@dataclass
class _Drive:
    """A drive under way: where it started, along which heading, when, how far, at what
    pace; the executive's prediction of where the robot is between two ``H`` reads."""

    x: float
    y: float
    heading: float
    start: float  # on the pacer's clock
    pulses: int
    pace: Pace

    def position(self, now: float) -> tuple[float, float]:
        s = travelled_pulses(now - self.start, self.pulses, self.pace) * MM_PER_PULSE
        return self.x + s * math.cos(self.heading), self.y + s * math.sin(self.heading)

    def target(self) -> tuple[float, float]:
        s = self.pulses * MM_PER_PULSE
        return self.x + s * math.cos(self.heading), self.y + s * math.sin(self.heading)


class Pacer:
    """The executive's sense of time: wall time (realtime) or summed wire time (virtual)."""

    def __init__(self, clock: str, baud: int) -> None:
        if clock not in CLOCKS:
            raise ExecutiveError(f"unknown clock {clock!r}: choose one of {', '.join(CLOCKS)}")
        if clock == "virtual" and baud <= 0:
            raise ExecutiveError("the virtual clock needs the line's baud rate (> 0)")
        self.clock = clock
        self.baud = baud
        self.line_time = 0.0  # wire time of every exchange so far
        self._t0 = time.monotonic()

    def charge(self, command: str, reply: str) -> None:
        """Count one exchange (without terminators: ``\\r`` out, ``\\r\\n`` back)."""
        if self.baud > 0:
            self.line_time += wire_time(len(command) + 1, len(reply) + 2, self.baud)

    def now(self) -> float:
        if self.clock == "virtual":
            return self.line_time
        return time.monotonic() - self._t0

    def wait_until(self, t: float) -> bool:
        """Let time pass until ``t``; False if it cannot (virtual: only exchanges move it)."""
        if self.clock == "virtual":
            return False
        delay = t - self.now()
        if delay > 0:
            time.sleep(delay)
        return True


class Executive:
    """Drives ``robots`` (Khepera drivers, one per scenario robot) with ``planner``.

    ``starts`` are the robots' initial poses (mm, mm, rad): odometry starts there.
    ``goals`` (optional, per robot) are only used for the report's goal errors.
    ``on_step(step, positions, waypoints, info)`` is called after every step: positions
    are where the planner planned from (odometry, ``(n, 2)``), waypoints what it chose,
    ``info`` holds ``arrived`` (odometry after the move), ``at_goal``, ``safety_stops``,
    and whatever the planner reports about the step (``best_fitness``, ``optimiser``).
    """

    def __init__(
        self,
        robots: Sequence[Any],
        starts: Sequence[tuple[float, float, float]],
        planner: StepPlannerLike,
        config: ExecutiveConfig | None = None,
        on_step: StepCallback | None = None,
        goals: Sequence[tuple[float, float] | None] | None = None,
        known_map: Any = None,
    ) -> None:
        if len(robots) != len(starts):
            raise ExecutiveError(f"{len(robots)} robots but {len(starts)} start poses")
        self.robots = list(robots)
        self.planner = planner
        self.config = config or ExecutiveConfig()
        self.on_step = on_step
        self.known_map = known_map  # planner.hil.known_map.KnownMap: walls the bumper ignores
        self.odometry = [Odometry(float(x), float(y), float(h)) for x, y, h in starts]
        self.goals = list(goals) if goals is not None else [None] * len(robots)
        self.reports = [
            RobotReport(o.pose, g) for o, g in zip(self.odometry, self.goals, strict=True)
        ]
        self.pacer = Pacer(self.config.clock, self.config.baud)
        self.drive_speed = self.config.drive_speed or bumper_speed(
            len(self.robots), self.config.baud, self.config.turn_speed
        )
        self._profiles: list[tuple[int, int] | None] = [None] * len(self.robots)  # last J
        self.exchanges: dict[str, int] = {}
        self.trajectory: list[NDArray[np.float64]] = []
        self.min_separation = math.inf
        self.steps = 0
        self.stalled = False  # the run ended because nothing moved for max_idle_steps
        self._arrived: set[int] = set()  # robots reported at their goal (events)
        self._drives: dict[int, _Drive] = {}  # the drives under way, while a step drives

    # -- the run ---------------------------------------------------------------------------
    def run(self) -> ExecutionResult:
        """Plan and execute steps until every robot is at its goal or ``max_steps``."""
        idle = 0
        try:
            self._setup()
            for step in range(1, self.config.max_steps + 1):
                positions = self.positions()
                at_goal = np.asarray(self.planner.at_goal(positions), dtype=bool)
                self._report_arrivals(at_goal)
                if bool(np.all(at_goal)):
                    break
                self.steps = step
                with deferred_interrupts():  # Ctrl-C lands between steps, not in a kernel
                    waypoints = np.asarray(self.planner.next_waypoints(positions), dtype=float)
                self.execute_step(waypoints)
                if self.on_step is not None:
                    self.on_step(step, positions, waypoints, self._step_info())
                moved = np.hypot(*(self.positions() - positions).T).max()
                idle = 0 if moved >= self.config.min_move_mm else idle + 1
                if idle >= self.config.max_idle_steps:
                    self.stalled = True
                    break
        except KeyboardInterrupt:
            self.stop_all()
            return self.result(interrupted=True)
        except KheperaLinkFailure as err:  # a robot vanished or went mute: stop the others
            lost = self._robot_of(err)
            self.stop_all(skip=lost)
            return self.result(link_lost=LinkLoss(lost, err.port, str(err)))
        except BaseException:
            self.stop_all()  # a link or planner failure: leave no robot driving
            raise
        return self.result()

    def execute_step(self, waypoints: NDArray[np.float64]) -> None:
        """Turn every robot towards its waypoint, then drive it there."""
        waypoints = np.asarray(waypoints, dtype=float).reshape(len(self.robots), 2)
        self._turn_towards(waypoints)
        self._note_positions()
        before = self.positions()
        self._drive_to(waypoints)
        after = self.positions()
        self._note_positions(before)
        for report, a, b in zip(self.reports, before, after, strict=True):
            report.path_length_mm += float(np.hypot(*(b - a)))
        self.trajectory.append(after)

    def _report_arrivals(self, at_goal: NDArray[np.bool_]) -> None:
        """A ``goal_reached`` event for each robot at its goal for the first time."""
        for i in np.flatnonzero(at_goal):
            if int(i) not in self._arrived:
                self._arrived.add(int(i))
                events.emit("goal_reached", f"reached its goal after {self.steps} steps", int(i))

    def _robot_of(self, err: KheperaLinkFailure) -> int | None:
        """Which robot's link failed (by the port the driver names)."""
        ports = [getattr(r, "port_name", None) for r in self.robots]
        return ports.index(err.port) if err.port in ports else None

    def result(
        self, interrupted: bool = False, link_lost: LinkLoss | None = None
    ) -> ExecutionResult:
        """The run so far as an :class:`ExecutionResult`."""
        positions = self.positions()
        at_goal = [bool(b) for b in np.asarray(self.planner.at_goal(positions))]
        self._report_arrivals(np.asarray(at_goal, dtype=bool))
        for report, odo in zip(self.reports, self.odometry, strict=True):
            report.final_pose = odo.pose
        self._goals_in_force()
        return ExecutionResult(
            steps=self.steps,
            success=all(at_goal) and not interrupted and link_lost is None,
            at_goal=at_goal,
            robots=self.reports,
            trajectory=list(self.trajectory),
            min_separation_mm=self.min_separation,
            exchanges=sum(self.exchanges.values()),
            exchanges_by_command=dict(self.exchanges),
            line_time_s=self.pacer.line_time,
            interrupted=interrupted,
            stalled=self.stalled,
            link_lost=link_lost,
        )

    def _goals_in_force(self) -> None:
        """The report's goals are the planner's at the end: a goal changed during the run
        (from a live view) is the one the robot is judged against."""
        current = getattr(self.planner, "current_goals", None)
        if not callable(current):
            return
        for report, goal in zip(self.reports, current(), strict=True):
            if goal is not None and report.goal is not None:
                report.goal = (float(goal[0]), float(goal[1]))

    def stop_all(self, skip: int | None = None) -> None:
        """``D,0,0`` to every robot (but ``skip``), ignoring robots that do not answer."""
        for i in range(len(self.robots)):
            if i == skip:
                continue
            with contextlib.suppress(Exception):  # stopping the others matters more
                self._stop(i)

    def poses(self) -> list[tuple[float, float, float]]:
        """Odometry poses (mm, mm, rad)."""
        return [o.pose for o in self.odometry]

    def positions(self) -> NDArray[np.float64]:
        """Odometry positions ``(n, 2)``, mm."""
        return np.array([[o.x, o.y] for o in self.odometry])

    # -- bookkeeping -----------------------------------------------------------------------
    def _setup(self) -> None:
        self._read_odometry()
        self.trajectory.append(self.positions())
        self._note_positions()

    def _step_info(self) -> dict[str, Any]:
        positions = self.positions()
        info: dict[str, Any] = {
            "arrived": positions,
            "poses": self.poses(),
            "at_goal": np.asarray(self.planner.at_goal(positions), dtype=bool),
            "safety_stops": [r.safety_stops for r in self.reports],
        }
        extra = getattr(self.planner, "last_info", None)
        if isinstance(extra, dict):
            info.update(extra)
        return info

    def _note_positions(self, before: NDArray[np.float64] | None = None) -> None:
        """Fold the current positions (and the sweep from ``before``) into min separation."""
        p = self.positions()
        n = len(p)
        if n < 2:
            return
        i, j = np.triu_indices(n, 1)
        if before is None:
            d = np.hypot(*(p[i] - p[j]).T)
        else:
            d = swept_distance(before[i], p[i], before[j], p[j])
        self.min_separation = min(self.min_separation, float(d.min()))

    def _count(self, i: int, command: str, reply: str) -> None:
        letter = command[:1]
        self.exchanges[letter] = self.exchanges.get(letter, 0) + 1
        self.pacer.charge(command, reply)

    # -- exchanges (all link traffic goes through these) -----------------------------------
    def _read_odometry(self, which: Sequence[int] | None = None) -> None:
        for i in range(len(self.robots)) if which is None else which:
            left, right = self.robots[i].read_position()
            self._count(i, "H", f"h,{left},{right}")
            self.odometry[i].update((left, right))

    def _start_move(self, i: int, left: int, right: int) -> None:
        self.robots[i].set_position_target(left, right)
        self._count(i, f"C,{left},{right}", "c")

    def _set_profile(self, i: int, profile: tuple[int, int]) -> None:
        if self._profiles[i] != profile:
            self.robots[i].set_profile(*profile)
            self._count(i, f"J,{profile[0]},{profile[1]}", "j")
            self._profiles[i] = profile

    def _on_target(self, i: int) -> bool:
        status = self.robots[i].read_status()
        self._count(i, "K", "k," + ",".join(str(int(v)) for v in status))
        return bool(status[0]) and bool(status[3])

    def _blocked(self, i: int) -> bool:
        readings = self.robots[i].read_proximity()
        self._count(i, "N", "n," + ",".join(str(v) for v in readings))
        explained = None
        if self.known_map is not None:
            # where the robots are now, by their drives' profiles (the odometry is as old
            # as the step): a teammate passing is known where it is, not where it set out
            now = self.pacer.now()
            xy = [self._where(j, now) for j in range(len(self.robots))]
            others = np.array([p for j, p in enumerate(xy) if j != i]).reshape(-1, 2)
            pose = (*xy[i], self.odometry[i].heading)
            explained = self.known_map.explained(pose, others)
        return bumper_sees(readings, self.config.safety_thresholds, explained)

    def _where(self, i: int, now: float) -> tuple[float, float]:
        """Robot ``i``'s position now: its drive's prediction, or its odometry."""
        drive = self._drives.get(i)
        return drive.position(now) if drive else (self.odometry[i].x, self.odometry[i].y)

    def _hold_behind(
        self, stopped: int, moves: dict[int, _Motion], waiting: dict[int, float]
    ) -> None:
        """After a safety stop, stop (or do not start) every drive whose rest passes where
        the stopped robot stands: the plan had it moving on, out of their way."""
        now = self.pacer.now()
        here = np.asarray(self._where(stopped, now))
        reach = 2.0 * BODY_RADIUS_MM + HOLD_CLEARANCE_MM
        for j in [j for j in (*moves, *waiting) if j != stopped and j in self._drives]:
            drive = self._drives[j]
            rest = np.asarray(drive.position(now)), np.asarray(drive.target())
            if float(point_segment_distance(here, *rest)) >= reach:
                continue
            if j in waiting:
                del waiting[j]
                del self._drives[j]
            elif not moves[j].stopping:
                self._stop(j)
                moves[j].stopping = True
            else:
                continue
            self.reports[j].held += 1
            events.emit("held", f"stopped: robot {stopped} stopped on its way", j)

    def _stop(self, i: int) -> None:
        self.robots[i].set_speed(0, 0)
        self._count(i, "D,0,0", "d")

    # -- motion phases ---------------------------------------------------------------------
    def _turn_towards(self, waypoints: NDArray[np.float64]) -> None:
        deltas: list[tuple[int, int] | None] = []
        for report, odo, wp in zip(self.reports, self.odometry, waypoints, strict=True):
            dx, dy = wp[0] - odo.x, wp[1] - odo.y
            angle = 0.0
            if math.hypot(dx, dy) >= self.config.min_move_mm:
                angle = wrap_angle(math.atan2(dy, dx) - odo.heading)
            arc = round(angle * WHEEL_BASE_MM / 2.0 / MM_PER_PULSE)
            if abs(angle) < self.config.turn_tolerance_rad or arc == 0:
                deltas.append(None)
                continue
            report.turns += 1
            deltas.append((-arc, arc))
        pace = Pace(self.config.turn_speed, self.config.acceleration)
        self._move(deltas, [pace] * len(deltas), watch_ir=False)

    def _drive_to(self, waypoints: NDArray[np.float64]) -> None:
        deltas: list[tuple[int, int] | None] = []
        for odo, wp in zip(self.odometry, waypoints, strict=True):
            dx, dy = wp[0] - odo.x, wp[1] - odo.y
            # drive the projection on the heading: a sub-degree heading error left by the
            # turn must not overshoot the waypoint
            along = dx * math.cos(odo.heading) + dy * math.sin(odo.heading)
            pulses = (
                round(along / MM_PER_PULSE) if math.hypot(dx, dy) >= self.config.min_move_mm else 0
            )
            deltas.append((pulses, pulses) if pulses > 0 else None)
        for i, report in enumerate(self.reports):
            # a robot the bumper stopped last time: look before driving on (the planner
            # does not know what stopped it and may send it the same way again)
            if deltas[i] is not None and report.blocked and self._blocked(i):
                report.withheld += 1
                deltas[i] = None
        lengths = [0 if d is None else d[0] for d in deltas]
        paces = synchronised_moves(
            lengths, self.drive_speed, self.config.acceleration, self._start_offsets(deltas)
        )
        self._move(deltas, paces, watch_ir=True)

    def _start_offsets(self, deltas: Sequence[tuple[int, int] | None]) -> list[float]:
        """Seconds after the first ``C`` of a phase that each robot's ``C`` goes out: the
        wire time of the ``C`` exchanges before it (``_move`` sends them back to back)."""
        offsets, t = [], 0.0
        for i, delta in enumerate(deltas):
            offsets.append(t)
            if delta is not None:
                command = "C,{},{}".format(*self._target(i, delta))
                t += wire_time(len(command) + 1, len("c") + 2, self.config.baud)
        return offsets

    def _target(self, i: int, delta: tuple[int, int]) -> tuple[int, int]:
        """Robot ``i``'s ``C`` target: its counters now plus ``delta``."""
        counts = self.odometry[i].last_counts
        assert counts is not None  # read in _setup
        return counts[0] + delta[0], counts[1] + delta[1]

    def _move(
        self,
        deltas: Sequence[tuple[int, int] | None],
        paces: Sequence[Pace],
        watch_ir: bool,
    ) -> None:
        """Start relative wheel moves on every robot, then wait for all of them to settle.

        Every ``J`` goes out first, then the ``C``'s back to back; a robot whose pace has a
        delay gets its ``C`` that long after its turn, while the others are watched."""
        moves: dict[int, _Motion] = {}
        for i, delta in enumerate(deltas):  # every J first: the C's then go out back to back
            if delta is not None:
                self._set_profile(i, (paces[i].speed, paces[i].acc))
        t0 = self.pacer.now()
        waiting: dict[int, float] = {}  # robot -> when its C is due
        for i, delta in enumerate(deltas):
            if delta is not None and paces[i].delay > 0.0:
                waiting[i] = self.pacer.now() + paces[i].delay
                if watch_ir:  # where it will go: what a safety stop of another checks
                    o = self.odometry[i]
                    self._drives[i] = _Drive(o.x, o.y, o.heading, math.inf, delta[0], paces[i])
            elif delta is not None:
                moves[i] = self._start(i, delta, paces[i], watch_ir)
        if not moves and not waiting:
            return
        started = sorted(set(moves) | set(waiting))
        ir_period = SENSE_DT if self.pacer.clock == "realtime" else 0.0
        while moves or waiting:
            asked = False
            for i in [i for i, due in waiting.items() if self.pacer.now() >= due]:
                del waiting[i]
                moves[i] = self._start(i, deltas[i], paces[i], watch_ir)  # type: ignore[arg-type]
                asked = True
            for i in list(moves):
                m = moves[i]
                if watch_ir and not m.stopping and self.pacer.now() >= m.next_ir:
                    asked = True
                    m.next_ir = self.pacer.now() + ir_period
                    if self._blocked(i):
                        self._stop(i)
                        self.reports[i].safety_stops += 1
                        events.emit("safety_stop", "stopped: something unmapped ahead", i)
                        self.reports[i].blocked = True
                        m.stopping = True
                        self._hold_behind(i, moves, waiting)
                        continue
                if m.stopping or self.pacer.now() >= m.end:
                    asked = True
                    if self._on_target(i):
                        del moves[i]
                    elif self.pacer.now() > m.give_up:
                        raise ExecutiveError(
                            f"robot {i} did not reach its target in "
                            f"{self.pacer.now() - t0:.1f} s (predicted {m.end - t0:.2f} s)"
                        )
            if not asked and moves:
                first = min(moves, key=lambda k: moves[k].end)
                wake = min([moves[first].end, *waiting.values()])
                if watch_ir:
                    wake = min([wake] + [m.next_ir for m in moves.values() if not m.stopping])
                if not self.pacer.wait_until(wake) and self._on_target(first):
                    del moves[first]
            elif not asked and waiting and not self.pacer.wait_until(min(waiting.values())):
                waiting = dict.fromkeys(waiting, self.pacer.now())  # nothing left to pace them by
        self._drives.clear()
        self._read_odometry(started)  # robots that did not move: their counters stand

    def _start(self, i: int, delta: tuple[int, int], pace: Pace, watch_ir: bool) -> _Motion:
        """Send robot ``i``'s ``C`` now; its motion's predicted end and give-up time."""
        now = self.pacer.now()
        self._start_move(i, *self._target(i, delta))
        if watch_ir:  # a drive: straight ahead
            self.reports[i].blocked = False
            o = self.odometry[i]
            self._drives[i] = _Drive(o.x, o.y, o.heading, now, delta[0], pace)
        span = profile_seconds(max(map(abs, delta)), pace.speed, pace.acc)
        now, cfg = self.pacer.now(), self.config
        return _Motion(now + span + cfg.settle_margin_s, now + cfg.give_up_factor * span + 2.0)
