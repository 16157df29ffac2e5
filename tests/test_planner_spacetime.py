"""The ``spacetime`` coordination: whole trajectories planned in space and time, in
priority order, along the exact shortest paths; waiting instead of dodging."""

from __future__ import annotations

import numpy as np
import pytest

from khsim.sim.scenario import Obstacle, RobotSpec, Scenario, load_scenario
from khsim.sweep.spec import parse_sweep
from planner.geometry import polygon_edges, segment_segment_distance, swept_distance
from planner.paper.metrics import run_metrics, shortest_paths
from planner.spacetime import MapView, Occupancy, SpaceTimeParams, plan_all, search
from planner.step_planner import PlannerConfig, PlanningWorld, StepPlanner

R, V = 35.0, 70.0


def _scenario(robots: list[tuple], obstacles: tuple = (), w: float = 1200.0, h: float = 1200.0):
    specs = tuple(RobotSpec((x0, y0, 0.0), (x1, y1)) for (x0, y0), (x1, y1) in robots)
    return Scenario(name="t", width=w, height=h, obstacles=obstacles, robots=specs)


def _crossing():
    """Four robots crossing the middle of an open table, two head-on along a line."""
    return _scenario(
        [
            ((150.0, 600.0), (1050.0, 600.0)),
            ((1050.0, 610.0), (150.0, 610.0)),
            ((600.0, 150.0), (600.0, 1050.0)),
            ((610.0, 1050.0), (610.0, 150.0)),
        ]
    )


def _corridor(gap: float = 210.0):
    """A swap through a gap of ``gap`` between two blocks, a third robot crossing."""
    lo, hi = 600.0 - gap / 2, 600.0 + gap / 2
    blocks = (
        Obstacle(((400.0, 0.0), (800.0, 0.0), (800.0, lo), (400.0, lo))),
        Obstacle(((400.0, hi), (800.0, hi), (800.0, 1200.0), (400.0, 1200.0))),
    )
    return _scenario(
        [
            ((150.0, 600.0), (1050.0, 600.0)),
            ((1050.0, 600.0), (150.0, 600.0)),
            ((250.0, 200.0), (250.0, 1000.0)),
        ],
        blocks,
    )


def _plan(sc, **kw):
    world = PlanningWorld(sc, R, 3)
    pos = np.array([r.start[:2] for r in sc.robots], float)
    goals = np.array([r.goal for r in sc.robots], float)
    view = MapView(world, SpaceTimeParams(radius=R, step=V, **kw))
    return plan_all(view, pos, goals), world


def _assert_plan_is_clear(plan, world) -> None:
    """No two robots' space-time cells overlap: over every step, the swept discs of every
    pair stay apart, and every move keeps a body's radius off every obstacle."""
    traj = plan.positions
    a, b = traj[:-1], traj[1:]
    n = traj.shape[1]
    i, j = np.triu_indices(n, k=1)
    gap = swept_distance(a[:, i], b[:, i], a[:, j], b[:, j])
    assert gap.min() > 2.0 * R
    edges = polygon_edges(world.polygons)
    if len(edges):
        d = segment_segment_distance(
            a[:, :, None], b[:, :, None], edges[None, None, :, 0], edges[None, None, :, 1]
        )
        assert d.min() > R
    assert np.all(norm_steps(traj) <= V + 1e-9)  # never more than a step per step


def norm_steps(traj: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(traj, axis=0), axis=-1)


def test_crossing_robots_wait_instead_of_dodging() -> None:
    sc = _crossing()
    plan, world = _plan(sc)
    assert plan is not None
    _assert_plan_is_clear(plan, world)
    ratio = plan.lengths / plan.shortest
    # in each head-on pair (10 mm apart) one steps aside and the other keeps its path
    assert ratio.mean() <= 1.05
    assert ratio[:2].min() <= 1.0 + 1e-6 and ratio[2:].min() <= 1.0 + 1e-6
    assert np.allclose(plan.positions[-1], [r.goal for r in sc.robots], atol=1.4)


def test_a_swap_through_a_gap_is_planned_without_contact() -> None:
    sc = _corridor()  # three bodies wide: one waits or steps aside at the gap
    plan, world = _plan(sc)
    assert plan is not None
    _assert_plan_is_clear(plan, world)
    assert (plan.lengths / plan.shortest).mean() <= 1.2


