"""The ``--record`` / ``--video`` / ``--overwrite`` options shared by ``run`` and ``serve``,
and the no-overwrite checks that ``drive``, ``tap``, ``demo`` and ``replay`` use too.

::

    add_record_arguments(parser)                  # in add_arguments
    check_output_paths(args)                      # early: refuse existing files up front
    with recording_for(args, sim, clock_mode="virtual", server=srv) as session:
        ...                                       # session is None when neither option is given

An existing file is never replaced unless ``--overwrite`` is given (a folder never is);
the default ``--record`` path (``recordings/<scenario>-<UTC time>.mcap``) is never an
error: when a run that started in the same second holds it, ``-2``, ``-3``, ... is added.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from khsim.base.argtypes import frame_rate, speed_up
from khsim.base.errors import KhsimError
from khsim.cli import live_options, view_options
from khsim.sinks.recording.publisher import Sink
from khsim.sinks.recording.session import RunSession, record_run
from khsim.sinks.recording.writer import RecordingError, default_recording_path

if TYPE_CHECKING:
    from firmware_emu.server import Server
    from khsim.sim.scenario import Scenario
    from khsim.sim.simulation import Simulation
    from khsim.sinks.live.loop_control import LoopControl
    from khsim.sinks.steering import SteeredServer
    from planner.hil.executive import StepPlannerLike

    # what runs a run the live sinks control: the emulator, it steered, or a loop
    RunServer = Server | SteeredServer | LoopControl

DEFAULT = "default"
OVERWRITE_HELP = "replace existing --record/--video files"
# Live sinks (Foxglove server, browser view): modules with ``add_arguments(parser)`` and
# ``open_sinks(args, *, scenario, server, sim) -> ContextManager[list[Sink]]`` (an empty list
# when their options are not given). ``add_live_arguments`` adds their options to a
# command; ``recording_for`` opens their sinks on the run's one publish path.
SINK_PROVIDERS: tuple[Any, ...] = (live_options, view_options)


def add_live_arguments(parser: argparse.ArgumentParser) -> None:
    """Add every live sink's options (``--live``, ``--view``, ...)."""
    for provider in SINK_PROVIDERS:
        provider.add_arguments(parser)


def steered(
    args: argparse.Namespace, planner: StepPlannerLike, scenario: Scenario
) -> StepPlannerLike:
    """With a live view (``--live``, ``--view``): ``planner`` wrapped in a
    :class:`khsim.sinks.steering.Steering` (pause, single steps and new goals between planner
    steps; kept as ``args.steering`` for :func:`live_sinks`). Without: ``planner``."""
    if getattr(args, "live", None) is None and getattr(args, "view", None) is None:
        return planner
    from khsim.sinks.steering import Steering

    args.steering = Steering(planner, scenario)
    return args.steering


@contextlib.contextmanager
def live_sinks(
    args: argparse.Namespace,
    *,
    scenario: Scenario,
    server: RunServer | None = None,
    sim: Simulation | None = None,
) -> Iterator[list]:
    """Open the live sinks ``args`` ask for (closed when the block ends). ``sim`` is the
    simulation when no server runs it; a planned run steered by :func:`steered` is
    controlled through a :class:`khsim.sinks.steering.SteeredServer`."""
    steering = getattr(args, "steering", None)
    if steering is not None and server is not None:
        from khsim.sinks.steering import SteeredServer

        server = SteeredServer(server, steering)
    with contextlib.ExitStack() as stack:
        sinks: list = []
        for provider in SINK_PROVIDERS:
            sinks += stack.enter_context(
                provider.open_sinks(args, scenario=scenario, server=server, sim=sim)
            )
        yield sinks


def add_overwrite_argument(parser: argparse.ArgumentParser, help: str = OVERWRITE_HELP) -> None:
    """Add ``--overwrite`` (without it, an existing output file is an error)."""
    parser.add_argument("--overwrite", action="store_true", help=help)


def refuse_existing(
    path: str | Path, flag: str, overwrite: bool, error: type[KhsimError] = RecordingError
) -> None:
    """Raise ``error`` when ``path`` is a folder, or exists and ``overwrite`` is false.

    Call it before any file is created: the message says nothing was written.
    A dangling symlink counts as existing (writing would create its target).
    """
    p = Path(path)
    if p.is_dir():
        raise error(f"{p}: is a folder ({flag} wants a file name); nothing was written")
    if not overwrite and (p.exists() or p.is_symlink()):
        raise error(f"{p}: already exists (pass --overwrite to replace it); nothing was written")


