"""The envs' compiled per-period arithmetic against the plain forms it replaces: the
odometry of ``planner.hil.odometry.Odometry``, the goal distances, the goal task's
observation rows. Tolerances, not bits: numpy's trigonometry may differ from the C
library's in the last place on other CPUs."""

from __future__ import annotations

import math

import numpy as np

from khsim.base.body import MM_PER_PULSE
from khsim.rl import tasks
from khsim.rl.episodes import goal_distances, odometry_update
from planner.hil.odometry import Odometry


def test_odometry_follows_the_hil_clients_dead_reckoning() -> None:
    """Six robots, 400 periods of random counter steps (turns on the spot, arcs, backing
    up): every pose within 1e-9 mm and rad of ``Odometry.update`` fed the same counts."""
    rng = np.random.default_rng(4)
    n = 6
    start = np.column_stack((rng.uniform(0, 1000, (n, 2)), rng.uniform(-3, 3, n)))
    estimate, counted = start.copy(), np.zeros((n, 2))
    clients = [Odometry(*row, last_counts=(0, 0)) for row in start.tolist()]
    counts = np.zeros((n, 2), np.int64)
    for _ in range(400):
        counts += rng.integers(-300, 300, (n, 2))
        odometry_update(estimate, counted, counts, MM_PER_PULSE)
        for k, client in enumerate(clients):
            client.update((int(counts[k, 0]), int(counts[k, 1])))
    assert np.array_equal(counted, counts.astype(float))
    want = np.array([c.pose for c in clients])
    assert np.abs(estimate - want).max() < 1e-9
    assert (np.abs(estimate[:, 2]) <= math.pi).all()


def test_goal_distances_are_from_the_table_frame() -> None:
    rng = np.random.default_rng(5)
    world = rng.uniform(0, 3000, (9, 3))
    shift = np.zeros((9, 3))
    shift[:, :2] = rng.uniform(0, 2000, (9, 2))
    goals = rng.uniform(0, 1000, (9, 2))
    want = np.hypot(*((world - shift)[:, :2] - goals).T)
    assert np.allclose(goal_distances(world, shift, goals), want, rtol=0, atol=1e-9)


def test_the_goal_observation_holds_the_readings_and_the_goal_terms() -> None:
    """Rows of 20: proximity, ambient, wheels, then ``goal_terms``' bearing and distance
    (the distance capped), as float32."""
    rng = np.random.default_rng(6)
    n = 7
    prox = rng.integers(0, 1024, (n, 8))
    amb = rng.integers(0, 1024, (n, 8))
    wheels = rng.uniform(-200, 200, (n, 2))
    estimate = np.column_stack((rng.uniform(0, 2000, (n, 2)), rng.uniform(-3, 3, n)))
    goals = rng.uniform(0, 2000, (n, 2))
    goals[0] = estimate[0, :2] + (tasks.MAX_DISTANCE_MM * 2, 0.0)  # far: capped
    obs = tasks.observation("goal", prox, amb, wheels, estimate, goals)
    assert obs.dtype == np.float32 and obs.shape == (n, tasks.obs_size("goal"))
    bearing, distance = tasks.goal_terms(estimate, goals)
    want = np.column_stack((prox, amb, wheels, bearing, distance)).astype(np.float32)
    assert np.array_equal(obs[:, :16], want[:, :16])
    assert np.allclose(obs[:, 16:], want[:, 16:], rtol=1e-6, atol=1e-6)
    assert obs[0, 19] == np.float32(tasks.MAX_DISTANCE_MM)


def test_goal_rewards_are_progress_bonus_and_penalty() -> None:
    """Progress per 100 mm, +10 on arriving (a live robot within 50 mm), -10 on a
    contact; arrivals and contacts end the episode: numpy's formula within 1e-12."""
    rng = np.random.default_rng(7)
    n = 64
    before = rng.uniform(0, 400, n)
    after = np.clip(before + rng.uniform(-60, 60, n), 0, None)
    after[:8] = rng.uniform(0, tasks.GOAL_RADIUS_MM, 8)  # some arrive
    hit, live = rng.random(n) < 0.2, rng.random(n) < 0.8
    live[:4], live[4:8], hit[:2] = True, False, True  # arrivals; not live; a hit on arrival
    rew, terminated = tasks.goal_rewards(before, after, hit, live)
    arrived = (after < tasks.GOAL_RADIUS_MM) & live
    want = (before - after) / tasks.PROGRESS_MM
    want = want + tasks.GOAL_BONUS * arrived - tasks.COLLISION_PENALTY * hit
    assert np.allclose(rew, want, rtol=0, atol=1e-12)
    assert np.array_equal(terminated, hit | arrived)
    assert arrived[:4].all() and not arrived[4:8].any()
