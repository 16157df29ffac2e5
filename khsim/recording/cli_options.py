"""The ``--record`` / ``--video`` options shared by ``run``, ``serve``, ``drive`` and ``demo``.

::

    add_record_arguments(parser)                  # in add_arguments
    with recording_for(args, sim, clock_mode="virtual", server=srv) as session:
        ...                                       # session is None when neither option is given
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from khsim.argtypes import frame_rate, positive_float
from khsim.recording.session import RunSession, record_run
from khsim.recording.writer import default_recording_path

DEFAULT = "default"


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
        "--video-fps", type=frame_rate, default=30.0, help="video frame rate (default 30)"
    )
    parser.add_argument(
        "--video-speed", type=positive_float, default=1.0, help="video speed-up (default 1)"
    )


@contextlib.contextmanager
def recording_for(
    args: argparse.Namespace,
    sim: Any,
    *,
    clock_mode: str,
    server: Any | None = None,
    baud: int | None = None,
) -> Iterator[RunSession | None]:
    """Record and/or film ``sim`` as ``args`` ask (yields None when they ask neither)."""
    from khsim.commands.replay import parse_size

    record = getattr(args, "record", None)
    video = getattr(args, "video", None)
    if record is None and video is None:
        yield None
        return
    path = default_recording_path(sim.scenario.name) if record == DEFAULT else record
    if video is not None:
        from khsim.video import VideoError, check_video_path

        check_video_path(video)  # before the recording file is created
        if path is not None and Path(video).resolve() == Path(path).resolve():
            raise VideoError(f"{video}: --video and --record name the same file")
    size = parse_size(getattr(args, "video_size", None), (1280, 720), flag="--video-size")
    with record_run(
        sim,
        path,
        seed=getattr(args, "seed", None),
        clock_mode=clock_mode,
        baud=baud,
        server=server,
        video=video,
        video_size=size,
        fps=args.video_fps,
        speed=args.video_speed,
        command_line=sys.argv,
    ) as session:
        yield session
