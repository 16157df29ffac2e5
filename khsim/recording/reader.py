"""Reading khsim recordings back: messages, metadata, the scenario, frames.

Finalised files are read through the MCAP summary (indexed, seeking). A file whose
writer was killed has no summary or footer; it is read front to back with the ``mcap``
package's :class:`~mcap.stream_reader.StreamReader`, and reading stops cleanly at the
first incomplete record, so every chunk that reached the disk reads back
(``Recording.complete`` is then ``False``).
"""

from __future__ import annotations

import dataclasses
import json
import stat
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from khsim.body import CONTROL_DT
from khsim.errors import KhsimError
from khsim.files import NotRegularFile, check_regular
from khsim.recording.writer import FINAL_METADATA, RUN_METADATA, SCENARIO_JSON, SCENARIO_TOML
from khsim.scenario import Light, Obstacle, RobotSpec, Scenario, TableObject

JSON = dict[str, Any]
MAGIC = b"\x89MCAP0\r\n"


class RecordingReadError(KhsimError):
    """The file is missing or is not an MCAP recording."""


@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    t: float  # seconds (log time)
    data: JSON
    schema_name: str
    schema: bytes  # the schema record's data as stored in the file
    raw: bytes = field(repr=False, default=b"")


def is_finalised(path: str | Path) -> bool:
    """True when the file ends with the MCAP magic (footer written)."""
    with open(path, "rb") as f:
        f.seek(0, 2)
        if f.tell() < 2 * len(MAGIC):
            return False
        f.seek(-len(MAGIC), 2)
        return f.read() == MAGIC


def _check(path: Path) -> None:
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise RecordingReadError(f"{path}: no such recording") from None
    except OSError as err:
        raise RecordingReadError(f"{path}: cannot read it: {err.strerror or err}") from None
    if stat.S_ISDIR(mode):
        raise RecordingReadError(f"{path}: is a directory, not a recording")
    try:
        check_regular(mode)  # a device reads forever, a FIFO waits for a writer
    except NotRegularFile as err:
        raise RecordingReadError(f"{path}: {err}, not a recording") from None
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise RecordingReadError(f"{path}: not an MCAP file (bad magic)")


def iter_records_tolerant(path: str | Path) -> Iterator[Any]:
    """Every complete record of a possibly truncated MCAP file, in file order; stops at
    the first record cut short (or corrupted) instead of raising."""
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except Exception:  # truncated tail: EOF inside a record, bad chunk
                return
            yield record


def read_messages(
    path: str | Path, topics: Iterable[str] | None = None
) -> Iterator[RecordedMessage]:
    """Decoded messages of a recording (finalised or not), in log-time order when the
    file is indexed, else in file order."""
    path = Path(path)
    _check(path)
    for schema, channel, message in iter_raw_messages(path, topics):
        yield _decode(schema, channel, message)


def iter_raw_messages(
    path: str | Path,
    topics: Iterable[str] | None = None,
    *,
    start_ns: int = 0,
    log_time_order: bool = True,
    skip_unknown_channels: bool = False,
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """``(schema, channel, message)`` records from ``start_ns`` on: through the index of a
    finalised file (in log-time order unless told not to), in file order for a file cut short (up to
    its last whole record). A message on a channel never declared is damage (an error),
    or skipped with ``skip_unknown_channels``."""
    path = Path(path)
    wanted = set(topics) if topics is not None else None
    if is_finalised(path):
        with open(path, "rb") as f:
            reader = make_reader(f)
            try:
                yield from reader.iter_messages(
                    topics=wanted, start_time=start_ns or None, log_time_order=log_time_order
                )
            except RecordingReadError:
                raise
            except Exception as err:  # a damaged chunk, index or message in a footed file
                raise _corrupt(path, err) from err
        return
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for record in iter_records_tolerant(path):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message) and record.log_time >= start_ns:
            channel = channels.get(record.channel_id)
            if channel is None:
                if skip_unknown_channels:
                    continue
                raise _corrupt(path, f"message on unknown channel {record.channel_id}")
            if wanted is None or channel.topic in wanted:
                yield schemas.get(channel.schema_id), channel, record


def _corrupt(path: Path, err: object) -> RecordingReadError:
    reason = str(err) or _SILENT_ERRORS.get(type(err), type(err).__name__)
    return RecordingReadError(f"{path}: damaged MCAP data ({reason}); `mcap recover` may help")


# Exceptions the mcap package raises without a message, and what they mean there.
_SILENT_ERRORS = {
    MemoryError: "a record claims more bytes than the file holds",
    EOFError: "the file ends inside a record",
}


def _decode(schema: Schema | None, channel: Channel, message: Message) -> RecordedMessage:
    if channel.message_encoding != "json":
        raise RecordingReadError(
            f"{channel.topic}: unsupported encoding {channel.message_encoding}"
        )
    try:
        data = json.loads(message.data)
    except ValueError as err:
        raise RecordingReadError(f"{channel.topic}: damaged message: {err}") from None
    return RecordedMessage(
        topic=channel.topic,
        t=message.log_time / 1e9,
        data=data,
        schema_name=schema.name if schema else "",
        schema=schema.data if schema else b"",
        raw=bytes(message.data),
    )


