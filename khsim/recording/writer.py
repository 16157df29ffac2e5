"""The MCAP recorder: topics, metadata, the scenario attachment, safe finalisation.

A :class:`Recorder` writes one MCAP file with zstd-compressed chunks and every index
(chunk, message, attachment, metadata), JSON messages with ``jsonschema`` schemas.

Losing nothing:

* ``with Recorder(...)`` finalises the file (summary, indexes, footer) on any exit,
  exceptions and ``KeyboardInterrupt`` included; :func:`interrupt_on_sigterm` makes
  SIGTERM behave like Ctrl-C, so a terminated CLI run finalises too.
* A killed process (SIGKILL, power loss) cannot finalise, so the recorder closes the open
  chunk and flushes it to the OS at least every ``flush_interval_s`` of wall time (and
  whenever a chunk fills). Everything up to the last flush reads back with
  :func:`khsim.recording.reader.read_messages` (tolerant of a missing summary/footer).
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import datetime as dt
import functools
import importlib.metadata
import json
import logging
import platform
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import orjson

from khsim import __version__
from khsim.errors import KhsimError
from khsim.recording import foxglove
from khsim.recording.mcap_writer import ChunkedWriter
from khsim.recording.schemas import TOPICS
from khsim.scenario import Scenario

JSON = dict[str, Any]
Sink = Callable[[str, JSON, float], None]
PROFILE = "khsim"
RUN_METADATA = "khsim.run"
FINAL_METADATA = "khsim.final"
SCENARIO_TOML = "scenario.toml"
SCENARIO_JSON = "scenario.json"
_VERSIONED = ("khsim", "pybullet", "numpy", "mcap", "zstandard", "opencv-python-headless", "av")
_LOGGERS = ("khsim", "firmware_emu", "planner")


class RecordingError(KhsimError):
    """The recording file cannot be created or written."""


def default_recording_path(scenario_name: str, now: dt.datetime | None = None) -> Path:
    """``recordings/<scenario>-<UTC timestamp>.mcap`` (relative to the working folder)."""
    now = now or dt.datetime.now(dt.UTC)
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in scenario_name) or "run"
    return Path("recordings") / f"{safe}-{now.strftime('%Y%m%dT%H%M%SZ')}.mcap"


@functools.cache
def package_versions() -> dict[str, str]:
    """Versions of the packages that shape a recording, plus Python's."""
    versions = {"python": platform.python_version()}
    for name in _VERSIONED:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "absent"
    versions["khsim"] = __version__
    return versions


def scenario_to_json(scenario: Scenario) -> str:
    """The resolved scenario (millimetres, scale applied) as JSON, without its TOML text."""
    data = dataclasses.asdict(scenario)
    data.pop("text", None)
    return json.dumps(data, indent=1)


