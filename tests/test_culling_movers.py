"""The IR culling with movable bodies on the table: each sensing tick it takes the objects'
and the grippers' discs from the world (``World.movers``), so culled readings are the
readings of casting every ray against every body, bit for bit (tolerance 0), on the
foraging table with robots pushing objects about and their arms and fingers moving."""

from __future__ import annotations

import numpy as np
import pytest

from khsim.sim.scenario import load_scenario
from khsim.sim.simulation import Simulation
from khsim.sim.turrets import gripper as grip


def _drive(sim: Simulation, rng: np.random.Generator, k: int) -> None:
    if k % 40 == 0:
        sim.set_wheel_speeds_array(rng.uniform(-80.0, 260.0, (2, 2)))
    if k % 150 == 0:
        for i in (0, 1):
            arm = grip.ARM_DOWN if (k // 150) % 2 == 0 else grip.ARM_UP
            sim.robots[i].turret("gripper").set_arm(arm)
            sim.robots[i].turret("gripper").set_fingers((k // 300) % 2 == 1)


@pytest.mark.slow
def test_culled_readings_are_every_rays_readings_on_the_foraging_table() -> None:
    scenario = load_scenario("foraging")
    with Simulation(scenario, seed=4) as culled, Simulation(scenario, seed=4) as every:
        every._sensors.cull = False
        rng_a, rng_b = np.random.default_rng(7), np.random.default_rng(7)
        cast_culled = cast_every = 0
        moved = 0.0
        start = culled.object_poses()
        for k in range(1500):  # 30 s
            _drive(culled, rng_a, k)
            _drive(every, rng_b, k)
            culled.step(0.02)
            every.step(0.02)
            assert np.array_equal(culled.poses(), every.poses()), k
            assert np.array_equal(culled.proximity_array(), every.proximity_array()), k
            assert np.array_equal(culled.ambient_array(), every.ambient_array()), k
            cast_culled += culled._sensors.last_cast
            cast_every += every._sensors.last_cast
        moved = float(np.hypot(*(culled.object_poses()[:, :2] - start[:, :2]).T).max())
    assert moved > 20.0  # the robots pushed objects about
    assert cast_culled < 0.7 * cast_every  # and the culling skipped rays