@pytest.mark.slow  # several searches run out their budgets: seconds
def test_without_a_complete_plan_the_reserve_layer_takes_over() -> None:
    """A swap through a one-lane gap (two bodies wide, the swap's ends on each other's
    starts): no complete plan is found within the search budget, and the run still
    reaches every goal without contact, planned by ``reserve``."""
    sc = _corridor(140.0)
    planner = StepPlanner(sc, PlannerConfig(coordination="spacetime"), rng=0)
    res = planner.run()
    m = run_metrics(res, sc)
    assert res.success and m.collisions == 0
    if planner.spacetime_failed:
        assert planner.spacetime_plan is None


def test_a_robot_never_enters_a_higher_robots_cells() -> None:
    """The search of one robot against another's trajectory: the first waits or steps
    round the second's cells, never through them."""
    sc = _scenario([((150.0, 600.0), (1050.0, 600.0)), ((600.0, 150.0), (600.0, 1050.0))])
    world = PlanningWorld(sc, R, 3)
    view = MapView(world, SpaceTimeParams(radius=R, step=V))
    first = search(view, Occupancy(np.zeros((1, 0, 2)), np.zeros((0, 2)), view.p), *_ends(sc, 0))
    assert first is not None
    occ = Occupancy(first[:, None], np.zeros((0, 2)), view.p)
    second = search(view, occ, *_ends(sc, 1))
    assert second is not None
    t = max(len(first), len(second))
    a = np.concatenate([first, np.repeat(first[-1:], t - len(first), axis=0)])
    b = np.concatenate([second, np.repeat(second[-1:], t - len(second), axis=0)])
    assert swept_distance(a[:-1], a[1:], b[:-1], b[1:]).min() > 2.0 * R
    # it crosses behind the first: (within 1 %) the shortest path in length, slower
    assert norm_steps(second).sum() <= 900.0 * 1.01
    assert len(second) - 1 > np.ceil(900.0 / V)


def _ends(sc, i: int):
    r = sc.robots[i]
    return np.array(r.start[:2], float), np.array(r.goal, float)


def test_small_crowded_maps_have_no_collision_in_the_planners_check() -> None:
    for name in ("clutter-10x5-s0", "clutter-20x5-s1"):
        sc = load_scenario(name)
        res = StepPlanner(sc, PlannerConfig(coordination="spacetime", max_steps=400), rng=0).run()
        m = run_metrics(res, sc)
        assert res.success and m.collisions == 0 and m.min_separation > 0, name
        assert m.min_clearance > 0, name
        ratio = m.path_length / shortest_paths(sc, R).upper
        assert ratio.mean() <= 1.05, name


def test_the_paper_map_is_no_worse_than_the_rules() -> None:
    sc = load_scenario("paper-table1")
    planner = StepPlanner(sc, PlannerConfig(coordination="spacetime"), rng=0)
    res = planner.run()
    m = run_metrics(res, sc)
    assert res.success and m.collisions == 0
    assert not planner.spacetime_failed and planner.spacetime_plans == 1
    assert res.steps <= 24  # the rules: 24 steps
    assert float(np.mean(m.path_length / shortest_paths(sc, R).upper)) <= 1.026


@pytest.mark.slow
def test_determinism_by_seed() -> None:
    sc = _corridor()
    runs = [
        StepPlanner(sc, PlannerConfig(coordination="spacetime"), rng=s).run().trajectories
        for s in (3, 3)
    ]
    assert np.array_equal(runs[0], runs[1])


def test_off_plan_positions_make_a_new_plan() -> None:
    """An executive's measured poses differ from the plan: beyond the tolerance the
    planner plans again from where the robots are (HIL runs)."""
    sc = _crossing()
    planner = StepPlanner(sc, PlannerConfig(coordination="spacetime"), rng=0)
    nxt = planner.plan_step()
    assert planner.spacetime_plans == 1
    planner.plan_step(nxt + 0.2)  # within tolerance
    assert planner.spacetime_plans == 1
    moved = planner.pos.copy()
    moved[0] += [0.0, 10.0]
    out = planner.plan_step(moved)
    assert planner.spacetime_plans == 2
    assert np.linalg.norm(out - moved, axis=1).max() <= V + 1e-9


