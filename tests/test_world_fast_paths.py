"""The fast paths against the same model computed the plain way (tests/world_reference.py).

Every 20 ms both worlds report the same bits: poses, IR and ambient readings, encoders.
The cases cover each path: small fleets (Python-float motion up to 16 robots) and large
ones (numpy motion), the compiled sensing kernels with few and many neighbours, lights,
wheel slip, on-demand sensing, robots pressed into walls, obstacles and each other (rays
that start inside a body), and robots placed off the table (clamped grid lookups).
"""

from __future__ import annotations

import numpy as np
import pytest
from world_reference import PlainSim

from khsim.sim.clutter import random_clutter
from khsim.sim.scenario import load_scenario
from khsim.sim.simulation import Simulation
from khsim.sim.wander import wander_speeds


def controller(sim, n: int, seed: int):
    """Ram everything at 400 mm/s for the first second, then wander on the IR readings."""
    push = np.random.default_rng(seed).uniform(150.0, 400.0, (n, 2))

    def tick(t: float) -> None:
        if sim.ticks % 2 == 0:
            sim.set_wheel_speeds_array(push if t < 1.0 else wander_speeds(sim.proximity_array()))

    return tick


def compare(scenario, seed: int, seconds: float, **kw) -> int:
    """Run both; return how many IR readings above the floor (something seen) were compared."""
    fast = Simulation(scenario, seed=seed, **kw)
    plain = PlainSim(scenario, seed=seed, **kw)
    n = len(fast.robots)
    fast.add_tick_callback(controller(fast, n, seed))
    plain.callbacks.append(controller(plain, n, seed))
    seen = 0
    try:
        for period in range(round(seconds / 0.02)):
            fast.step(0.02)
            plain.step(0.02)
            assert fast.poses().tobytes() == plain.poses.tobytes(), period
            prox = fast.proximity_array()
            assert np.array_equal(prox, plain.proximity_array()), period
            assert np.array_equal(fast.ambient_array(), plain.ambient_array()), period
            assert np.array_equal(fast.encoders_array(), plain.encoders_array()), period
            seen += int((prox > 250).sum())
    finally:
        fast.close()
        plain.close()
    return seen


@pytest.mark.parametrize(
    ("robots", "obstacles", "seed", "seconds"),
    [(1, 12, 1, 4.0), (1, 6, 5, 3.0), (6, 10, 2, 3.0), (8, 4, 3, 2.0), (12, 8, 4, 2.0)],
)
def test_small_fleets_match_the_plain_model(robots, obstacles, seed, seconds):
    assert compare(random_clutter(obstacles, robots, seed=seed), seed, seconds) > 0


@pytest.mark.parametrize(("robots", "seconds"), [(40, 1.6), (300, 0.4)])
def test_large_fleets_match_the_plain_model(robots, seconds):
    assert compare(random_clutter(10, robots, seed=7), 7, seconds) > 0


def test_lights_slip_and_on_demand_sensing_match_the_plain_model():
    sc = load_scenario("paper-table1")  # a lamp, 6 robots
    assert sc.lights
    assert compare(sc, 3, 2.0, slip_std=0.05) > 0
    assert compare(random_clutter(8, 6, seed=9), 9, 1.4, sensing=False) > 0


@pytest.mark.parametrize("robots", [2, 12])
def test_robots_placed_off_the_table_match_the_plain_model(robots):
    """The culling grids end 200 mm beyond the table: a robot placed farther out takes the
    clipped lookups, and still reads what the plain model reads."""
    sc = random_clutter(6, robots, seed=11)
    fast = Simulation(sc, seed=11, sensing=False)
    plain = PlainSim(sc, seed=11, sensing=False)
    try:
        for k, (x, y) in enumerate([(-400.0, 300.0), (sc.width + 30.0, 200.0), (60.0, -10.0)]):
            for sim in (fast, plain):
                place = sim.world.set_pose if sim is plain else sim.robots[0].place
                place(*((0, x, y, 0.3 * k) if sim is plain else (x, y, 0.3 * k)))
            plain.poses = fast.poses()  # the placed pose, exactly as the simulation keeps it
            plain.sensed_at = -1
            assert np.array_equal(fast.proximity_array(), plain.proximity_array()), k
    finally:
        fast.close()
        plain.close()


