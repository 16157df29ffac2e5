"""One call to record (and optionally film) a run: what ``run``, ``serve``, ``drive`` and
``demo`` use for ``--record`` and ``--video``.

::

    with record_run(sim, "out.mcap", seed=1, clock_mode="virtual", server=srv,
                    video="out.mp4") as session:
        ...                                   # run; session.recorder.planner_step(...) etc.
    # the file is finalised, the video finished, even after Ctrl-C / SIGTERM
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from khsim.base.signals import interrupt_on_sigterm
from khsim.sinks.recording.probe import SimProbe
from khsim.sinks.recording.publisher import Sink
from khsim.sinks.recording.writer import Recorder

if TYPE_CHECKING:
    from firmware_emu.server import Server
    from khsim.sim.simulation import Simulation
    from khsim.sinks.render.movie import MovieMaker


@dataclass
class RunSession:
    recorder: Recorder  # write(), planner_step(), log(), metrics()
    probe: SimProbe
    movie: MovieMaker | None  # when filming
    path: Path | None
    video: Path | None

    def describe(self) -> str:
        """Where the recording and the video are (one line each)."""
        lines = [f"recording: {self.path}"] if self.path is not None else []
        if self.video is not None:
            frames = self.movie.frames if self.movie is not None else 0
            lines.append(f"video: {self.video} ({frames} frames)")
        return "\n".join(lines)


@contextlib.contextmanager
def record_run(
    sim: Simulation,
    path: str | Path | None,
    *,
    seed: int | None = None,
    clock_mode: str = "free",
    baud: int | None = None,
    server: Server | None = None,
    video: str | Path | None = None,
    video_size: tuple[int, int] = (1280, 720),
    fps: float = 30.0,
    speed: float = 1.0,
    view: str = "2d",
    pose_hz: float = 50.0,
    sensor_hz: float = 25.0,
    command_line: list[str] | None = None,
    extra_metadata: dict[str, str] | None = None,
    progress: bool = False,
    overwrite: bool = True,
    sinks: Sequence[Sink] = (),
) -> Iterator[RunSession]:
    """Record ``sim`` into ``path`` (None: no file) and film it into ``video`` (None: no
    video) for the duration of the block. With ``server`` (a
    ``firmware_emu.server.Server``), every serial exchange and server event is recorded
    too. ``sinks`` (live servers, ...) get every message as well. SIGTERM is turned into
    ``KeyboardInterrupt`` inside the block so the file is always finalised.
    ``overwrite=False`` refuses an existing ``path`` (:class:`RecordingError`)."""
    with interrupt_on_sigterm():
        recorder = Recorder(
            path,
            sim.scenario,
            seed=seed,
            clock_mode=clock_mode,
            baud=baud,
            command_line=command_line,
            extra_metadata={
                "sensing": str(getattr(sim, "sensing", True)),
                **(extra_metadata or {}),
            },
            overwrite=overwrite,
            sinks=sinks,
        )
        movie = None
        restore: list[Callable[[], None]] = []
        try:
            if video is not None:
                from khsim.sinks.render.movie import MovieMaker

                movie = MovieMaker(
                    sim.scenario,
                    video,
                    *video_size,
                    fps=fps,
                    speed=speed,
                    view=view,
                    progress=progress,
                )
                recorder.subscribe(movie)
            probe = SimProbe(
                sim, [recorder.write], pose_hz=pose_hz, sensor_hz=sensor_hz, wants=recorder.wants
            ).attach()
            if server is not None:
                restore.append(chain_hook(server, "on_exchange", recorder.on_exchange))
                restore.append(chain_hook(server, "on_event", recorder.on_event))
            session = RunSession(
                recorder, probe, movie, recorder.path, Path(video) if video else None
            )
            status = "complete"
            try:
                yield session
            except KeyboardInterrupt:
                status = "interrupted"
                raise
            finally:
                probe.sample(float(sim.time))  # the final state, exactly
                probe.detach()
                for undo in restore:
                    undo()
                recorder.close(status)
        finally:
            recorder.close("error")  # no-op when already closed
            if movie is not None:
                movie.close(float(sim.time))


def chain_hook(owner: Any, attr: str, hook: Callable[..., None]) -> Callable[[], None]:
    """Make ``owner.<attr>`` call its previous hook (if any), then ``hook``; returns the
    function that puts the previous hook back."""
    previous = getattr(owner, attr, None)
    if previous is None:
        setattr(owner, attr, hook)
    else:

        def both(*args: Any) -> None:
            previous(*args)
            hook(*args)

        setattr(owner, attr, both)
    return lambda: setattr(owner, attr, previous)
