"""``khsim run SCENARIO --controller NAME``: a built-in controller drives the robots over
emulated serial links (:func:`khsim.integration.controlled_run.run_controlled`), recorded."""

from __future__ import annotations

import argparse
import json

from khsim.base import argtypes
from khsim.cli.commands._record_options import DEFAULT, served_recording
from khsim.sim.scenario.limits import MAX_OBJECTS

DEFAULT_SECONDS = 600.0


def add_controlled_arguments(parser: argparse.ArgumentParser) -> None:
    """``--controller``: a built-in controller over the serial links (``--fast``,
    ``--baud`` and ``--json`` as with ``--planner``)."""
    from khsim.integration.controlled_run import CONTROLLERS

    group = parser.add_argument_group("controlled run (instead of wandering)")
    group.add_argument(
        "--controller",
        choices=sorted(CONTROLLERS),
        default=None,
        help="drive the robots with this built-in controller over emulated serial links, "
        f"recorded (--seconds default {DEFAULT_SECONDS:g})",
    )
    group.add_argument(
        "--until-delivered",
        type=argtypes.int_in(1, MAX_OBJECTS),
        default=None,
        metavar="N",
        help="with --controller forage: end the run once N objects are in the nest, "
        "%(type)s (checked every simulated second; --seconds still bounds it)",
    )


def main(args: argparse.Namespace) -> int:
    """``khsim run SCENARIO --controller NAME [--seconds S] [--fast] [--json] ...``."""
    from khsim.integration.controlled_run import run_controlled
    from khsim.sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    seconds = DEFAULT_SECONDS if args.seconds is None else args.seconds
    if args.record is None:
        args.record = DEFAULT  # a controlled run is always recorded
    record, sessions = served_recording(args)

    run = run_controlled(
        scenario,
        args.controller,
        seconds=seconds,
        transport="inproc" if args.fast else "pty",
        baud=args.baud,
        seed=args.seed,
        record=record,
        until_delivered=args.until_delivered,
    )
    summary = run.summary()
    if sessions and sessions[0] is not None and sessions[0].path is not None:
        summary["recording"] = str(sessions[0].path)
    if args.json:
        print(json.dumps(summary))
        return 0
    links = "in-process links" if args.fast else "ptys"
    print(
        f"{scenario.name}, controller {args.controller}, seed {args.seed}, {links}, "
        f"{args.baud} baud virtual clock, {run.sim_time:.2f} s simulated, "
        f"{run.exchanges} exchanges"
    )
    if run.delivered is not None:
        print(f"delivered: {run.delivered} of {len(run.objects)} objects in the nest")
    if sessions and sessions[0] is not None:
        print(sessions[0].describe())
    return 0