def test_obstacles_with_many_vertices_match_the_plain_model():
    """Above 256 vertices an obstacle skips the exact edge tests (shapely decides a start
    that may lie inside it); below, the kernels' edge tests decide."""
    from khsim.sim.scenario import Obstacle, RobotSpec, Scenario

    def ring(n: int, r: float, cx: float, cy: float) -> tuple:
        a = np.arange(n) * 2 * np.pi / n
        return tuple(zip((cx + r * np.cos(a)).tolist(), (cy + r * np.sin(a)).tolist(), strict=True))

    starts = [(300.0, 120.0, 1.57), (700.0, 130.0, 1.6), (150.0, 450.0, 0.0), (900.0, 450.0, 3.1)]
    sc = Scenario(
        "rings",
        1100.0,
        800.0,
        obstacles=(
            Obstacle(ring(300, 150.0, 300.0, 450.0)),
            Obstacle(ring(40, 120.0, 750.0, 450.0)),
        ),
        robots=tuple(RobotSpec(s) for s in starts),
    )
    assert compare(sc, 5, 2.4) > 0


def test_resting_static_bodies_change_no_bits(monkeypatch):
    """The walls, obstacles and table are put to sleep when the world is built (PyBullet
    then skips them at each step); robots rammed into them and into each other move the
    same bits as in a world whose static bodies were left awake."""
    from khsim.sim._pybullet import pb
    from khsim.sim.world import World

    scenario = random_clutter(10, 20, 4)
    asleep = Simulation(scenario, seed=4)
    monkeypatch.setattr(World, "_put_to_sleep", lambda self, bodies: None)
    awake = Simulation(scenario, seed=4)
    touching = 0
    try:
        for sim in (asleep, awake):
            sim.add_tick_callback(controller(sim, len(sim.robots), 4))
        for period in range(100):
            asleep.step(0.02)
            awake.step(0.02)
            assert asleep.poses().tobytes() == awake.poses().tobytes(), period
            contacts = pb.getContactPoints(physicsClientId=asleep.world.client)
            touching += sum(1 for p in contacts if p[8] < 0.005)
    finally:
        asleep.close()
        awake.close()
    assert touching > 100  # the robots did press into things


@pytest.mark.parametrize("name", ["paper-table1", "empty"])
def test_held_ticks_of_one_robot_are_the_same_world_as_stepping(name):
    """A world of one robot holds its commands through ``World._repeat_one``: the same
    poses and encoders as ``step``, bit for bit, with the robot driven into walls and
    obstacles (it touches them: the test counts the periods it did)."""
    from dataclasses import replace

    from khsim.sim._pybullet import pb

    table = load_scenario(name)
    scenario = replace(table, robots=table.robots[:1], text=None)
    a = Simulation(scenario, seed=3, sensing=False)
    b = Simulation(scenario, seed=3, sensing=False)
    rng = np.random.default_rng(1)
    touched = 0
    try:
        for _ in range(300):
            speeds = rng.uniform(-300, 900, (1, 2))
            a.set_wheel_speeds_array(speeds)
            b.set_wheel_speeds_array(speeds)
            a.step(0.1)
            b.step_ticks(10)
            assert a.poses().tobytes() == b.poses().tobytes()
            assert np.array_equal(a.encoders_array(), b.encoders_array())
            contacts = pb.getContactPoints(physicsClientId=b.world.client)
            touched += any(p[8] < 0.005 for p in contacts)  # within 0.5 mm
    finally:
        a.close()
        b.close()
    assert touched > 10


@pytest.mark.parametrize("robots", [1, 3])
def test_small_fleets_under_a_lamp_match_the_plain_model(robots):
    """Fleets of up to four robots with nothing within IR reach cast their light rays
    alone (``SensorSuite._ambient_alone``): the same ambient and IR readings as the plain
    model, in the open and pressed against walls and obstacles."""
    from dataclasses import replace

    table = load_scenario("paper-table1")  # a lamp
    scenario = replace(table, robots=table.robots[:robots], text=None)
    assert compare(scenario, 6, 3.0) > 0
