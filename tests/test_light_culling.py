"""Light rays that meet nothing are not cast (``kernels.light_rays_to_cast``): the rays
it leaves out hit nothing when cast, and the envs observe the same bits without it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import khsim.rl  # noqa: F401  (registers the envs)
from khsim.sim.scenario import load_scenario
from khsim.sim.sensors import kernels
from khsim.sim.simulation import Simulation


def test_light_rays_left_out_hit_nothing_in_the_full_world():
    """Robots of the paper's map (a lamp) placed anywhere, over walls, into obstacles and
    into each other: every lit ray the culling leaves out has fraction 1.0 when cast
    against every body, and it leaves out some."""
    scenario = load_scenario("paper-table1")
    sim = Simulation(scenario, seed=1, sensing=False)
    suite, world, n = sim._sensors, sim.world, len(sim.robots)
    rng = np.random.default_rng(0)
    left_out = 0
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
            kept, _, _ = suite._light_to_cast(poses, lit, start, end)
            out = ~np.isin(lit, kept)
            assert (world.ray_fractions(start, end)[out] == 1.0).all(), trial
            left_out += int(out.sum())
    finally:
        sim.close()
    assert left_out > 1000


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
        kernels, "light_rays_to_cast", lambda start, *rest: np.ones(len(start), np.bool_)
    )
    assert _vector_run(150) == culled
