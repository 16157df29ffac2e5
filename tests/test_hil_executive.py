"""The HIL executive on the in-process transport, with the real Firmware and Simulation.

The executive only talks serial (``planner.hil.khepera.Khepera`` over ``inproc://`` links,
virtual clock at 9600 baud); the simulator is only *watched* (``TruthWatch``, a per-tick
hook) to judge the run by the robots' true poses.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from firmware_emu.server import Server
from khsim.base.body import BODY_RADIUS_MM
from khsim.integration.planned_run import PlannedRun, run_planned
from khsim.sim.scenario import load_scenario
from planner.hil.executive import ExecutiveConfig
from planner.hil.factory import GOAL_TOLERANCE_MM, StraightLinePlanner, build_planner
from planner.hil.khepera import Khepera
from planner.hil.known_map import KnownMap
from planner.hil.motion import profile_seconds

# Two robots swapping ends of a small open table: their straight paths meet head on
# (20 mm apart), so the planner must steer them round each other.
SWAP = {
    "name": "swap",
    "arena": {"width": 1000, "height": 800},
    "robot": [
        {"start": [150, 400, 0], "goal": [850, 400]},
        {"start": [850, 420, 180], "goal": [150, 380]},
    ],
}

# One robot driven straight at a block that its planner does not know about.
BUMP = {
    "name": "bump",
    "arena": {"width": 1000, "height": 600},
    "obstacle": [{"polygon": [[500, 100], [560, 100], [560, 500], [500, 500]]}],
    "robot": [{"start": [200, 300, 0], "goal": [800, 300]}],
}

# The same block with a second robot following the first, 20 mm behind it.
TRAIN = {**BUMP, "name": "train", "robot": [
    {"start": [200, 300, 0], "goal": [800, 300]},
    {"start": [110, 300, 0], "goal": [710, 300]},
]}  # fmt: skip

ODOMETRY_TOLERANCE_MM = 2.0  # odometry vs true final position (no wheel slip modelled)
HEADING_TOLERANCE_DEG = 1.0


@functools.cache
def swap_run(seed: int = 0) -> PlannedRun:
    scenario = load_scenario(SWAP)
    return run_planned(scenario, build_planner(scenario, "ipso-igsa", "geodesic", seed), seed=seed)


def test_two_robots_reach_their_goals_without_contact() -> None:
    run = swap_run()
    assert run.result.success, run.summary()
    assert run.result.steps >= 10  # ~700 mm at 70 mm per step, plus the detour
    truth = run.truth
    assert truth.robot_contacts == 0 and truth.obstacle_contacts == 0
    assert truth.min_separation_mm >= 2 * BODY_RADIUS_MM
    assert truth.min_clearance_mm > 0
    goals = np.array([r["goal"] for r in SWAP["robot"]], dtype=float)
    true_errors = np.hypot(*(run.true_poses[:, :2] - goals).T)
    assert np.all(true_errors <= GOAL_TOLERANCE_MM + ODOMETRY_TOLERANCE_MM)
    # the robots really had to pass each other: spacetime (the default) keeps robot 0 on
    # its straight line and sends robot 1 round it
    lengths = [r.path_length_mm for r in run.result.robots]
    assert lengths[0] == pytest.approx(700.0, abs=1.0) and lengths[1] > 720
    # odometry's own view agrees: no overlap, and the summary says so
    summary = run.summary()
    assert summary["collisions"] == 0 and summary["min_separation_mm"] >= 2 * BODY_RADIUS_MM


def test_odometry_matches_the_true_pose_after_a_run() -> None:
    run = swap_run()
    assert np.all(run.odometry_errors_mm() <= ODOMETRY_TOLERANCE_MM)
    for report, true in zip(run.result.robots, run.true_poses, strict=True):
        dh = (report.final_pose[2] - true[2] + math.pi) % (2 * math.pi) - math.pi
        assert abs(math.degrees(dh)) <= HEADING_TOLERANCE_DEG
    # and it was a real run: the robot sent round turned (robot 0 drove straight on)
    assert run.result.robots[1].turns >= 1


def test_a_run_is_deterministic_by_seed() -> None:
    scenario = load_scenario(SWAP)
    again = run_planned(scenario, build_planner(scenario, "ipso-igsa", "geodesic", 0), seed=0)
    first = swap_run()
    assert again.summary() == first.summary()
    assert np.array_equal(again.true_poses, first.true_poses)


def test_the_link_traffic_is_lean() -> None:
    """While driving, N is polled every round but K only once a move should have ended
    (the executive predicts it from the J profile); J is sent only when it changes; the
    line time the executive counts is the simulated time (virtual clock)."""
    run = swap_run()
    ex = run.result.exchanges_by_command
    moves = ex["C"]
    # K polled with every N would make K >= N; the K that remain are one per move plus
    # the polls that let virtual time pass while robots turn (no N then)
    assert moves <= ex["K"] < ex["N"] / 2
    assert ex["J"] <= moves
    assert ex["H"] <= 2 * run.result.steps * len(SWAP["robot"]) + len(SWAP["robot"])
    assert run.result.line_time_s == pytest.approx(run.sim_time, abs=0.02)


def test_the_ir_safety_stop_halts_a_robot_at_an_unexpected_obstacle() -> None:
    scenario = load_scenario(BUMP)
    planner = StraightLinePlanner([(800.0, 300.0)], step_mm=100)
    # the executive knows the table but not the block: the block is unexpected
    walls_only = KnownMap.from_scenario(dataclasses.replace(scenario, obstacles=()))
    run = run_planned(scenario, planner, config=ExecutiveConfig(max_steps=8), known_map=walls_only)
    result = run.result
    assert result.safety_stops >= 1 and not result.success
    # it got close (it was driven at the block) but never touched it
    assert 0.5 < run.truth.clearance_by_robot[0] < 25.0
    assert run.truth.obstacle_contacts == 0
    assert run.true_poses[0, 0] < 500 - BODY_RADIUS_MM
    # the first stop ended the drive short of its waypoint, by odometry as well
    assert result.robots[0].final_pose[0] < 500 - BODY_RADIUS_MM


def test_a_robot_the_bumper_stops_holds_the_teammate_driving_into_it() -> None:
    # robot 0 is stopped short of the unmapped block in the third step; robot 1, 100 mm
    # behind its waypoint and sure the way is clear (its bumper takes robot 0 for a known
    # teammate), would drive on into it: it is held where it is
    scenario = load_scenario(TRAIN)
    planner = StraightLinePlanner([(800.0, 300.0), (710.0, 300.0)], step_mm=100)
    walls_only = KnownMap.from_scenario(dataclasses.replace(scenario, obstacles=()))
    run = run_planned(scenario, planner, config=ExecutiveConfig(max_steps=3), known_map=walls_only)
    robots = run.result.robots
    assert robots[0].safety_stops == 1 and robots[1].held == 1
    assert run.truth.robot_contacts == 0 and run.truth.obstacle_contacts == 0
    assert run.true_poses[1, 0] < run.true_poses[0, 0] - 2 * BODY_RADIUS_MM
    assert run.summary()["held_drives"] == [0, 1]


def test_without_the_safety_stop_the_same_drive_hits_the_block() -> None:
    scenario = load_scenario(BUMP)
    planner = StraightLinePlanner([(800.0, 300.0)], step_mm=100)
    config = ExecutiveConfig(max_steps=5, safety_thresholds=(0,) * 8)
    run = run_planned(scenario, planner, config=config)
    assert run.result.safety_stops == 0
    assert run.truth.obstacle_contacts >= 1


def test_profile_prediction_matches_the_emulated_motor() -> None:
    """Predicted J move durations against the firmware's profile, in simulated time."""
    scenario = load_scenario(BUMP)
    cases = [(20, 128, 875), (11, 128, 875), (11, 128, 100), (5, 40, 300), (3, 5, 200)]
    with Server.from_scenario(scenario, transport="inproc", baud=115200, clock="virtual") as srv:
        robot = Khepera(srv.client(0), timeout=2.0)
        for speed, acc, distance in cases:
            robot.set_profile(speed, acc)
            left, right = robot.read_position()
            t0 = srv.sim_time()
            robot.set_position_target(left - distance, right - distance)  # backwards: room
            while not (status := robot.read_status()).left_on_target or not status[3]:
                pass
            actual = srv.sim_time() - t0
            assert actual == pytest.approx(profile_seconds(distance, speed, acc), abs=0.03)