class Recorder:
    """Writes one run to an MCAP file.

    ``path=None`` writes no file: the recorder then only forwards messages to its sinks
    (a live video without a recording). ``write(topic, message, t)`` is the single entry point (``t``: seconds on the run's
    timeline, the simulated time); the helpers below build the messages of each topic.
    ``subscribe(sink)`` forwards every written message to ``sink(topic, message, t)``
    as well (the live video renderer listens this way). Thread-safe.
    """

    def __init__(
        self,
        path: str | Path | None,
        scenario: Scenario | None = None,
        *,
        seed: int | None = None,
        clock_mode: str = "free",
        baud: int | None = None,
        command_line: list[str] | None = None,
        extra_metadata: dict[str, str] | None = None,
        chunk_size: int = 512 * 1024,
        flush_interval_s: float = 1.0,
        capture_logs: bool = True,
        overwrite: bool = True,
    ) -> None:
        self.path = None if path is None else Path(path)
        self.scenario = scenario
        self._lock = threading.RLock()
        self._channels: dict[str, int] = {}
        self._sinks: list[Sink] = []
        self._flush_interval = flush_interval_s
        self._last_flush = time.monotonic()
        self.message_count = 0
        self.last_time = 0.0
        self.closed = False
        self._writer: ChunkedWriter | None = None
        self._log_handler: _RecorderLogHandler | None = None
        self.error: RecordingError | None = None  # a failed write, raised by close()
        if self.path is not None:
            self._open(self.path, chunk_size, overwrite)
            try:
                self._write_run_metadata(seed, clock_mode, baud, command_line, extra_metadata or {})
                if scenario is not None:
                    self._attach_scenario(scenario)
                    self.write("/scene", foxglove.scene_update(scenario), 0.0)
                self._writer.flush()
            except OSError as err:
                self._write_failed(err)
            if capture_logs:
                self._log_handler = _RecorderLogHandler(self)
                for name in _LOGGERS:
                    logging.getLogger(name).addHandler(self._log_handler)

    def _open(self, path: Path, chunk_size: int, overwrite: bool) -> None:
        """Create the file; ``overwrite=False`` refuses an existing one atomically."""
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(path, "wb" if overwrite else "xb")  # noqa: SIM115 - close()
        except FileExistsError:
            raise RecordingError(
                f"{path}: already exists (pass --overwrite to replace it); nothing was written"
            ) from None
        except OSError as err:
            raise RecordingError(f"{path}: cannot create recording: {err.strerror}") from err
        self._writer = ChunkedWriter(self._file, chunk_size=chunk_size)
        self._writer.start(profile=PROFILE, library=f"khsim {__version__}")

    # ------------------------------------------------------------ setup records

    def _write_run_metadata(
        self,
        seed: int | None,
        clock_mode: str,
        baud: int | None,
        command_line: list[str] | None,
        extra: dict[str, str],
    ) -> None:
        meta = {
            "scenario": self.scenario.name if self.scenario else "",
            "scenario_source": self.scenario.source if self.scenario else "",
            "robots": str(len(self.scenario.robots)) if self.scenario else "",
            "seed": "" if seed is None else str(seed),
            "clock_mode": clock_mode,
            "baud": "" if baud is None else str(baud),
            "command_line": json.dumps(sys.argv if command_line is None else command_line),
            "started_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        }
        meta.update({f"version.{k}": v for k, v in dict(package_versions()).items()})
        meta.update({str(k): str(v) for k, v in extra.items()})
        self._writer.add_metadata(RUN_METADATA, meta)

    def _attach_scenario(self, scenario: Scenario) -> None:
        if scenario.text is not None:
            self._writer.add_attachment(
                0, 0, SCENARIO_TOML, "application/toml", scenario.text.encode()
            )
        self._writer.add_attachment(
            0, 0, SCENARIO_JSON, "application/json", scenario_to_json(scenario).encode()
        )

    # ------------------------------------------------------------ messages

    def subscribe(self, sink: Sink) -> None:
        """Also send every message written from now on to ``sink(topic, message, t)``."""
        self._sinks.append(sink)

    def write(self, topic: str, message: JSON, t: float) -> None:
        """Record ``message`` on ``topic`` at time ``t`` (seconds on the run's timeline)."""
        _GATE.depth += 1  # (inlined _GATE.closed(): this is the hot path)
        try:
            with self._lock:
                if self.closed:
                    return
                self.last_time = max(self.last_time, t)
                if self._writer is not None:
                    self._add(topic, message, t)
        finally:
            _GATE.leave()
        for sink in self._sinks:
            sink(topic, message, t)

    def _add(self, topic: str, message: JSON, t: float) -> None:
        data = orjson.dumps(message, option=orjson.OPT_SERIALIZE_NUMPY)
        ns = max(0, round(t * 1e9))  # foxglove.time_ns, inlined (hot path)
        try:
            channel = self._channels.get(topic) or self._register(topic)
            self._writer.add_message(channel, ns, data, ns)
            self.message_count += 1
            now = time.monotonic()
            if now - self._last_flush >= self._flush_interval:
                self._writer.flush()
                self._last_flush = now
        except OSError as err:  # a full disk, a vanished mount, a file size limit
            self._write_failed(err)

    def _write_failed(self, err: OSError) -> None:
        """Stop writing (the run goes on, sinks still get messages); keep the file as it
        is on disk, readable up to its last whole chunk; :meth:`close` raises the error."""
        reason = err.strerror or str(err) or type(err).__name__
        self.error = RecordingError(
            f"{self.path}: could not write the recording: {reason} "
            f"(at {self.last_time:.2f} s of the run); the file keeps what reached the disk before"
        )
        self._writer = None
        with contextlib.suppress(OSError):
            self._file.close()  # flushing the rest fails again: nothing more is written

    def _register(self, topic: str) -> int:
        spec = TOPICS[topic]
        schema_id = self._writer.register_schema(
            spec.schema_name, "jsonschema", spec.schema_bytes()
        )
        channel = self._writer.register_channel(topic, "json", schema_id)
        self._channels[topic] = channel
        return channel

    def on_exchange(
        self, robot_id: int, direction: str, data: bytes, t_sim: float, t_wall: float
    ) -> None:
        """Record bytes crossing robot ``robot_id``'s link (the firmware server's hook).

        ``direction`` is ``"rx"`` (bytes the robot received) or ``"tx"`` (bytes it sent).
        """
        message = {
            "timestamp": foxglove.stamp(t_sim),
            "robot": int(robot_id),
            "direction": direction,
            "data_base64": _b64(data),
            "text": data.decode("latin-1").encode("unicode_escape").decode("ascii"),
            "t_sim": float(t_sim),
            "t_wall": float(t_wall),
        }
        self.write("/serial", message, t_sim)

    def planner_step(
        self,
        t: float,
        robot: int,
        step: int,
        waypoint: tuple[float, float],
        best_fitness: float | None,
        optimiser: str,
        path: list[tuple[float, float]] | None = None,
        **extra: int,
    ) -> None:
        """Record one planner step; ``path`` (waypoints so far) also draws in Foxglove."""
        message: JSON = {
            "timestamp": foxglove.stamp(t),
            "robot": int(robot),
            "step": int(step),
            "waypoint": {"x": float(waypoint[0]), "y": float(waypoint[1])},
            "best_fitness": None if best_fitness is None else float(best_fitness),
            "optimiser": str(optimiser),
        }
        message.update({k: int(v) for k, v in extra.items() if k in ("iterations", "evaluations")})
        self.write("/planner/steps", message, t)
        if path:
            self.write("/planner/markers", foxglove.waypoint_markers(t, robot, path), t)

    def log(self, t: float, level: int, message: str, name: str = "khsim") -> None:
        """Record a log line (``level``: 1 DEBUG .. 5 FATAL, Foxglove's levels)."""
        self.write("/log", foxglove.log(t, level, message, name), t)

    def metrics(
        self, t: float, summary: dict[str, Any], per_robot: list[dict[str, Any]] | None = None
    ) -> None:
        """Record the run's final metrics (``per_robot`` items need a ``robot`` key)."""
        message = {
            "timestamp": foxglove.stamp(t),
            "summary": {str(k): _metric(v) for k, v in summary.items()},
            "per_robot": [{str(k): _metric(v) for k, v in r.items()} for r in per_robot or []],
        }
        self.write("/metrics", message, t)

    # ------------------------------------------------------------ finishing

    def close(self, status: str = "complete") -> None:
        """Write the final metadata, the summary and the footer; close the file. Idempotent.

        Raises :class:`RecordingError` (once) if a write failed during the run or now.
        """
        with _GATE.closed(), self._lock:
            if self.closed:
                return
            self.closed = True
            if self._log_handler:
                for name in _LOGGERS:
                    logging.getLogger(name).removeHandler(self._log_handler)
            if self._writer is not None:
                self._finish(status)
        if self.error is not None:
            raise self.error

    def _finish(self, status: str) -> None:
        final = {
            "status": status,
            "duration_s": repr(self.last_time),
            "messages": str(self.message_count),
            "ended_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        }
        try:
            self._writer.add_metadata(FINAL_METADATA, final)
            self._writer.finish()
            self._file.close()
        except OSError as err:
            self._write_failed(err)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *_: object) -> None:
        if exc_type is None:
            status = "complete"
        elif issubclass(exc_type, KeyboardInterrupt):
            status = "interrupted"
        else:
            status = f"error: {exc_type.__name__}"
        self.close(status)


class _RecorderLogHandler(logging.Handler):
    """Copies log records of the project's loggers into ``/log`` at the recorder's time."""

    _LEVELS = ((logging.CRITICAL, 5), (logging.ERROR, 4), (logging.WARNING, 3), (logging.INFO, 2))

    def __init__(self, recorder: Recorder) -> None:
        super().__init__(logging.DEBUG)
        self.recorder = recorder

    def emit(self, record: logging.LogRecord) -> None:
        level = next((fox for py, fox in self._LEVELS if record.levelno >= py), 1)
        message = foxglove.log(
            self.recorder.last_time,
            level,
            record.getMessage(),
            record.name,
            record.pathname,
            record.lineno or 0,
        )
        self.recorder.write("/log", message, self.recorder.last_time)


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def _metric(value: Any) -> Any:
    if value is None or isinstance(value, bool | int | float | str):
        return value
    try:
        return float(value)  # numpy scalars
    except (TypeError, ValueError):
        return str(value)


class _SignalGate:
    """Defers Ctrl-C/SIGTERM raised by :func:`interrupt_on_sigterm`'s handler while the
    main thread is inside an MCAP write, so an interrupt never leaves half a record."""

    def __init__(self) -> None:
        self.depth = 0
        self.pending: int | None = None

    @contextlib.contextmanager
    def closed(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        self.depth += 1
        try:
            yield
        finally:
            self.leave()

    def leave(self) -> None:
        self.depth -= 1
        if self.depth == 0 and self.pending is not None:
            signum, self.pending = self.pending, None
            raise KeyboardInterrupt(f"signal {signum}")

    def handler(self, signum: int, _frame: object) -> None:
        if self.depth:
            self.pending = signum
            return
        raise KeyboardInterrupt(f"signal {signum}")


_GATE = _SignalGate()


@contextlib.contextmanager
def interrupt_on_sigterm() -> Iterator[None]:
    """Within the block, Ctrl-C, SIGTERM and SIGHUP raise ``KeyboardInterrupt`` — but never
    in the middle of a recorder's write (it is raised when the write is done) — so
    ``with Recorder(...)`` blocks finalise intact files. Main thread only; restores the
    previous handlers on exit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        previous[sig] = signal.signal(sig, _GATE.handler)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
