"""``khsim demo [--out DIR]``: the project in one command.

Runs the built-in ``paper-table1`` map with IPSO–IGSA planning for six emulated Khepera
IIs, driven over pseudo-terminals by the same executive that drives real robots
(virtual clock, so the run is the same on any machine), and writes into ``DIR``:

- ``paper-table1.mcap``: the recording (open it in Foxglove, or ``khsim replay`` it),
- ``paper-table1.mp4``: an H.264 video of the run, rendered as it runs,
- ``stills/``: initial, intermediate and final frames as PNG (like the paper's figures),

then prints where they are and the run's metrics. An earlier demo's files in ``DIR`` are
not replaced unless ``--overwrite`` is given (which also removes its old stills).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from khsim.base import argtypes
from khsim.base.pacing import DEFAULT_BAUD
from khsim.cli.commands._planner_options import names
from planner.names import PAPER_ALGORITHMS, Algorithm, Coordination, Variant

HELP = "plan paper-table1 with IPSO-IGSA over emulated serial links; write MCAP, MP4, stills"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="output folder (default recordings/demo-<UTC time>)",
    )
    parser.add_argument(
        "--scenario", default="paper-table1", help="scenario (default paper-table1)"
    )
    parser.add_argument(
        "--algorithm", choices=names(PAPER_ALGORITHMS), default=Algorithm.IPSO_IGSA.value
    )
    parser.add_argument("--variant", choices=names(Variant), default=Variant.GEODESIC.value)
    parser.add_argument(
        "--coordination",
        choices=names(Coordination),
        default=Coordination.RULES.value,
        help="how robots resolve each other; default rules, under which the optimiser "
        "chooses every move (spacetime, the geodesic default elsewhere, plans the moves "
        "itself)",
    )
    parser.add_argument(
        "--seed", type=argtypes.seed, default=1, help="world and planner seed, %(type)s"
    )
    parser.add_argument(
        "--baud", type=argtypes.baud, default=DEFAULT_BAUD, help="emulated line speed, %(type)s"
    )
    parser.add_argument("--fast", action="store_true", help="in-process links instead of ptys")
    parser.add_argument("--video-size", default="1280x720", metavar="WxH")
    parser.add_argument(
        "--video-speed", type=argtypes.speed_up, default=2.0, help="speed-up, %(type)s"
    )
    parser.add_argument(
        "--stills", type=argtypes.stills, default=5, help="number of stills, %(type)s"
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier demo's recording, video and stills in --out",
    )
    from khsim.cli.commands._record_options import add_live_arguments

    add_live_arguments(parser)


def main(args: argparse.Namespace) -> int:
    from khsim.base.argtypes import parse_size
    from khsim.base.errors import KhsimError
    from khsim.base.pacing import check_baud
    from khsim.cli.commands._record_options import free_path
    from khsim.cli.commands._run_report import exit_status, print_summary
    from khsim.integration.planned_run import run_planned
    from khsim.integration.replay import MAX_STILLS, write_stills
    from khsim.sim.scenario import load_scenario
    from khsim.sinks.recording.reader import open_recording
    from khsim.sinks.recording.session import record_run
    from planner.hil import build_planner

    check_baud(args.baud)  # every option is checked before the (long) run starts
    video_size = parse_size(args.video_size, (1280, 720), flag="--video-size")
    if args.stills > MAX_STILLS:
        raise KhsimError(f"--stills must be 1..{MAX_STILLS}, not {args.stills}")
    scenario = load_scenario(args.scenario)
    out = Path(args.out) if args.out else free_path(default_out_dir())
    mcap_path = out / f"{scenario.name}.mcap"
    video_path = out / f"{scenario.name}.mp4"
    old_stills = check_demo_outputs(out, scenario.name, args.overwrite)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise KhsimError(f"{out}: exists and is not a folder (--out wants a folder)") from None
    except OSError as err:
        raise KhsimError(f"{out}: cannot create folder: {err.strerror}") from None

    from khsim.cli.commands._record_options import live_sinks, steered

    @contextlib.contextmanager
    def record(sim: Any, server: Any) -> Iterator[Any]:
        with (
            live_sinks(args, scenario=sim.scenario, server=server) as sinks,
            record_run(
                sim,
                mcap_path,
                seed=args.seed,
                clock_mode="virtual",
                baud=args.baud,
                server=server,
                video=video_path,
                video_size=video_size,
                speed=args.video_speed,
                command_line=sys.argv,
                extra_metadata={"algorithm": args.algorithm, "variant": args.variant},
                sinks=sinks,
            ) as session,
        ):
            yield session

    planner = build_planner(
        scenario, args.algorithm, args.variant, args.seed, coordination=args.coordination
    )
    planner = steered(args, planner, scenario)  # --live/--view: pause between steps, goals
    links = "in-process links" if args.fast else "ptys"
    if not args.json:
        print(
            f"demo: {scenario.name}, {args.algorithm} ({args.variant}), seed {args.seed}, "
            f"{len(scenario.robots)} emulated robots over {links} at {args.baud} baud"
        )
    run = run_planned(
        scenario,
        planner,
        transport="inproc" if args.fast else "pty",
        baud=args.baud,
        seed=args.seed,
        record=record,
    )
    for old in old_stills:  # an earlier demo's (--overwrite): its step labels may differ
        old.unlink(missing_ok=True)
    stills = write_stills(open_recording(mcap_path), out / "stills", count=args.stills)
    summary = run.summary()
    summary["outputs"] = {
        "recording": str(mcap_path),
        "video": str(video_path),
        "stills": [str(p) for p in stills],
    }
    print_summary(summary, args.json, header=scenario.name)
    if not args.json:
        print(f"recording: {mcap_path}\nvideo:     {video_path}\nstills:    {out / 'stills'}/")
    return exit_status(run.result)


def check_demo_outputs(out: Path, scenario_name: str, overwrite: bool) -> list[Path]:
    """Refuse (without ``overwrite``) an ``out`` holding an earlier demo's recording, video
    or stills; returns those stills (to remove before the new ones are written)."""
    from khsim.cli.commands._record_options import refuse_existing

    if not out.is_dir():
        return []  # a file there is refused when the folder is made
    refuse_existing(out / f"{scenario_name}.mcap", "--out", overwrite)
    refuse_existing(out / f"{scenario_name}.mp4", "--out", overwrite)
    stills = sorted((out / "stills").glob(f"{scenario_name}-[0-9][0-9]-*.png"))
    if stills and not overwrite:
        refuse_existing(stills[0], "--out", overwrite)
    return stills


def default_out_dir(now: dt.datetime | None = None) -> Path:
    stamp = (now or dt.datetime.now(dt.UTC)).strftime("%Y%m%dT%H%M%SZ")
    return Path("recordings") / f"demo-{stamp}"
