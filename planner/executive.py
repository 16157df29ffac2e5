"""The HIL executive: carries out planned waypoints on robots over their serial links.

It talks to robots only through :class:`planner.khepera.Khepera` (never through the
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
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from khsim.body import (
    BODY_RADIUS_MM,
    CONTROL_DT,
    MM_PER_PULSE,
    SENSE_DT,
    SPEED_UNIT_MM_S,
    WHEEL_BASE_MM,
)
from khsim.errors import KhsimError
from planner.geometry import swept_distance
from planner.interrupts import deferred_interrupts
from planner.known_map import bumper_sees
from planner.odometry import Odometry, wrap_angle

BITS_PER_CHAR = 11  # 8N2 serial line: start + 8 data + 2 stop bits
J_ACC_UNIT_MM_S2 = 3.125  # one J acceleration unit (docs/serial-protocol.md)
CLOCKS = ("realtime", "virtual")
# The bumper's envelope. Reach: the front sensors pass their threshold 20-25 mm from a
# white wall (khsim's calibrated IR model, the real robot's data); 15 mm leaves a margin.
BUMPER_REACH_MM = 15.0
# How fast D,0,0 stops the wheels: the emulator's speed-mode ramp, 1 speed unit per tick
# (firmware_emu.decisions.SPEED_MODE_ACC_PER_TICK); measure it on a real robot.
STOP_DECEL_MM_S2 = 800.0
N_EXCHANGE_CHARS = 3 + 8 * 4 + 7 + 2  # "N\r" + "n," 8 readings of up to 4 digits + "\r\n"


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
    max_steps: int = 400
    clock: str = "realtime"  # the far end's clock: "realtime" or "virtual" (see module doc)
    baud: int = 9600  # line speed, for the line-time estimate (virtual clock)
    settle_margin_s: float = 0.03  # wait this much beyond a move's predicted end
    give_up_factor: float = 4.0  # a move taking this many times its prediction (+2 s) fails
    max_idle_steps: int = 25  # end the run after this many steps in which no robot moved


@dataclass
class RobotReport:
    """One robot's account of a run, all from odometry."""

    final_pose: tuple[float, float, float]
    goal: tuple[float, float] | None
    path_length_mm: float = 0.0
    turns: int = 0
    safety_stops: int = 0  # drives stopped by the IR bumper (D,0,0)
    withheld: int = 0  # drives not started: the bumper still saw something ahead
    blocked: bool = False  # the last drive ended in a safety stop

    @property
    def goal_error_mm(self) -> float | None:
        if self.goal is None:
            return None
        return math.hypot(self.final_pose[0] - self.goal[0], self.final_pose[1] - self.goal[1])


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


StepCallback = Callable[[int, NDArray[np.float64], NDArray[np.float64], dict[str, Any]], Any]


@dataclass
class _Motion:
    end: float  # predicted end, on the pacer's clock
    give_up: float
    stopping: bool = False
    next_ir: float = 0.0  # when N is worth asking again (the IR refreshes every 20 ms)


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
            self.line_time += (len(command) + 1 + len(reply) + 2) * BITS_PER_CHAR / self.baud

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


def bumper_speed(n_robots: int, baud: int, cap: int = 20) -> int:
    """Fastest J drive speed (pulses / 10 ms) from which the IR bumper stops in its reach.

    Between two ``N`` polls of a robot the executive polls every other driving robot, so
    a robot is looked at every ``n_robots x`` (one ``N`` exchange's wire time), and what
    it sees may be one 20 ms sensing period old: the reaction time ``T`` is their sum.
    Then ``D,0,0`` ramps the wheels down at ``STOP_DECEL_MM_S2``. The speed ``v`` solves
    ``v T + v^2 / (2 a) = BUMPER_REACH_MM``.
    """
    t = SENSE_DT + (0.0 if baud <= 0 else n_robots * N_EXCHANGE_CHARS * BITS_PER_CHAR / baud)
    a = STOP_DECEL_MM_S2
    v = a * (-t + math.sqrt(t * t + 2.0 * BUMPER_REACH_MM / a))
    return int(max(1, min(cap, math.floor(v / SPEED_UNIT_MM_S))))