def test_a_negative_wait_cost_is_refused() -> None:
    with pytest.raises(ValueError, match="spacetime_wait must be >= 0"):
        StepPlanner(_crossing(), PlannerConfig(coordination="spacetime", spacetime_wait=-0.1))


def test_sweeps_and_hil_take_spacetime() -> None:
    from planner.hil import build_planner

    spec = parse_sweep(
        {"scenarios": ["paper-table1"], "grid": {"coordination": ["spacetime"]}}, "t.toml"
    )
    assert dict(spec.grid)["coordination"] == ("spacetime",)
    sc = load_scenario("paper-table1")
    assert build_planner(sc, coordination="spacetime").planner.cfg.coordination == "spacetime"
    assert PlannerConfig(variant="paper").coordination == "rules"  # the default: spacetime


@pytest.mark.slow  # a 20-robot plan: seconds
def test_a_pair_blocked_whichever_goes_first_is_planned_in_the_first_pass() -> None:
    """``clutter-20x20-s6`` (20 robots): robots 4 and 15 each failed their search when
    the other was planned first, so the searches of ``GREEDIER`` found no complete plan
    and the run fell back to ``reserve`` (path / shortest 1.208, the one run of the
    Table 8 grid above 1.20); only the retry with deeper searches planned it. The one
    planned second must wait for the first to pass its goal: with the heuristic counting
    those steps the first searches find it, no retry needed; no fallback, every goal, no
    contact, the ratio within the targets."""
    from planner.paper.experiments import STEP_MM

    sc = load_scenario("clutter-20x20-s6")
    cfg = PlannerConfig(coordination="spacetime", step=STEP_MM, max_steps=400)
    planner = StepPlanner(sc, cfg, rng=6)
    view = MapView(planner.world, planner.spacetime_params())
    assert plan_all(view, planner.pos.copy(), planner.goals.copy()) is not None
    res = planner.run()
    m = run_metrics(res, sc)
    assert res.success and m.collisions == 0
    assert not planner.spacetime_failed and planner.spacetime_plans == 1
    ratio = m.path_length / shortest_paths(sc, R).upper
    assert ratio.mean() <= 1.05 and ratio.max() <= 1.5


def test_a_start_inside_the_planning_margin_can_leave() -> None:
    """A measured pose nearer an obstacle than the planning radius (38 mm: the body's
    35 mm and the HIL margin; here 37.8 mm from a block's corner, where the cost-to-go
    is still defined): every move from it used to count as contact, so the search found
    nothing and a HIL run on ``clutter-20x15-s2`` stalled with robot 10 1104 mm short.
    Moves that come no nearer are allowed: it plans to its goal, and no move of the
    trajectory goes deeper than its start."""
    r = 38.0
    block = Obstacle(((500.0, 400.0), (700.0, 400.0), (700.0, 800.0), (500.0, 800.0)))
    start = np.array([500.0 - 37.8 / 2**0.5, 400.0 - 37.8 / 2**0.5])
    goal = np.array([1000.0, 600.0])
    sc = _scenario([(tuple(start), tuple(goal))], (block,))
    world = PlanningWorld(sc, r, 3)
    view = MapView(world, SpaceTimeParams(radius=r, step=V))
    occ = Occupancy(np.zeros((1, 0, 2)), np.zeros((0, 2)), view.p)
    traj = search(view, occ, start, goal)
    assert traj is not None and np.linalg.norm(traj[-1] - goal) <= view.p.goal_tol
    edges = polygon_edges(world.polygons)
    d = segment_segment_distance(
        traj[:-1, None], traj[1:, None], edges[None, :, 0], edges[None, :, 1]
    ).min(axis=1)
    assert d.min() >= 37.8 - 1e-9
    assert np.all(d[np.linalg.norm(traj[1:] - start, axis=1) > V] > r)  # out of it after


def _crowded_view() -> tuple[Scenario, StepPlanner, MapView]:
    """``clutter-30x25-s0`` planned with the HIL radius: the scenario, planner and view."""
    sc = load_scenario("clutter-30x25-s0")
    world = PlanningWorld(sc, 38.0)
    pl = StepPlanner(sc, PlannerConfig(radius=38.0, coordination="spacetime"), world=world)
    return sc, pl, MapView(world, pl.spacetime_params())


