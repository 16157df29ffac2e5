"""``khsim bench rl``: agent-steps per second of the learning envs against bare PyBullet.

Cases, each at the default 100 ms control period with seeded random actions:

* ``single``: ``gym.make("khsim.rl:KheperaAvoid-v0")`` (one robot on paper-table1),
  episodes reset as they end;
* ``vector-16``, ``vector-64``, ``vector-256``: the vector entry point of the same task,
  N tables in one world (``gym.make_vec(..., vectorization_mode="vector_entry_point")``);
* ``parallel-paper-table1``: ``khsim.rl.parallel_env()``, six agents to their goals
  (agent-steps: the agents that stepped).

Two rates per env: ``agent_steps_per_s``, the steps of live agents (what a learner gets),
and ``robot_steps_per_s``, the robots stepped (every body of the world, every period). They
differ only for the PettingZoo env, whose world goes on stepping an agent's robot, stopped,
after its episode ended, until the last agent's has.

Beside each, in the same run, **bare** PyBullet driving a fresh world of the same bodies
(the same tiled scenario) with the same rays: per 10 ms tick one ``resetBaseVelocity``
per robot (its turn rate from the same random actions: the robots turn on the spot, so
they touch nothing, as the env's robots mostly do) and one ``stepSimulation``; per
control period one ``getBasePositionAndOrientation`` per robot (what rays from the
robots need) and one ``rayTestBatch`` holding every robot's 24 IR rays and its rays to
the lamps, from the poses the env's robots had half-way through. That is the least a
program driving robots in PyBullet calls: bodies never commanded are not the world the
env steps. ``cost_ratio = bare_agent_steps_per_s / robot_steps_per_s`` (1.0 = nothing
beyond PyBullet's cost): the same bodies stepped for the same periods on both sides (the
bare sides count every robot of every period). The earlier baseline, the bodies resting (10 ``stepSimulation``
and the ray batch per period, nothing commanded or read), is timed too:
``bare_resting_agent_steps_per_s`` and ``cost_ratio_resting``. A third, **steered**, does
per 10 ms tick what any differential-drive simulation in PyBullet must: it reads every
robot's heading (``getBasePositionAndOrientation``: PyBullet takes velocities in the world
frame) and sets its velocity along it (the speed and turn rate of the same random
actions), then steps; the ray batch as above: ``bare_steered_agent_steps_per_s`` and
``cost_ratio_steered``. The robots of the driven baseline turn on the spot, which needs no
heading: no program that drives them forward can do less. So ``cost_ratio_floor =
bare_agent_steps_per_s / bare_steered_agent_steps_per_s`` is the least ``cost_ratio`` an
env whose robots drive along their headings can have. For ``single``, a fourth side,
**gym**: the least Gymnasium env of that robot, wrapped as ``gym.make`` wraps an env
(``OrderEnforcing``, ``PassiveEnvChecker``), whose ``step`` turns the action into the
speed and turn rate on Python floats, does the steered side's ticks and ray batch and
returns the rays' fractions as the observation (:func:`time_gym`):
``bare_gym_agent_steps_per_s`` and ``cost_ratio_gym_floor = bare_agent_steps_per_s /
bare_gym_agent_steps_per_s``, the least ``cost_ratio`` any Gymnasium env of one steered
robot can have. Each side is timed ``--repeat`` times, alternating; the best run counts.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from khsim.base import argtypes
from khsim.sim._pybullet import pb

HELP = "learning envs: agent-steps/s (single, vector 16/64/256, PettingZoo) against bare PyBullet"

CASES = ("single", "vector-16", "vector-64", "vector-256", "parallel-paper-table1")
SEED = 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cases", nargs="+", choices=CASES, default=list(CASES), help="cases (default all)"
    )
    parser.add_argument(
        "--agent-steps",
        type=argtypes.int_in(100, 10_000_000),
        default=6000,
        help="agent-steps timed per case and side, %(type)s (default 6000)",
    )
    parser.add_argument(
        "--repeat", type=argtypes.repeats, default=2, help="timed runs per side, %(type)s"
    )


def _make(case: str):
    import gymnasium as gym

    import khsim.rl

    if case == "single":
        return gym.make("khsim.rl:KheperaAvoid-v0"), 1
    if case.startswith("vector-"):
        n = int(case.split("-")[1])
        env = gym.make_vec(
            "khsim.rl:KheperaAvoid-v0", num_envs=n, vectorization_mode="vector_entry_point"
        )
        return env, n
    return khsim.rl.parallel_env(), 6


def _arena(env):
    return env.unwrapped.episodes.arena if hasattr(env, "unwrapped") else env.episodes.arena


def time_env(case: str, agent_steps: int) -> tuple[tuple[float, float], np.ndarray, object]:
    """Agent-steps and robot-steps per second of the case's env; poses half-way (world
    frame); scenario."""
    env, n = _make(case)
    rng = np.random.default_rng(SEED)
    parallel = case.startswith("parallel")
    periods = max(2, agent_steps // n)
    actions = rng.uniform(-1, 1, (periods, n, 2)).astype(np.float32)
    try:
        if parallel:
            env.reset(seed=SEED)
        else:
            env.reset(seed=SEED)
        arena = _arena(env)
        done, poses, t0 = 0, None, time.perf_counter()
        for k in range(periods):
            if k == periods // 2:
                poses = arena.sim.poses()
            if parallel:
                if not env.agents:
                    env.reset()
                live = list(env.agents)
                env.step({a: actions[k, int(a.split("_")[1])] for a in live})
                done += len(live)
            elif n == 1:
                _, _, term, trunc, _ = env.step(actions[k, 0])
                done += 1
                if term or trunc:
                    env.reset()
            else:
                env.step(actions[k])
                done += n
        wall = time.perf_counter() - t0
        scenario = arena.scenario
        lights = arena.tiles[0].lights, arena.offsets[arena.table_of]
    finally:
        env.close()
    return (done / wall, periods * n / wall), poses, (scenario, lights)


def _bare_rays(poses: np.ndarray, lights, offsets: np.ndarray):
    from khsim.sim.sensors.ambient import AmbientSensors
    from khsim.sim.sensors.ir import IRSensors
    from khsim.sim.world import MM_PER_UNIT, ROBOT_Z_MM

    rng = np.random.default_rng(0)
    start, end = IRSensors(len(poses), ROBOT_Z_MM, rng, rng).rays(poses)
    if lights:
        local = poses.copy()
        local[:, :2] -= offsets
        amb = AmbientSensors(len(poses), lights, ROBOT_Z_MM, rng)
        a, b = amb.rays(local)
        shift = np.zeros((len(poses), 3))
        shift[:, :2] = offsets
        shift = np.repeat(shift, amb.rays_per_robot, axis=0)
        start, end = np.concatenate((start, a + shift)), np.concatenate((end, b + shift))
    return np.ascontiguousarray(start / MM_PER_UNIT), np.ascontiguousarray(end / MM_PER_UNIT)


def _spins(actions: np.ndarray) -> list[list[tuple[float, float, float]]]:
    """Per period, every robot's angular velocity (rad/s) from the random actions, as the
    envs turn them into wheel speeds (``[-1, 1]`` of 200 mm/s)."""
    from khsim.base.body import WHEEL_BASE_MM

    speeds = np.clip(actions, -1.0, 1.0) * 200.0
    omega = (speeds[..., 1] - speeds[..., 0]) / WHEEL_BASE_MM
    return [[(0.0, 0.0, w) for w in row] for row in omega.tolist()]


def _speeds(actions: np.ndarray) -> list[list[float]]:
    """Per period, every robot's forward speed (world units/s) from the random actions."""
    from khsim.sim.world import MM_PER_UNIT

    speeds = np.clip(actions, -1.0, 1.0) * 200.0
    return (0.5 * (speeds[..., 0] + speeds[..., 1]) / MM_PER_UNIT).tolist()