def synchronised_profiles(
    distances: Sequence[float], speed: int, acceleration: int
) -> list[tuple[int, int]]:
    """J ``(max_speed, acc)`` per move so that all moves take as long as the longest.

    The planner checks its moves for contact as if all robots moved in straight lines
    over the same interval (the paper's step model); robots with equal profiles but
    different distances would not (the short move ends first). Scaling each robot's
    profile by its share of the longest move keeps every robot at the same fraction of
    its move at every instant. J takes integers, so the speed is rounded and the
    acceleration (fine-grained) is solved for to match the duration.
    """
    d_max = max((abs(d) for d in distances), default=0)
    if d_max == 0:
        return [(speed, acceleration)] * len(distances)
    span = profile_seconds(d_max, speed, acceleration) / CONTROL_DT  # ticks
    unit = J_ACC_UNIT_MM_S2 * CONTROL_DT * CONTROL_DT / MM_PER_PULSE  # pulses / tick^2
    out = []
    for d in distances:
        d = abs(d)
        if d == 0 or d == d_max:
            out.append((speed, acceleration))
            continue
        v = max(1, round(speed * d / d_max))
        acc = v / (span - d / v) if span > d / v else 4.0 * d / span**2
        if d < v * v / acc:  # the profile never reaches v: a triangle of the same span
            acc = 4.0 * d / span**2
        out.append((v, int(min(255, max(1, round(acc / unit))))))
    return out


def profile_seconds(distance_pulses: float, max_speed: int, acceleration: int) -> float:
    """Duration of a trapezoidal J move of ``distance_pulses`` (s)."""
    d = abs(distance_pulses)
    if d == 0:
        return 0.0
    acc = acceleration * J_ACC_UNIT_MM_S2 * CONTROL_DT * CONTROL_DT / MM_PER_PULSE  # /tick^2
    v = max(max_speed, 1)
    ticks = d / v + v / acc if d >= v * v / acc else 2.0 * math.sqrt(d / acc)
    return ticks * CONTROL_DT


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
        self.known_map = known_map  # planner.known_map.KnownMap: walls the bumper ignores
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

    # -- the run ---------------------------------------------------------------------------
    def run(self) -> ExecutionResult:
        """Plan and execute steps until every robot is at its goal or ``max_steps``."""
        idle = 0
        try:
            self._setup()
            for step in range(1, self.config.max_steps + 1):
                positions = self.positions()
                if bool(np.all(self.planner.at_goal(positions))):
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

    def result(self, interrupted: bool = False) -> ExecutionResult:
        """The run so far as an :class:`ExecutionResult`."""
        positions = self.positions()
        at_goal = [bool(b) for b in np.asarray(self.planner.at_goal(positions))]
        for report, odo in zip(self.reports, self.odometry, strict=True):
            report.final_pose = odo.pose
        return ExecutionResult(
            steps=self.steps,
            success=all(at_goal) and not interrupted,
            at_goal=at_goal,
            robots=self.reports,
            trajectory=list(self.trajectory),
            min_separation_mm=self.min_separation,
            exchanges=sum(self.exchanges.values()),
            exchanges_by_command=dict(self.exchanges),
            line_time_s=self.pacer.line_time,
            interrupted=interrupted,
            stalled=self.stalled,
        )

    def stop_all(self) -> None:
        """``D,0,0`` to every robot, ignoring robots that do not answer."""
        for i in range(len(self.robots)):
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
            others = np.array([[o.x, o.y] for j, o in enumerate(self.odometry) if j != i])
            explained = self.known_map.explained(self.odometry[i].pose, others.reshape(-1, 2))
        return bumper_sees(readings, self.config.safety_thresholds, explained)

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
        profile = (self.config.turn_speed, self.config.acceleration)
        self._move(deltas, [profile] * len(deltas), watch_ir=False)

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
        profiles = synchronised_profiles(lengths, self.drive_speed, self.config.acceleration)
        self._move(deltas, profiles, watch_ir=True)

    def _move(
        self,
        deltas: Sequence[tuple[int, int] | None],
        profiles: Sequence[tuple[int, int]],
        watch_ir: bool,
    ) -> None:
        """Start relative wheel moves on every robot, then wait for all of them to settle."""
        cfg = self.config
        moves: dict[int, _Motion] = {}
        t0 = self.pacer.now()
        for i, delta in enumerate(deltas):
            if delta is None:
                continue
            counts = self.odometry[i].last_counts
            assert counts is not None  # read in _setup
            self._set_profile(i, profiles[i])
            self._start_move(i, counts[0] + delta[0], counts[1] + delta[1])
            if watch_ir:
                self.reports[i].blocked = False
            span = profile_seconds(max(map(abs, delta)), *profiles[i])
            moves[i] = _Motion(
                t0 + span + cfg.settle_margin_s, t0 + cfg.give_up_factor * span + 2.0
            )
        if not moves:
            return
        started = sorted(moves)
        ir_period = SENSE_DT if self.pacer.clock == "realtime" else 0.0
        while moves:
            asked = False
            for i in list(moves):
                m = moves[i]
                if watch_ir and not m.stopping and self.pacer.now() >= m.next_ir:
                    asked = True
                    m.next_ir = self.pacer.now() + ir_period
                    if self._blocked(i):
                        self._stop(i)
                        self.reports[i].safety_stops += 1
                        self.reports[i].blocked = True
                        m.stopping = True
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
                wake = moves[first].end
                if watch_ir:
                    wake = min([wake] + [m.next_ir for m in moves.values() if not m.stopping])
                if not self.pacer.wait_until(wake) and self._on_target(first):
                    del moves[first]
        self._read_odometry(started)  # robots that did not move: their counters stand