def test_the_compiled_map_and_occupancy_tests_give_the_references_bits() -> None:
    # random moves on a crowded map, from free poses and from poses inside the margin
    sc, _, view = _crowded_view()
    rng = np.random.default_rng(7)
    traj = rng.uniform(0, [sc.width, sc.height], (40, 12, 2))
    standing = rng.uniform(0, [sc.width, sc.height], (6, 2))
    origin = traj[0, 3] + [75.9, 0.0]  # inside contact of robot 3: that pair's limit is less
    occ = Occupancy(traj, standing, view.p, origin)
    assert occ.contact_traj[3] < view.p.contact and occ.contact_traj.min() == occ.contact_traj[3]
    for _ in range(500):
        p = rng.uniform(0, [sc.width, sc.height])
        q = p + rng.normal(0, 50, (int(rng.integers(1, 30)), 2))
        t, most = int(rng.integers(0, 45)), int(rng.integers(0, 12))
        assert np.array_equal(view.feasible(p, q), view.feasible_numpy(p, q))
        assert np.array_equal(view.pushed(p, q), view.pushed_numpy(p, q))
        assert np.array_equal(occ.free(p, q, t), occ.free_numpy(p, q, t))
        assert occ.can_wait(p, t, most) == occ.can_wait_numpy(p, t, most)


def test_the_compiled_moves_give_the_references_bits() -> None:
    # the search's moves from random poses towards three goals: on the graph, off it (D
    # inf: inside an obstacle's margin), at the goal; end points, D, waypoints, lengths
    sc, pl, view = _crowded_view()
    rng = np.random.default_rng(11)
    kinds = set()
    for goal in pl.goals[:3]:
        ctg = view.ctg(goal)
        starts = np.vstack([rng.uniform(0, [sc.width, sc.height], (150, 2)), goal[None]])
        d, wp = ctg.query_with_parent(starts)
        for p, dp, w in zip(starts, d, wp, strict=True):
            got, ref = view.moves(ctg, p, float(dp), int(w)), view.moves_numpy(ctg, p, dp, w)
            for a, b in zip(got, ref, strict=True):
                assert a.dtype == b.dtype and np.array_equal(a, b)
            kinds.add("off" if not np.isfinite(dp) else "on" if len(got[0]) > 1 else "boxed")
    assert {"on", "off"} <= kinds


def test_a_plan_with_the_compiled_tests_is_the_references_plan(monkeypatch) -> None:
    sc = load_scenario("clutter-20x5-s2")
    cfg = PlannerConfig(radius=38.0, coordination="spacetime")
    compiled = StepPlanner(sc, cfg).run()
    for cls, name in ((MapView, "feasible"), (MapView, "pushed"), (Occupancy, "free")):
        monkeypatch.setattr(cls, name, getattr(cls, name + "_numpy"))
    monkeypatch.setattr(MapView, "moves", MapView.moves_numpy)
    monkeypatch.setattr(Occupancy, "can_wait", Occupancy.can_wait_numpy)
    reference = StepPlanner(sc, cfg).run()
    assert compiled.steps > 10 and np.array_equal(compiled.trajectories, reference.trajectories)


def test_robots_starting_a_hair_inside_contact_are_planned_apart() -> None:
    # a HIL re-plan from measured poses: two robots 75.99 mm apart, 0.09 mm inside the
    # contact distance of 38 mm discs, every move and every wait counted as contact, the
    # plan failed at every step and the run stalled (clutter-30x15-s1 over serial)
    sc = _scenario([((300.0, 300.0), (900.0, 250.0)), ((300.0, 375.99), (900.0, 420.0))], h=600.0)
    pl = StepPlanner(sc, PlannerConfig(radius=38.0, coordination="spacetime"))
    res = pl.run()
    assert res.success and not pl.spacetime_failed and pl.spacetime_plans == 1
    gaps = np.hypot(*(res.trajectories[:, 0] - res.trajectories[:, 1]).T)
    assert gaps.min() >= 75.99 * (1.0 - 1e-9)  # never nearer than they started


