"""``khsim run SCENARIO``: a headless scripted wander (Braitenberg obstacle avoidance).

Structure, for options added later: ``add_arguments`` -> ``main``: load the scenario,
``build_simulation``, ``run_loop``, ``print_summary``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from khsim.base import argtypes
from khsim.base.errors import KhsimError
from khsim.cli.commands._controlled_run import add_controlled_arguments
from khsim.cli.commands._planned_run import add_planned_arguments

HELP = "run a scenario headless with every robot wandering (Braitenberg obstacle avoidance)"

DEFAULT_SCENARIO = "paper-table1"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scenario",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help=f"built-in scenario name or TOML file (default {DEFAULT_SCENARIO})",
    )
    parser.add_argument(
        "--seconds",
        type=argtypes.sim_seconds,
        default=None,
        help="simulated seconds, %(type)s (default 10; with --controller 600)",
    )
    parser.add_argument(
        "--seed", type=argtypes.seed, default=0, help="random seed, %(type)s (default 0)"
    )
    add_planned_arguments(parser)
    add_controlled_arguments(parser)
    from khsim.cli.commands._record_options import add_live_arguments, add_record_arguments

    add_record_arguments(parser)
    add_live_arguments(parser)


def build_simulation(args: argparse.Namespace):
    """The scenario and a ``Simulation`` with every robot wandering."""
    from khsim.sim.scenario import load_scenario
    from khsim.sim.simulation import Simulation
    from khsim.sim.wander import Wanderer

    if not args.seconds > 0 or not np.isfinite(args.seconds):
        raise KhsimError(f"--seconds must be a positive number, got {args.seconds}")
    scenario = load_scenario(args.scenario)
    sim = Simulation(scenario, seed=args.seed)
    sim.add_tick_callback(Wanderer(sim))
    return sim


def run_loop(sim, seconds: float, control=None) -> dict:
    """Step ``sim`` for ``seconds`` in 0.1 s slices; returns travel statistics.
    ``control`` (a ``khsim.sinks.live.loop_control.LoopControl``) may pause, pace and step it."""
    start_poses = sim.poses()
    last = start_poses[:, :2].copy()
    travelled = np.zeros(len(last))
    wall0 = time.perf_counter()
    ticks = round(seconds / 0.01)
    while sim.ticks < ticks:
        n = min(10, ticks - sim.ticks)
        sim.step((control.take(n) if control is not None else n) * 0.01)
        xy = sim.poses()[:, :2]
        travelled += np.hypot(*(xy - last).T)
        last = xy
    if control is not None:
        control.done()
    return {"wall_s": time.perf_counter() - wall0, "start": start_poses, "travelled": travelled}


def print_summary(sim, stats: dict) -> None:
    """A few lines: what ran, how fast, where the robots went."""
    s = sim.scenario
    wall = stats["wall_s"]
    print(
        f"scenario {s.name}: {s.width:.0f} x {s.height:.0f} mm, {len(s.obstacles)} obstacles, "
        f"{len(sim.robots)} robots, seed {sim.seed}"
    )
    print(
        f"simulated {sim.time:.2f} s in {wall:.2f} s wall ({sim.time / max(wall, 1e-9):.1f}x real time)"
    )
    for i, robot in enumerate(sim.robots):
        x, y, h = robot.pose
        left, right = robot.encoders
        print(
            f"  robot {i}: at ({x:7.1f}, {y:7.1f}) mm heading {np.degrees(h):6.1f} deg, "
            f"travelled {stats['travelled'][i]:7.1f} mm, encoders ({left}, {right})"
        )


def main(args: argparse.Namespace) -> int:
    from khsim.cli.commands._record_options import check_output_paths

    check_output_paths(args)  # an existing --record/--video file: refused before the run
    if args.planner is not None and getattr(args, "controller", None) is not None:
        raise KhsimError("--planner and --controller: choose one")
    if getattr(args, "until_delivered", None) is not None and args.controller is None:
        raise KhsimError("--until-delivered needs --controller (it ends a controlled run)")
    if args.planner is not None:
        from khsim.cli.commands._planned_run import main as planned_main

        return planned_main(args)
    if args.controller is not None:
        from khsim.cli.commands._controlled_run import main as controlled_main

        return controlled_main(args)
    if args.seconds is None:
        args.seconds = 10.0
    from khsim.cli.commands._record_options import recording_for
    from khsim.cli.live_options import loop_control

    sim = build_simulation(args)
    control = loop_control(args, sim)  # --live/--view: the run's one set of controls
    try:
        with recording_for(args, sim, clock_mode="free", server=control) as session:
            stats = run_loop(sim, args.seconds, control)
            print_summary(sim, stats)  # before a failed recording is reported on close
        if session is not None:
            print(session.describe())
    finally:
        sim.close()
    return 0