def _finite(v: float) -> float | None:
    return round(v, 2) if math.isfinite(v) else None


def scenario_starts(scenario: Any) -> list[tuple[float, float, float]]:
    """The scenario's start poses as odometry origins (mm, mm, rad)."""
    return [(r.start[0], r.start[1], math.radians(r.start[2])) for r in scenario.robots]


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


def build_planner(
    scenario: Any,
    algorithm: str = "ipso-igsa",
    variant: str = "geodesic",
    seed: int = 0,
    *,
    step_mm: float | None = None,
    margin_mm: float = PLANNING_MARGIN_MM,
    goal_tolerance_mm: float = GOAL_TOLERANCE_MM,
) -> StepPlannerLike:
    """The step planner for driving ``scenario``'s robots on the table (mm).

    ``algorithm``: ``ipso-igsa``, ``ipso``, ``igsa`` (the swarm step planner) or
    ``straight`` (:class:`StraightLinePlanner`). The swarm planner plans for a Khepera II
    (``BODY_RADIUS_MM``) plus ``margin_mm`` of room for execution error, with its default
    step length (one body diameter) unless ``step_mm`` is given.
    """
    missing = [i for i, r in enumerate(scenario.robots) if r.goal is None]
    if missing:
        raise ExecutiveError(f"scenario {scenario.name!r}: robots {missing} have no goal")
    if algorithm == "straight":
        goals = [r.goal for r in scenario.robots]
        return StraightLinePlanner(goals, step_mm or 80.0, goal_tolerance_mm)
    from planner.step_planner import PlannerConfig, StepPlanner

    options: dict[str, Any] = {"radius": BODY_RADIUS_MM + margin_mm, "goal_tol": goal_tolerance_mm}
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