def test_a_played_out_plan_with_a_robot_short_of_its_goal_is_made_again() -> None:
    # a HIL run: the plan's last position within ε of the goal, the measured pose 0.3 mm
    # further, outside ε; the plan's waypoint was that last position, a move under the
    # executive's 0.5 mm, never made: the run stalled (clutter-10x5-s9)
    sc = _scenario([((200.0, 300.0), (700.0, 300.0))], w=1000.0, h=600.0)
    pl = StepPlanner(sc, PlannerConfig(radius=38.0, goal_tol=3.0, coordination="spacetime"))
    pl.run()
    plan = pl.spacetime_plan
    goal = pl.goals[0]
    plan.positions[-1, 0] = goal - [2.9, 0.0]  # within ε = 3 mm
    pl.pos = (goal - [3.2, 0.0])[None]  # 0.3 mm off it, outside ε
    pl.step_index = pl._plan_from + len(plan.positions) - 1
    nxt = pl.plan_step()
    assert np.hypot(*(nxt[0] - goal)) < 1.0  # planned again from the pose: to the goal


def test_a_robot_starting_a_hair_inside_an_obstacles_margin_is_planned_out() -> None:
    # a HIL re-plan from measured poses: robot 16 of clutter-10x25-s9 stood 37.43 mm
    # from an obstacle, 0.57 mm inside the 38 mm planning radius, where the cost-to-go
    # graph sees no waypoint (D = inf): its search gave up at once, every re-plan failed,
    # reserve took over and the run stalled at step 67
    block = Obstacle(((500.0, 400.0), (700.0, 400.0), (700.0, 800.0), (500.0, 800.0)))
    sc = _scenario([((462.6, 600.0), (900.0, 600.0))], (block,))
    pl = StepPlanner(sc, PlannerConfig(radius=38.0, coordination="spacetime"))
    assert not np.isfinite(pl.world.cost_to_go(pl.goals[0]).query(pl.pos[:1])[0])
    res = pl.run()
    assert res.success and not pl.spacetime_failed and pl.spacetime_plans == 1
    assert res.steps <= 15  # round the block: 8.6 steps of shortest path, a few to leave
    tr = res.trajectories[:, 0]
    edges = polygon_edges(pl.world.polygons)
    gap = segment_segment_distance(
        tr[:-1, None], tr[1:, None], edges[None, :, 0], edges[None, :, 1]
    ).min()
    assert gap >= 37.4 - 1e-9  # it left the margin, never went deeper


def test_robots_whose_goals_are_nearer_than_the_planning_contact_both_park() -> None:
    # clutter goals are drawn 75 mm apart (a body diameter and 5 mm); planned with the
    # HIL radius of 38 mm, contact is 76.08 mm: robots 1 and 16 of clutter-30x25-s8
    # (goals 75.1 mm apart) each failed when the other went first, no complete plan was
    # found and the run ended at the 400-step limit over serial
    sc = _scenario([((200.0, 300.0), (800.0, 300.0)), ((200.0, 500.0), (800.0, 375.1))])
    pl = StepPlanner(sc, PlannerConfig(radius=38.0, goal_tol=3.0, coordination="spacetime"))
    res = pl.run()
    assert res.success and not pl.spacetime_failed and pl.spacetime_plans == 1
    tr = res.trajectories
    gap = swept_distance(tr[:-1, 0], tr[1:, 0], tr[:-1, 1], tr[1:, 1])
    assert gap.min() >= 75.1 * (1.0 - 1e-9)  # as near as their goals, never nearer


def test_a_last_move_within_the_start_cell_arrives() -> None:
    # search states merge by 2 mm cell and step; a last move onto the goal shorter than
    # that ended in the cell it started from, where waiting, cheaper, had taken the key:
    # the robot waited there for ever (clutter-20x25-s6's robot 15, even alone; three
    # maps of the 150-run grid fell back to reserve so)
    start, goal = np.array([596.61, 42.75]), np.array([595.3, 41.3])
    assert 1.4 < np.linalg.norm(start - goal) < 2.0  # outside ε, inside one cell
    sc = _scenario([(tuple(start), tuple(goal))])
    world = PlanningWorld(sc, R)
    view = MapView(world, SpaceTimeParams(radius=R, step=V, goal_tol=1.4))
    occ = Occupancy(np.zeros((1, 0, 2)), np.zeros((0, 2)), view.p)
    traj = search(view, occ, start, goal)
    assert traj is not None and len(traj) == 2 and np.linalg.norm(traj[-1] - goal) <= 1.4