def free_path(path: Path) -> Path:
    """``path`` if nothing is there, else the first free ``<stem>-2<suffix>``, ``-3``, ..."""
    candidate, n = path, 1
    while candidate.exists() or candidate.is_symlink():
        n += 1
        candidate = path.with_name(f"{path.stem}-{n}{path.suffix}")
    return candidate


def record_path(record: str | None, scenario_name: str, overwrite: bool) -> Path | None:
    """The file ``--record`` writes: None when not given; ``DEFAULT`` gives a free default
    path; an explicit path goes through :func:`refuse_existing`."""
    if record is None:
        return None
    if record == DEFAULT:
        return free_path(default_recording_path(scenario_name))
    refuse_existing(record, "--record", overwrite)
    return Path(record)


def check_output_paths(args: argparse.Namespace) -> None:
    """Refuse bad explicit ``--record`` / ``--video`` paths (existing files without
    ``--overwrite``, folders, an unknown video type, both naming one file) before
    anything is created. :func:`recording_for` calls it too; call it early where a
    command builds something first (a server's ptys and links)."""
    record = getattr(args, "record", None)
    video = getattr(args, "video", None)
    overwrite = bool(getattr(args, "overwrite", False))
    if record not in (None, DEFAULT):
        refuse_existing(record, "--record", overwrite)
    check_ros2(args)
    if video is not None:
        from khsim.sinks.video import VideoError, check_video_path

        refuse_existing(video, "--video", overwrite, VideoError)
        check_video_path(video)
        if record not in (None, DEFAULT) and Path(video).resolve() == Path(record).resolve():
            raise VideoError(f"{video}: --video and --record name the same file")


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--record [PATH]``, ``--video OUT`` and the video options."""
    parser.add_argument(
        "--record",
        nargs="?",
        const=DEFAULT,
        default=None,
        metavar="PATH",
        help="record the run to an MCAP file (default path: recordings/<scenario>-<UTC time>.mcap)",
    )
    parser.add_argument(
        "--video",
        default=None,
        metavar="OUT",
        help="render a video as the run goes (.mp4 H.264 or .webm VP9)",
    )
    parser.add_argument(
        "--video-size",
        default="1280x720",
        metavar="WxH",
        help="video size (default 1280x720, up to 3840x2160)",
    )
    parser.add_argument(
        "--video-fps",
        type=frame_rate,
        default=30.0,
        help="video frame rate, %(type)s (default 30)",
    )
    parser.add_argument(
        "--video-speed", type=speed_up, default=1.0, help="video speed-up, %(type)s (default 1)"
    )
    add_ros2_arguments(
        parser,
        "--ros2",
        "when the run ends, also export its recording as a "
        "ROS 2 bag folder DIR (records to the default path unless --record)",
    )
    add_overwrite_argument(parser)


def add_ros2_arguments(parser: argparse.ArgumentParser, flag: str, help: str) -> None:
    """Add ``flag DIR`` (a rosbag2 folder to write) and ``--ros2-storage``."""
    parser.add_argument(flag, default=None, metavar="DIR", help=help)
    parser.add_argument(
        "--ros2-storage",
        choices=("sqlite3", "mcap"),
        default="sqlite3",
        help="the ROS 2 bag's storage (default sqlite3)",
    )


def export_ros2_bag(recording: str | Path, out: str, storage: str, overwrite: bool) -> dict:
    """Export a finalised recording as a ROS 2 bag; one line on stderr says what."""
    from khsim.sinks.recording.reader import open_recording
    from khsim.sinks.recording.ros2 import export_ros2

    done = export_ros2(open_recording(recording), out, storage, overwrite)
    n = sum(t["count"] for t in done["topics"].values())
    print(
        f"ros2 bag   {out} ({storage}, {n} messages on {len(done['topics'])} topics)",
        file=sys.stderr,
        flush=True,
    )
    return done


def check_ros2(args: argparse.Namespace) -> None:
    """Refuse ``--ros2 DIR`` early: rosbags missing, or DIR there without ``--overwrite``."""
    out = getattr(args, "ros2", None)
    if out is None:
        return
    from khsim.sinks.recording.ros2_bag import Ros2ExportError, typestore

    typestore()  # rosbags is installed
    p = Path(out)
    if (p.exists() or p.is_symlink()) and not (getattr(args, "overwrite", False) and p.is_dir()):
        raise Ros2ExportError(
            f"{p}: already exists (pass --overwrite to replace a bag folder); nothing was written"
        )


def served_recording(args: argparse.Namespace) -> tuple[Any, list[RunSession | None]]:
    """The ``record(sim, server)`` hook that ``run_planned`` and ``run_controlled`` take
    (:func:`recording_for` on the virtual clock), and the list its session lands in."""
    sessions: list[RunSession | None] = []

    @contextlib.contextmanager
    def record(sim: Simulation, server: Server) -> Iterator[RunSession | None]:
        with recording_for(args, sim, clock_mode="virtual", server=server, baud=args.baud) as s:
            sessions.append(s)
            yield s

    return record, sessions


@contextlib.contextmanager
def recording_for(
    args: argparse.Namespace,
    sim: Simulation,
    *,
    clock_mode: str,
    server: Server | None = None,
    baud: int | None = None,
    sinks: Sequence[Sink] = (),
) -> Iterator[RunSession | None]:
    """Record and/or film ``sim`` as ``args`` ask, and publish to ``sinks`` (live views);
    yields None when there is nothing to do."""
    from khsim.base.argtypes import parse_size

    ros2 = getattr(args, "ros2", None)
    record = getattr(args, "record", None)
    if ros2 is not None and record is None:
        record = DEFAULT  # the bag is exported from the recording
    video = getattr(args, "video", None)
    check_output_paths(args)  # before the recording file or a live server is made
    with contextlib.ExitStack() as stack:
        sinks = [
            *sinks,
            *stack.enter_context(live_sinks(args, scenario=sim.scenario, server=server, sim=sim)),
        ]
        if record is None and video is None and not sinks:
            yield None
            return
        size = parse_size(getattr(args, "video_size", None), (1280, 720), flag="--video-size")
        path = record_path(record, sim.scenario.name, bool(getattr(args, "overwrite", False)))
        session = stack.enter_context(
            _record(args, sim, path, size, clock_mode, server, baud, sinks)
        )
        _record_page_planners(sinks, session, server)
        try:
            yield session
        except KeyboardInterrupt:
            # finalise the recording as interrupted (the exception reaches its exit), then
            # export it too; the stack is empty afterwards, so leaving the block is a no-op
            stack.__exit__(*sys.exc_info())
            if ros2 is not None and path is not None:
                export_ros2_bag(path, ros2, args.ros2_storage, bool(args.overwrite))
            raise
    if ros2 is not None and path is not None:
        export_ros2_bag(path, ros2, args.ros2_storage, bool(getattr(args, "overwrite", False)))


def _record_page_planners(sinks: Sequence[Sink], session: RunSession, server: Any) -> None:
    """The planner a browser page starts (``khsim serve --view``'s autopilot) has its steps
    recorded like a planned run's: each start gets a new :class:`PlannerRecorder`, which
    also hands them to every sink (the page draws them from there)."""
    from khsim.sinks.recording.planner_hooks import PlannerRecorder
    from planner.names import Algorithm

    for sink in sinks:
        autopilot = getattr(sink, "autopilot", None)
        if autopilot is not None and server is not None:
            autopilot.recording = functools.partial(
                PlannerRecorder, session.recorder, server.sim_time, str(Algorithm.IPSO_IGSA)
            )


def _record(
    args: argparse.Namespace,
    sim: Simulation,
    path: Path | None,
    size: tuple[int, int],
    clock_mode: str,
    server: Server | None,
    baud: int | None,
    sinks: Sequence[Sink],
) -> contextlib.AbstractContextManager[RunSession]:
    video = getattr(args, "video", None)
    return record_run(
        sim,
        path,
        seed=getattr(args, "seed", None),
        clock_mode=clock_mode,
        baud=baud,
        server=server,
        video=video,
        video_size=size,
        fps=getattr(args, "video_fps", 30.0),
        speed=getattr(args, "video_speed", 1.0),
        command_line=sys.argv,
        overwrite=bool(getattr(args, "overwrite", False)),
        sinks=sinks,
    )