def scenario_from_json(text: str, toml_text: str | None = None) -> Scenario:
    """Rebuild a :class:`Scenario` from the ``scenario.json`` attachment."""
    d = json.loads(text)
    known = {f.name for f in dataclasses.fields(Scenario)}
    kwargs = {k: v for k, v in d.items() if k in known and k != "text"}
    kwargs["obstacles"] = tuple(
        Obstacle(tuple(tuple(p) for p in o["polygon"]), float(o["height"]))
        for o in d.get("obstacles", [])
    )
    kwargs["robots"] = tuple(
        RobotSpec(
            tuple(r["start"]),
            tuple(r["goal"]) if r.get("goal") is not None else None,
            r.get("profile"),
            tuple(r.get("turrets", ())),
        )
        for r in d.get("robots", [])
    )
    kwargs["objects"] = tuple(
        TableObject(
            str(o["shape"]),
            tuple(map(float, o["size"])),
            tuple(map(float, o["start"])),
            float(o["height"]),
            float(o["mass"]),
            int(o["grey"]),
            int(o["resistivity"]),
        )
        for o in d.get("objects", [])
    )
    kwargs["profiles"] = tuple((str(n), str(t)) for n, t in d.get("profiles", []))
    kwargs["lights"] = tuple(
        Light(tuple(x["position"]), float(x["height"])) for x in d.get("lights", [])
    )
    return Scenario(**kwargs, text=toml_text)


class Recording:
    """A recording on disk: metadata, attachments, the scenario and its messages."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        _check(self.path)
        self.complete = is_finalised(self.path)
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self._read_side_records()

    def _read_side_records(self) -> None:
        if self.complete:
            try:
                with open(self.path, "rb") as f:
                    reader = make_reader(f)
                    for m in reader.iter_metadata():
                        self.metadata[m.name] = dict(m.metadata)
                    for a in reader.iter_attachments():
                        self.attachments[a.name] = bytes(a.data)
            except Exception as err:  # a damaged summary or record in a footed file
                raise _corrupt(self.path, err) from err
            return
        for record in iter_records_tolerant(self.path):
            if isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Attachment):
                self.attachments[record.name] = bytes(record.data)

    @property
    def run_info(self) -> dict[str, str]:
        return self.metadata.get(RUN_METADATA, {})

    @property
    def seed(self) -> int | None:
        seed = self.run_info.get("seed", "")
        return int(seed) if seed else None

    @property
    def scenario(self) -> Scenario | None:
        if SCENARIO_JSON not in self.attachments:
            return None
        toml_text = self.attachments.get(SCENARIO_TOML)
        return scenario_from_json(
            self.attachments[SCENARIO_JSON].decode(), toml_text.decode() if toml_text else None
        )

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start: float | None = None,
        end: float | None = None,
    ) -> Iterator[RecordedMessage]:
        """Decoded messages with ``start <= t <= end`` (either bound optional)."""
        for m in read_messages(self.path, topics):
            if (start is None or m.t >= start) and (end is None or m.t <= end):
                yield m

    def summary(self) -> JSON:
        """Scenario, robots, duration, steps, message counts and final metrics."""
        counts: dict[str, int] = {}
        t_end = 0.0
        planner_steps = 0
        metrics: JSON | None = None
        robots_seen: set[int] = set()
        for m in self.messages():
            counts[m.topic] = counts.get(m.topic, 0) + 1
            t_end = max(t_end, m.t)
            if m.topic == "/planner/steps":
                planner_steps = max(planner_steps, int(m.data["step"]) + 1)
            elif m.topic == "/metrics":
                metrics = {"summary": m.data["summary"], "per_robot": m.data["per_robot"]}
            elif m.topic == "/serial":
                robots_seen.add(int(m.data["robot"]))
        scenario = self.scenario
        info = self.run_info
        n_robots = len(scenario.robots) if scenario else len(robots_seen)
        return {
            "path": str(self.path),
            "complete": self.complete,
            "status": self.metadata.get(FINAL_METADATA, {}).get("status", "truncated"),
            "scenario": info.get("scenario") or (scenario.name if scenario else ""),
            "robots": n_robots,
            "seed": self.seed,
            "clock_mode": info.get("clock_mode", ""),
            "baud": int(info["baud"]) if info.get("baud") else None,
            "duration_s": round(t_end, 6),
            "sim_steps": int(round(t_end / CONTROL_DT)),
            "planner_steps": planner_steps,
            "messages": dict(sorted(counts.items())),
            "metrics": metrics,
        }


def open_recording(path: str | Path) -> Recording:
    """Open a recording (finalised or truncated); raises :class:`RecordingReadError`."""
    return Recording(path)
