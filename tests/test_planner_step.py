"""The step planner: arrival, safety, deadlock detection and resolution, the step API."""

from __future__ import annotations

import math

import numpy as np
import pytest

from khsim.sim.scenario import Obstacle, RobotSpec, Scenario, load_scenario
from planner.paper.metrics import run_metrics, shortest_paths
from planner.step_planner import PlannerConfig, StepPlanner

CUP = [
    (600, 250),
    (900, 250),
    (900, 750),
    (600, 750),
    (600, 650),
    (820, 650),
    (820, 350),
    (600, 350),
]  # a U whose mouth faces the robot: the greedy goal term walks into it


def scene(obstacles=(), robots=(), w=1500.0, h=1000.0) -> Scenario:
    return Scenario(
        name="t",
        width=w,
        height=h,
        obstacles=tuple(Obstacle(tuple(map(tuple, p))) for p in obstacles),
        robots=tuple(RobotSpec((s[0], s[1], 0.0), tuple(g)) for s, g in robots),
    )


@pytest.mark.parametrize("variant", ["paper", "geodesic"])
def test_single_robot_in_open_space_goes_straight(variant: str) -> None:
    sc = scene(robots=[((200, 500), (1200, 700))])
    res = StepPlanner(sc, PlannerConfig(variant=variant), rng=0).run()
    m = run_metrics(res, sc)
    length = math.hypot(1000, 200)
    assert res.success and m.collisions == 0
    assert res.steps <= math.ceil(length / 70.0) + 1
    assert m.path_length[0] == pytest.approx(length, rel=0.01)
    assert m.turns[0] <= 1


def test_paper_map_geodesic_meets_the_targets() -> None:
    sc = load_scenario("paper-table1")
    res = StepPlanner(sc, PlannerConfig(variant="geodesic"), rng=0).run()
    m = run_metrics(res, sc)
    sp = shortest_paths(sc, 35.0)
    assert res.success and m.collisions == 0 and m.min_separation > 0
    assert float(np.mean(m.path_length / sp.upper)) <= 1.10
    assert np.all(m.path_length >= sp.lower - 1e-6)  # nothing beats the exact optimum


def test_concave_pocket_is_detected_and_escaped() -> None:
    """The published greedy goal term walks into the cup and stalls there: without
    resolution the run hits the step limit; with it, the stall is detected within a few
    steps and sub-goals along the exact shortest path lead out."""
    sc = scene([CUP], [((300, 500), (1300, 500))])
    stuck = StepPlanner(
        sc, PlannerConfig(variant="paper", resolve_deadlocks=False, max_steps=60), rng=0
    ).run()
    assert not stuck.success
    res = StepPlanner(sc, PlannerConfig(variant="paper", max_steps=60), rng=0).run()
    m = run_metrics(res, sc)
    assert res.success and m.collisions == 0
    kinds = [e.kind for e in res.events]
    assert "subgoal" in kinds and "subgoal-done" in kinds
    first = next(e.step for e in res.events if e.kind == "subgoal")
    assert first <= 12  # detected from progress, long before the limit
    # The geodesic variant never enters the pocket.
    geo = StepPlanner(sc, PlannerConfig(variant="geodesic"), rng=0).run()
    assert geo.success and not geo.events


def test_corridor_swap_needs_and_gets_yields() -> None:
    """Two robots cannot pass in the 120 mm corridor: one must back out and wait."""
    sc = load_scenario("corridor")
    blocked = StepPlanner(sc, PlannerConfig(resolve_deadlocks=False, max_steps=60), rng=0).run()
    assert not blocked.success
    res = StepPlanner(sc, PlannerConfig(max_steps=150), rng=0).run()
    m = run_metrics(res, sc)
    assert res.success and m.collisions == 0 and m.min_separation > 0
    assert any(e.kind == "yield" for e in res.events)


@pytest.mark.parametrize(
    ("obstacles", "robots", "seed", "variant"),
    [
        (10, 5, 7, "geodesic"),  # a robot parked on its goal in a gap; its first yield
        # spot lay behind the robot it made way for (264 steps, 50 yields before)
        (10, 15, 13, "paper"),  # a greedy robot trapped by an obstacle with a teammate
        # near by: yields went back and forth until the step limit (400 steps, failed)
        (10, 20, 27, "paper"),  # the same trap, 20 robots (failed)
    ],
)
def test_clutter_deadlocks_that_once_livelocked_now_resolve(
    obstacles: int, robots: int, seed: int, variant: str
) -> None:
    from khsim.sim.clutter import random_clutter

    sc = random_clutter(obstacles, robots, seed)
    cfg = PlannerConfig(variant=variant, max_steps=400)
    res = StepPlanner(sc, cfg, rng=np.random.default_rng(seed)).run()
    m = run_metrics(res, sc)
    assert res.success and m.collisions == 0
    assert res.steps <= 80
    yields = sum(e.kind == "yield" for e in res.events)
    assert yields <= 3 * robots  # no robot yields over and over


def test_plan_step_api_answers_next_waypoints() -> None:
    sc = load_scenario("paper-table1")
    pl = StepPlanner(sc, PlannerConfig(coordination="rules"), rng=1)
    pos = pl.starts.copy()
    pos[3] = pl.goals[3]  # robot 4 is already at its goal
    nxt = pl.plan_step(pos)
    assert nxt.shape == (6, 2)
    step = np.linalg.norm(nxt - pos, axis=1)
    assert np.all(step <= 70.0 + 1e-9) and step[3] == 0.0
    assert np.all(step[[0, 1, 2, 4, 5]] > 35.0)  # everyone else makes real progress
    # The fitness of each chosen move is reported (NaN for the robot that was not planned).
    best = pl.last_best_fitness
    assert np.isnan(best[3]) and np.all(np.isfinite(best[[0, 1, 2, 4, 5]]))
    assert np.all(best[[0, 1, 2, 4, 5]] < 1000.0)  # feasible: below the penalty
    # Positions as measured (not as planned) are accepted on the next call.
    nxt2 = pl.plan_step(nxt + 1.0)
    assert np.all(np.linalg.norm(nxt2 - (nxt + 1.0), axis=1) <= 70.0 + 1e-9)


def test_same_seed_same_run_and_robot_at_goal_needs_no_steps() -> None:
    sc = load_scenario("paper-table1")
    a = StepPlanner(sc, PlannerConfig(variant="paper", max_steps=8), rng=5).run()
    b = StepPlanner(sc, PlannerConfig(variant="paper", max_steps=8), rng=5).run()
    np.testing.assert_array_equal(a.trajectories, b.trajectories)
    home = scene(robots=[((500, 500), (500, 500))])
    res = StepPlanner(home, PlannerConfig(), rng=0).run()
    assert res.success and res.steps == 0 and res.arrival_step[0] == 0
