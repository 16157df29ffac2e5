"""Episodes on an :class:`~khsim.rl.arena.Arena`: one per robot, all stepped together.

What a robot's episode holds besides the world: its start and goal, the odometry pose
that its goal terms come from (integrated from the wheel counters, as a serial client
does from ``H`` readings), its step count and its domain randomisation draws (IR gain,
wheel-speed error). :class:`Episodes` is the engine under the single env, the vector
env and the PettingZoo env; they differ only in how many tables and robots it has and
in who resets whom.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from khsim.base.body import BODY_RADIUS_MM, IR_COUNT, MM_PER_PULSE, WHEEL_BASE_MM
from khsim.base.errors import KhsimError
from khsim.rl import tasks
from khsim.rl.arena import Arena
from khsim.sim.scenario import Obstacle, Scenario
from khsim.sim.sensors.ir import quantise

START_CLEARANCE_MM = 15.0  # random starts keep this far from walls, obstacles, robots


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class EnvError(KhsimError):
    """An environment asked for something it cannot be (unknown task, bad option)."""


@dataclass(frozen=True)
class Randomisation:
    """Domain randomisation, drawn per episode (all off by default).

    ``ir_gain``: relative std of a per-sensor gain on the proximity readings;
    ``ir_noise``: extra Gaussian noise on them (reading units), both on top of the
    sensor model's own per-robot gain and noise and re-quantised to its 10-bit steps;
    ``wheel_error``: relative std of a per-wheel speed error (the wheel turns at
    ``command * (1 + e)``; its counter counts what it turned); ``random_start``: start
    poses drawn uniformly over the free space (else the scenario's); ``clutter``: this
    many random obstacles added to the table (the single-table envs draw new ones at
    every reset, the vector env at every seeded reset).
    """

    ir_gain: float = 0.0
    ir_noise: float = 0.0
    wheel_error: float = 0.0
    random_start: bool = False
    clutter: int = 0

    def check(self) -> Randomisation:
        for name in ("ir_gain", "ir_noise", "wheel_error"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1000.0):
                raise EnvError(f"{name} must be a finite number >= 0, not {value}")
        if not 0 <= int(self.clutter) <= 40:
            raise EnvError(f"clutter must be 0..40 obstacles, not {self.clutter}")
        return self


def free_space(table: Scenario, margin: float = START_CLEARANCE_MM):
    """The largest free piece of ``table`` for a robot centre (shapely), or None."""
    from khsim.base.geometry import free_space_components

    parts = free_space_components(
        table.width, table.height, [o.polygon for o in table.obstacles], BODY_RADIUS_MM + margin
    )
    return parts[0] if parts else None


def sample_poses(rng: np.random.Generator, region, n: int, apart_mm: float) -> list:
    """``n`` poses (x, y, heading) uniformly in ``region``, centres ``apart_mm`` apart."""
    import shapely

    x0, y0, x1, y1 = region.bounds
    out: list[tuple[float, float, float]] = []
    for _ in range(20_000):
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        if not shapely.contains_xy(region, x, y):
            continue
        if any(math.hypot(x - a, y - b) < apart_mm for a, b, _ in out):
            continue
        out.append((float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
        if len(out) == n:
            return out
    raise EnvError(f"could not place {n} robots apart on the free space")


def add_clutter(table: Scenario, count: int, seed: int) -> Scenario:
    """``table`` with ``count`` random obstacles (of the clutter generator's kinds) added,
    none within reach of a robot's start or goal."""
    from khsim.sim.scenario.clutter import random_clutter

    if count <= 0:
        return table
    extra = random_clutter(count, 0, seed, table.width, table.height).obstacles
    keep = []
    clear = BODY_RADIUS_MM + 2 * START_CLEARANCE_MM
    points = [r.start[:2] for r in table.robots] + [r.goal for r in table.robots if r.goal]
    for o in extra:
        ring = np.asarray(o.polygon)
        centre, radius = ring.mean(axis=0), np.hypot(*(ring - ring.mean(axis=0)).T).max()
        if all(math.hypot(*(centre - p)) > radius + clear for p in points):
            keep.append(Obstacle(o.polygon, o.height))
    return replace(table, obstacles=table.obstacles + tuple(keep))


def episode_options(
    task: str,
    *,
    ir_gain: float,
    ir_noise: float,
    wheel_error: float,
    random_start: bool | None,
    clutter: int,
    control_period: float,
    max_speed_mm_s: float,
    max_steps: int,
    slip_std: float,
) -> dict:
    """The :class:`Episodes` options an env passes on, its randomisation checked (random
    starts by default for the avoidance task only)."""
    if task == "forage" and clutter:
        raise EnvError("clutter is not an option of the forage task (it could bury objects)")
    start = task == "avoid" if random_start is None else bool(random_start)
    randomise = Randomisation(ir_gain, ir_noise, wheel_error, start, int(clutter)).check()
    return dict(
        control_period=control_period,
        max_speed_mm_s=max_speed_mm_s,
        max_steps=max_steps,
        randomise=randomise,
        slip_std=slip_std,
    )


def check_options(task: str, control_period: float, max_speed_mm_s: float, max_steps: int) -> None:
    """Refuse a task or an option value that no environment can have."""
    if task not in tasks.TASKS:
        raise EnvError(f"unknown task {task!r}: choose one of {', '.join(tasks.TASKS)}")
    if not 0 < max_speed_mm_s <= tasks.MAX_WHEEL_MM_S:
        raise EnvError(f"max_speed_mm_s must be in (0, 1016], not {max_speed_mm_s}")
    if int(max_steps) < 1:
        raise EnvError(f"max_steps must be >= 1, not {max_steps}")
    ticks = round(control_period / 0.01)
    if not (
        math.isfinite(control_period) and ticks >= 1 and abs(ticks * 0.01 - control_period) < 1e-9
    ):
        raise EnvError(
            f"control_period must be a whole number of 10 ms ticks, not {control_period}"
        )


@njit(cache=True)
def odometry_update(estimate: NDArray, counted: NDArray, encoders: NDArray, mm: float) -> None:
    """Odometry poses ``estimate`` ``(n, 3)`` moved by the counter steps from ``counted``
    to ``encoders`` (``(n, 2)``, pulses; ``counted`` then holds them), in place: the
    formula of ``planner.hil.odometry.Odometry`` (its arithmetic, in its order)."""
    for k in range(len(estimate)):
        left = (float(encoders[k, 0]) - counted[k, 0]) * mm
        right = (float(encoders[k, 1]) - counted[k, 1]) * mm
        counted[k, 0], counted[k, 1] = float(encoders[k, 0]), float(encoders[k, 1])
        dist = 0.5 * (left + right)
        dth = (right - left) / WHEEL_BASE_MM
        h = estimate[k, 2]
        mid = h + 0.5 * dth
        estimate[k, 0] += dist * np.cos(mid)
        estimate[k, 1] += dist * np.sin(mid)
        estimate[k, 2] = (h + dth + math.pi) % (2 * math.pi) - math.pi


@njit(cache=True)
def goal_distances(world_poses: NDArray, shift: NDArray, goals: NDArray) -> NDArray:
    """Each robot's true distance to its goal (mm): ``world_poses`` ``(n, 3)`` less
    ``shift`` (its table's offset), against ``goals`` ``(n, 2)`` in the table's frame."""
    out = np.empty(len(goals))
    for k in range(len(goals)):
        dx = (world_poses[k, 0] - shift[k, 0]) - goals[k, 0]
        dy = (world_poses[k, 1] - shift[k, 1]) - goals[k, 1]
        out[k] = np.hypot(dx, dy)
    return out


def _warm_goal_kernels() -> None:
    """Compile the goal task's kernels now (or load them from numba's cache), not at the
    first step."""
    pose, row = np.zeros((1, 3)), np.zeros((1, 2))
    tasks.goal_rewards(np.zeros(1), np.zeros(1), np.zeros(1, np.bool_), np.ones(1, np.bool_))
    odometry_update(pose, row.copy(), np.zeros((1, 2), np.int64), MM_PER_PULSE)
    goal_distances(pose, pose, row)
    readings = np.zeros((1, IR_COUNT), np.int64)
    tasks.observation("goal", readings, readings, row, pose, row)


class Episodes:
    """One episode per robot of ``tiles`` (tables of one size), stepped together.

    ``reset(robots, rng)`` starts new episodes for some robots, ``step(actions)`` runs one
    control period for all and returns observations, rewards, terminations and
    truncations (a robot whose episode is over stays where it is, stopped, until reset).
    """

    def __init__(
        self,
        task: str,
        tiles: list[Scenario],
        seed: int,
        *,
        control_period: float = 0.1,
        max_speed_mm_s: float = 200.0,
        max_steps: int = 600,
        randomise: Randomisation | None = None,
        slip_std: float = 0.0,
    ) -> None:
        check_options(task, control_period, max_speed_mm_s, max_steps)
        self.task = task
        self.randomise = (randomise or Randomisation()).check()
        self.max_speed = float(max_speed_mm_s)
        self.max_steps = int(max_steps)
        self.arena = Arena(tiles, seed, control_period=control_period, slip_std=slip_std)
        n = self.n = self.arena.n
        self.starts = np.array(
            [
                (r.start[0], r.start[1], _wrap(math.radians(r.start[2])))
                for t in tiles
                for r in t.robots
            ]
        ).reshape(n, 3)
        self.goals = np.array(
            [
                r.goal if r.goal is not None else (math.nan, math.nan)
                for t in tiles
                for r in t.robots
            ]
        ).reshape(n, 2)
        if task == "goal" and np.isnan(self.goals).any():
            raise EnvError("the goal task needs a goal for every robot of the scenario")
        self._free = [free_space(t) if self.randomise.random_start else None for t in tiles]
        self.estimate = self.starts.copy()
        self.steps = np.zeros(n, dtype=np.int64)
        self.active = np.zeros(n, dtype=bool)
        self.ir_gain = np.ones((n, IR_COUNT))
        self.wheel_gain = np.ones((n, 2))
        self.distance = np.zeros(n)
        self.fitness = np.zeros(n)  # the episode's summed reward so far
        self._enc = self.arena.encoders().astype(float)
        self._noise_rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])
        self._obs = np.zeros((n, tasks.obs_size(task)), np.float32)
        self.prox = np.zeros((n, IR_COUNT), np.int64)
        tasks.fm_fitness(np.zeros((1, 2)), self.prox[:1], self.max_speed)  # compiled now
        tasks.wheel_commands(np.zeros((1, 2)), self.max_speed)
        if task == "goal":
            _warm_goal_kernels()
        one, no = np.ones(1, np.bool_), np.zeros(1, np.bool_)
        tasks.settle(one, no, np.zeros(1), np.zeros(1, np.int64), 1, np.zeros(1), one.copy())
        self.grippers = None
        if task == "forage":
            if len(tiles) != 1:
                raise EnvError("the forage task runs on one table (its objects are its own)")
            from khsim.rl.forage import Grippers

            self.grippers = Grippers(self.arena.sim)

    # ----------------------------------------------------------------- resets
    def reset(
        self, robots: NDArray, rng: np.random.Generator, observe: bool = True
    ) -> NDArray[np.float32] | None:
        """New episodes for ``robots`` (indices): starts, randomisation draws, odometry;
        returns every robot's observation, sensed now (``observe=False``: nothing, the
        next ``step`` observes)."""
        robots = np.asarray(robots, dtype=np.int64)
        r = self.randomise
        if r.random_start:
            table_of = self.arena.table_of
            for t in np.unique(table_of[robots]):
                mine = robots[table_of[robots] == t]
                stay = np.setdiff1d(np.flatnonzero(table_of == t), mine)
                self.starts[mine] = self._random_starts(int(t), len(mine), stay.tolist(), rng)
        for k in robots.tolist():
            self.arena.place(k, *self.starts[k].tolist())
        m = len(robots)
        self.ir_gain[robots] = 1.0 + r.ir_gain * rng.standard_normal((m, IR_COUNT))
        self.wheel_gain[robots] = 1.0 + r.wheel_error * rng.standard_normal((m, 2))
        self.estimate[robots] = self.starts[robots]
        self.steps[robots] = 0
        self.fitness[robots] = 0.0
        self.active[robots] = True
        self._enc[robots] = self.arena.encoders()[robots]
        self.distance[robots] = self._true_distance()[robots]
        if self.grippers is not None:
            self.grippers.reset(robots)
        return self._observe(np.zeros((self.n, 2))) if observe else None

    def _random_starts(self, table: int, count: int, others: list[int], rng) -> NDArray:
        import shapely

        region = self._free[table]
        if region is None:
            raise EnvError("no free space for a random start on this table")
        for k in others:  # keep away from the table's robots that stay
            x, y, _ = self.arena.poses()[k]
            region = region.difference(shapely.Point(x, y).buffer(2 * BODY_RADIUS_MM + 10))
        return np.array(sample_poses(rng, region, count, 2 * BODY_RADIUS_MM + 10))

    # ----------------------------------------------------------------- stepping
    def step(
        self, actions: NDArray, hold: NDArray | None = None
    ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """One control period for every robot: ``actions`` ``(n, 2)`` in [-1, 1] (rows
        of robots whose episode is over are ignored: they stay stopped). Robots in the
        mask ``hold`` (just reset) stand still: the period is not a step of their episode."""
        live = self.active if hold is None else self.active & ~hold
        if self.grippers is not None:
            self.grippers.command(actions, live)
        speeds = tasks.wheel_commands(actions[:, :2], self.max_speed)
        if self.randomise.wheel_error:
            speeds *= self.wheel_gain
        everyone = live.all()
        if not everyone:
            speeds[~live] = 0.0
        self.arena.step(speeds)
        wheels = self.arena.wheel_speeds()
        goal = self.task == "goal"
        if goal:  # (the avoidance task observes no pose)
            self._odometry()
        obs = self._observe(wheels)
        hit = self.arena.contacts()
        if not everyone:
            hit &= live
        if goal:
            before = self.distance
            self.distance = self._true_distance()
            rew, terminated = tasks.goal_rewards(before, self.distance, hit, live)
        elif self.grippers is not None:  # touching is part of foraging: it ends nothing
            rew, everything_in = self.grippers.rewards(live)
            terminated = live & everything_in
        else:
            rew, terminated = tasks.fm_fitness(wheels, self.prox, self.max_speed), hit
        rew, truncated = tasks.settle(
            live, terminated, rew, self.steps, self.max_steps, self.fitness, self.active
        )
        return obs, rew, terminated, truncated

    def _odometry(self) -> None:
        """Fold this period's counter steps into the odometry poses (the formula of
        ``planner.hil.odometry.Odometry``, for all robots at once)."""
        odometry_update(self.estimate, self._enc, self.arena.encoders(), MM_PER_PULSE)

    def _true_distance(self) -> NDArray[np.float64]:
        if self.task != "goal":
            return np.zeros(self.n)
        return goal_distances(self.arena.sim.poses(), self.arena.shift, self.goals)

    def _observe(self, wheels: NDArray) -> NDArray[np.float32]:
        prox, amb = self.arena.sense()
        r = self.randomise
        if r.ir_gain or r.ir_noise:
            noise = self._noise_rng.standard_normal(prox.shape)
            prox = quantise(prox * self.ir_gain + r.ir_noise * noise)
        self.prox = prox
        gripper = self.grippers.readings() if self.grippers is not None else None
        self._obs = tasks.observation(
            self.task, prox, amb, wheels, self.estimate, self.goals, gripper
        )
        return self._obs

    def close(self) -> None:
        self.arena.close()


class OwnsWorld:
    """What every env of this package owns and closes the same way: its episodes' world
    (``episodes``, rebuilt by the env) and the recorder of its run (``_recorder``)."""

    episodes: Episodes | None = None
    _recorder: Any = None

    def _close_world(self) -> None:
        if self.episodes is not None:
            self.episodes.close()
            self.episodes = None

    def _close_all(self) -> None:
        """The world, then the recording (finalised after the last message)."""
        self._close_world()
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None