def _steer(ids: list[int], speeds: list[float], spins: list, cid: int) -> None:
    """One tick of differential drive, the least of it: each robot's heading read, its
    velocity set along it, then the physics step."""
    get, reset, cos, sin, atan2 = (
        pb.getBasePositionAndOrientation,
        pb.resetBaseVelocity,
        math.cos,
        math.sin,
        math.atan2,
    )
    for body, v, spin in zip(ids, speeds, spins, strict=True):
        _, (_, _, qz, qw) = get(body, cid)
        h = atan2(qz * qw * 2.0, (qw - qz) * (qw + qz))
        reset(body, (v * cos(h), v * sin(h), 0.0), spin, cid)
    pb.stepSimulation(cid)


def time_bare(
    scenario, lights, poses: np.ndarray, agent_steps: int, mode: str = "driven"
) -> tuple[float, int]:
    """Agent-steps per second of bare PyBullet: per period 10 ticks and one ray batch.
    ``mode``: ``"driven"``, each tick one ``resetBaseVelocity`` per robot (a turn on the
    spot), then ``stepSimulation``, and one pose read per robot per period;
    ``"resting"``, the ticks' ``stepSimulation`` alone; ``"steered"``, each tick every
    robot's heading read and its velocity set along it (:func:`_steer`)."""
    from khsim.sim.world import RAY_BATCH_MAX, World, ray_threads

    n = len(poses)
    a, b = _bare_rays(poses, *lights)
    world = World(scenario)
    try:
        cid = world.client
        for i, (x, y, h) in enumerate(poses.tolist()):
            world.set_pose(i, x, y, h)
        chunks = [
            (a[s : s + RAY_BATCH_MAX], b[s : s + RAY_BATCH_MAX])
            for s in range(0, len(a), RAY_BATCH_MAX)
        ]
        chunks = [(ca, cb, ray_threads(len(ca))) for ca, cb in chunks]
        periods = max(2, agent_steps // n)
        rng = np.random.default_rng(SEED)
        actions = rng.uniform(-1, 1, (periods, n, 2))
        spins, speeds = _spins(actions), _speeds(actions)
        step, ray = pb.stepSimulation, pb.rayTestBatch
        reset, get, ids, still = (
            pb.resetBaseVelocity,
            pb.getBasePositionAndOrientation,
            world.robot_ids,
            (0.0, 0.0, 0.0),
        )
        t0 = time.perf_counter()
        for k in range(periods):
            if mode == "steered":
                for _ in range(10):
                    _steer(ids, speeds[k], spins[k], cid)
            elif mode == "driven":
                motion = list(zip(ids, spins[k], strict=True))
                for _ in range(10):
                    for body, spin in motion:
                        reset(body, still, spin, cid)
                    step(physicsClientId=cid)
                for body in ids:
                    get(body, cid)
            else:
                for _ in range(10):
                    step(physicsClientId=cid)
            for ca, cb, threads in chunks:
                ray(ca, cb, numThreads=threads, physicsClientId=cid)
        wall = time.perf_counter() - t0
    finally:
        world.close()
    return periods * n / wall, len(a)


def _floor_env(world, a: np.ndarray, b: np.ndarray):
    """The least Gymnasium env of ``world``'s one robot (see the module's doc), wrapped."""
    import gymnasium as gym
    from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker

    from khsim.base.body import WHEEL_BASE_MM
    from khsim.sim.world import MM_PER_UNIT

    ids, cid, n = world.robot_ids, world.client, len(a)

    class FloorEnv(gym.Env):
        observation_space = gym.spaces.Box(0.0, 1.0, (n,), np.float64)
        action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.ones(n), {}

        def step(self, action):
            left, right = (min(max(float(x), -1.0), 1.0) * 200.0 for x in action)
            speed, spin = (
                [0.5 * (left + right) / MM_PER_UNIT],
                [(0.0, 0.0, (right - left) / WHEEL_BASE_MM)],
            )
            for _ in range(10):
                _steer(ids, speed, spin, cid)
            hits = pb.rayTestBatch(a, b, numThreads=1, physicsClientId=cid)
            return np.fromiter((h[2] for h in hits), float, n), 0.0, False, False, {}

    return OrderEnforcing(PassiveEnvChecker(FloorEnv()))


def time_gym(scenario, lights, poses: np.ndarray, agent_steps: int) -> float:
    """Agent-steps per second of the least Gymnasium env of one robot (``single``)."""
    from khsim.sim.world import World

    a, b = _bare_rays(poses, *lights)
    world = World(scenario)
    try:
        world.set_pose(0, *poses[0].tolist())
        env = _floor_env(world, a, b)
        env.reset(seed=SEED)
        periods = max(2, agent_steps)
        actions = np.random.default_rng(SEED).uniform(-1, 1, (periods, 2)).astype(np.float32)
        t0 = time.perf_counter()
        for action in actions:
            env.step(action)
        wall = time.perf_counter() - t0
    finally:
        world.close()
    return periods / wall


def measure(case: str, agent_steps: int, repeat: int) -> dict:
    best_agents = best_env = best_bare = best_resting = best_steered = best_gym = 0.0
    rays = 0
    for _ in range(max(1, repeat)):
        (agents, robots), poses, (scenario, lights) = time_env(case, agent_steps)
        if robots > best_env:  # the two rates of one run
            best_agents, best_env = agents, robots
        bare, rays = time_bare(scenario, lights, poses, agent_steps)
        best_bare = max(best_bare, bare)
        resting, _ = time_bare(scenario, lights, poses, agent_steps, mode="resting")
        best_resting = max(best_resting, resting)
        steered, _ = time_bare(scenario, lights, poses, agent_steps, mode="steered")
        best_steered = max(best_steered, steered)
        if case == "single":
            best_gym = max(best_gym, time_gym(scenario, lights, poses, agent_steps))
    row = {
        "case": case,
        "agent_steps_per_s": round(best_agents, 1),
        "robot_steps_per_s": round(best_env, 1),
        "bare_agent_steps_per_s": round(best_bare, 1),
        "cost_ratio": round(best_bare / best_env, 3),
        "bare_resting_agent_steps_per_s": round(best_resting, 1),
        "cost_ratio_resting": round(best_resting / best_env, 3),
        "bare_steered_agent_steps_per_s": round(best_steered, 1),
        "cost_ratio_steered": round(best_steered / best_env, 3),
        "cost_ratio_floor": round(best_bare / best_steered, 3),
        "robots": len(poses),
        "rays_per_period": int(rays),
        "control_period_s": 0.1,
        "agent_steps": agent_steps,
    }
    if best_gym:
        row["bare_gym_agent_steps_per_s"] = round(best_gym, 1)
        row["cost_ratio_gym_floor"] = round(best_bare / best_gym, 3)
    return row


def main(args: argparse.Namespace) -> int:
    if not args.json:
        print(
            f"{'case':<22} {'agent-steps/s':>14} {'robot-steps/s':>14}"
            f" {'bare PyBullet':>14} {'cost':>7}"
            f" {'bare resting':>13} {'cost':>7} {'bare steered':>13} {'cost':>7}"
        )
    for case in args.cases:
        row = measure(case, args.agent_steps, args.repeat)
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            print(
                f"{case:<22} {row['agent_steps_per_s']:>14.0f}"
                f" {row['robot_steps_per_s']:>14.0f}"
                f" {row['bare_agent_steps_per_s']:>14.0f} {row['cost_ratio']:>6.2f}x"
                f" {row['bare_resting_agent_steps_per_s']:>13.0f}"
                f" {row['cost_ratio_resting']:>6.2f}x"
                f" {row['bare_steered_agent_steps_per_s']:>13.0f}"
                f" {row['cost_ratio_steered']:>6.2f}x",
                flush=True,
            )
            _print_floors(row)
    return 0


def _print_floors(row: dict) -> None:
    print(f"{'':<22} floor: driven / steered {row['cost_ratio_floor']:.2f}x", end="")
    if "cost_ratio_gym_floor" in row:
        gym_rate, floor = row["bare_gym_agent_steps_per_s"], row["cost_ratio_gym_floor"]
        print(f"; the least Gymnasium env {gym_rate:.0f}/s, driven / it {floor:.2f}x", end="")
    print(flush=True)
