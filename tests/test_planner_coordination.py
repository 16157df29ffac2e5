"""The ``reserve`` coordination: fixed ranks, planning in rank order, reservations along
the shortest paths, clear spots; and that ``rules`` stays the default."""

from __future__ import annotations

import numpy as np
import pytest

from khsim.sim.scenario import RobotSpec, Scenario, load_scenario
from khsim.sweep.spec import SweepError, parse_sweep
from planner.coordination import _resample
from planner.names import Coordination
from planner.paper.metrics import run_metrics, shortest_paths
from planner.step_planner import PlannerConfig, StepPlanner


def test_spacetime_is_the_geodesic_default_and_the_paper_keeps_its_rules() -> None:
    assert PlannerConfig().coordination == Coordination.SPACETIME
    assert PlannerConfig(variant="geodesic").coordination == Coordination.SPACETIME
    assert PlannerConfig(variant="paper").coordination == Coordination.RULES
    assert PlannerConfig(coordination="rules").coordination == Coordination.RULES


def test_resample_takes_points_every_half_step_from_one_step_ahead() -> None:
    path = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]])
    pts = _resample(path, 40.0, 120.0)
    assert np.allclose(pts, [[40, 0], [60, 0], [80, 0], [100, 0], [100, 20]])
    # the goal within the horizon is reserved too
    assert np.allclose(_resample(path[:2], 40.0, 400.0)[-1], [100.0, 0.0])


def test_head_on_pair_passes_with_near_shortest_paths() -> None:
    """Two robots swapping ends of a line: the rules stall, then one yields; with
    reservations the lower-ranked one steps aside before they meet."""
    sc = Scenario(
        name="swap",
        width=1500.0,
        height=600.0,
        obstacles=(),
        robots=(
            RobotSpec((200.0, 300.0, 0.0), (1300.0, 300.0)),
            RobotSpec((1250.0, 300.0, 0.0), (250.0, 300.0)),
        ),
    )
    cfg = PlannerConfig(coordination="reserve")
    res = StepPlanner(sc, cfg, rng=0).run()
    m = run_metrics(res, sc)
    assert res.success and m.collisions == 0 and m.min_separation > 0
    ratio = m.path_length / shortest_paths(sc, 35.0).upper
    assert ratio.max() <= 1.15
    assert res.steps <= int(np.ceil(1100 / 70.0)) + 3
    assert not res.events  # no stall: nobody needed the deadlock rules


def test_paper_map_with_reservations_is_no_worse_than_the_rules() -> None:
    sc = load_scenario("paper-table1")
    sp = shortest_paths(sc, 35.0)
    out = {}
    for coord in ("rules", "reserve"):
        res = StepPlanner(sc, PlannerConfig(coordination=coord), rng=0).run()
        m = run_metrics(res, sc)
        assert res.success and m.collisions == 0
        out[coord] = (res.steps, float(np.mean(m.path_length / sp.upper)))
    assert out["reserve"][0] <= out["rules"][0]
    assert out["reserve"][1] <= out["rules"][1] + 1e-9


def test_a_lower_ranked_robot_never_moves_into_a_reservation() -> None:
    sc = load_scenario("clutter-10x10-s3")
    planner = StepPlanner(sc, PlannerConfig(coordination="reserve"), rng=3)
    contact = 2.0 * planner.cfg.radius
    for _ in range(60):
        if planner.arrived().all():
            break
        before = planner.pos.copy()
        rank = planner._ranks()
        res = planner._reservations(planner.arrived())
        nxt = planner.plan_step()
        for i in range(planner.n):
            pts = planner._reserved_against(i, res, rank)
            if not len(pts) or np.array_equal(nxt[i], before[i]):
                continue
            fresh = pts[np.linalg.norm(pts - before[i], axis=1) > contact * (1 + 1e-3)]
            if len(fresh):
                assert np.linalg.norm(fresh - nxt[i], axis=1).min() > contact
        planner.pos = nxt
    assert planner.arrived().all()


def test_unknown_coordination_is_refused() -> None:
    with pytest.raises(ValueError, match="coordination must be one of"):
        StepPlanner(load_scenario("paper-table1"), PlannerConfig(coordination="bogus"))


def test_sweeps_take_coordination_as_a_grid_key() -> None:
    spec = parse_sweep(
        {"scenarios": ["paper-table1"], "grid": {"coordination": ["rules", "reserve"]}}, "t.toml"
    )
    assert dict(spec.grid)["coordination"] == ("rules", "reserve")
    with pytest.raises(SweepError, match=r"grid.coordination\[0\]: expected one of rules"):
        parse_sweep({"scenarios": ["paper-table1"], "grid": {"coordination": ["x"]}}, "t.toml")


def test_orca_baseline_reaches_goals_without_contact_on_the_paper_map() -> None:
    from khsim.sweep import adapter

    payload = {
        "mode": "plan",
        "scenario": {"name": "paper-table1"},
        "algorithm": "orca",
        "variant": "geodesic",
        "params": {},
        "seed": 0,
    }
    row = adapter.run(payload)
    assert row["success"] and row["collisions"] == 0
    # ORCA's speed limit is the planners' step: it cannot beat the 23-step lower bound
    assert 23 <= row["steps"] <= 40
    assert 1.0 - 1e-3 <= row["path_ratio"] <= 1.2
    assert "orca" in adapter.algorithms()


def test_hil_planners_take_the_coordination() -> None:
    from planner.hil import build_planner

    sc = load_scenario("paper-table1")
    assert build_planner(sc, coordination="reserve").planner.cfg.coordination == "reserve"
    assert build_planner(sc).planner.cfg.coordination == "spacetime"
    assert build_planner(sc, variant="paper").planner.cfg.coordination == "rules"


def test_a_stalled_team_hands_over_to_the_rules() -> None:
    from planner.coordination import HAND_OVER_WINDOW

    planner = StepPlanner(load_scenario("paper-table1"), PlannerConfig(coordination="reserve"))
    planner.clear[0] = planner.pos[0] + 10.0
    for _ in range(HAND_OVER_WINDOW):
        planner._watch_stall()  # nobody moves
        assert not planner.handed_over
    planner._watch_stall()
    assert planner.handed_over and planner.clear == [None] * planner.n
    before = planner.step_index
    planner.plan_step()  # planned by the rules now: ranks play no part
    assert planner.step_index == before + 1
    assert np.array_equal(planner._priority(), [planner._remaining(i) for i in range(planner.n)])
