"""Light rays decided without a cast are not cast (``kernels.light_ray_verdicts``): the
rays it calls clear hit nothing when cast, those it calls blocked hit something, and the
envs observe the same bits without it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import khsim.rl  # noqa: F401  (registers the envs)
from khsim.sim.scenario import load_scenario
from khsim.sim.sensors import kernels
from khsim.sim.simulation import Simulation


def test_light_rays_left_out_hit_nothing_and_those_blocked_hit_something():
    """Robots of the paper's map (a lamp) placed anywhere, over walls, into obstacles and
    into each other: every lit ray the culling calls clear has fraction 1.0 when cast
    against every body, every one it calls blocked has a fraction below 1.0, and it
    decides many of both."""
    scenario = load_scenario("paper-table1")
    sim = Simulation(scenario, seed=1, sensing=False)
    suite, world, n = sim._sensors, sim.world, len(sim.robots)
    rng = np.random.default_rng(0)
    left_out = blocked = 0
    try:
        for trial in range(300):
            x = rng.uniform(-10, scenario.width + 10, n)
            y = rng.uniform(-10, scenario.height + 10, n)
            poses = np.column_stack((x, y, rng.uniform(-np.pi, np.pi, n)))
            if trial % 2:  # pairs pressed together
                poses[1::2, :2] = poses[0:-1:2, :2] + rng.uniform(-75, 75, (n // 2, 2))
            for i in range(n):
                world.set_pose(i, *poses[i])
            lit, start, end, _ = suite._light_rays(poses)
            kept, _, _, shaded = suite._light_to_cast(poses, lit, start, end)
            clear = ~np.isin(lit, kept) & ~np.isin(lit, shaded)
            dark = np.isin(lit, shaded)
            cast = world.ray_fractions(start, end)
            assert (cast[clear] == 1.0).all(), trial
            assert (cast[dark] < 1.0).all(), trial
            left_out += int(clear.sum())
            blocked += int(dark.sum())
    finally:
        sim.close()
    assert left_out > 1000 and blocked > 1000


@pytest.mark.parametrize("lamp_height", [20.0, 70.0, 200.0])
def test_verdicts_hold_among_random_obstacles_under_lamps_of_any_height(lamp_height):
    """The paper's map with 25 more random obstacles (concave ones among them) and the
    lamp moved: rays low enough to be blocked, and high ones passing over the obstacles.
    Every verdict agrees with the cast."""
    from dataclasses import replace

    from khsim.rl.episodes import add_clutter
    from khsim.sim.scenario.model import Light

    scenario = add_clutter(load_scenario("paper-table1"), 25, 1)
    lamp = Light(position=(700.0, 1900.0), height=lamp_height)
    scenario = replace(scenario, lights=(lamp,), text=None)
    sim = Simulation(scenario, seed=1, sensing=False)
    suite, world, n = sim._sensors, sim.world, len(sim.robots)
    rng = np.random.default_rng(11)
    counts = np.zeros(3, np.int64)  # clear, blocked, cast
    try:
        for trial in range(100):
            x = rng.uniform(-10, scenario.width + 10, n)
            y = rng.uniform(-10, scenario.height + 10, n)
            poses = np.column_stack((x, y, rng.uniform(-np.pi, np.pi, n)))
            for i in range(n):
                world.set_pose(i, *poses[i])
            lit, start, end, _ = suite._light_rays(poses)
            kept, _, _, shaded = suite._light_to_cast(poses, lit, start, end)
            dark, cast = np.isin(lit, shaded), np.isin(lit, kept)
            fractions = world.ray_fractions(start, end)
            assert (fractions[~dark & ~cast] == 1.0).all(), trial
            assert (fractions[dark] < 1.0).all(), trial
            counts += (int((~dark & ~cast).sum()), int(dark.sum()), int(cast.sum()))
    finally:
        sim.close()
    assert counts.min() > 100, counts


def _vector_run(steps: int) -> list[bytes]:
    env = gym.make_vec(
        "khsim.rl:KheperaAvoid-v0",
        num_envs=6,
        vectorization_mode="vector_entry_point",
        clutter=8,
        max_speed_mm_s=800.0,
    )
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(3)
    seen = [obs.tobytes()]
    for _ in range(steps):
        obs, rew, term, trunc, _ = env.step(rng.uniform(-1, 1, (6, 2)).astype(np.float32))
        seen += [obs.tobytes(), rew.tobytes(), term.tobytes(), trunc.tobytes()]
    env.close()
    return seen


@pytest.mark.slow
def test_vector_env_observes_the_same_with_every_light_ray_cast(monkeypatch):
    """Tables of different clutter side by side (each table's ambient readings from its
    own lamp, computed by the arena): the same observations and rewards, bit for bit, as
    when every lit ray is cast."""
    culled = _vector_run(150)
    monkeypatch.setattr(
        kernels,
        "light_ray_verdicts",
        lambda start, *rest: (np.arange(len(start)), np.zeros(0, int)),
    )
    assert _vector_run(150) == culled
