"""``khsim bench live``: what ``--live`` costs a run, what a viewer receives, and the SDK's
MCAP writer against khsim's own.

Cases (CPU time of this process, the SDK's sending threads included; the viewer is a
separate process, as Foxglove is):

* ``sim-step-baseline-6robots``: the plain simulation step of paper-table1 (6 robots,
  wandering), no ``--live``.
* ``live-no-viewer``: extra CPU of the step with ``--live`` and nobody connected (the
  probe sampling the world, the publisher, the live sink), as % of the plain step:
  median over pairs of 1 s blocks of one simulation, live off / on in random order (robust
  to other load). Target <= 5 %.
* ``live-one-viewer``: the same with one viewer subscribed to every topic. Target
  <= 15 %.
* ``viewer-100robots``: a 100-robot run flat out with one viewer subscribed to every
  topic: messages (and MB) the viewer receives per simulated second and per wall second,
  and the share of what was sent that it received (a slow viewer may drop; the run never
  waits for it).
* ``mcap-writer-own`` / ``mcap-writer-sdk``: CPU per message of khsim's
  ``ChunkedWriter`` and of ``foxglove-sdk``'s MCAP writer (zstd, 512 KiB chunks, one
  compression thread, into a Python file object as the recorder uses), for the messages of
  a 6-robot run (``/tf``, the sensor topics, the IR rays); ``ratio``: SDK / own.

With ``--json`` each case is one line ``{"case", "value", "unit", ...}``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from khsim import argtypes
from khsim.benchmarks.render import Report

HELP = "cost of --live (no viewer, one viewer), what a viewer receives, SDK vs own MCAP writer"
VIEWER = """
import json, sys
from khsim.live.client import FoxgloveClient
with FoxgloveClient(sys.argv[1], keep=False) as viewer:
    viewer.subscribe()
    print("subscribed", flush=True)
    sys.stdin.read()
    print(json.dumps({"messages": sum(viewer.counts.values()), "bytes": viewer.bytes}))
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--pairs",
        type=argtypes.positive_int,
        default=20,
        help="overhead cases: pairs of 1 s blocks (off/on) (default 20)",
    )
    parser.add_argument(
        "--seconds-100",
        type=argtypes.positive_float,
        default=3.0,
        help="simulated seconds of the 100-robot case (default 3)",
    )


class Viewer:
    """A viewer process subscribed to every topic (the ``websockets`` package needed)."""

    def __init__(self, url: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", VIEWER, url],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        line = self.proc.stdout.readline()
        if line.strip() != "subscribed":
            self.proc.kill()
            raise RuntimeError("the viewer process did not start (is websockets installed?)")

    def finish(self) -> dict[str, int]:
        out, _ = self.proc.communicate("", timeout=60)
        return json.loads(out.strip().splitlines()[-1])


def _block(sim: Any, ticks: int) -> float:
    t0 = time.process_time()
    sim.step(ticks * 0.01)
    return time.process_time() - t0


def _overhead(sim: Any, probe: Any, pairs: int, rng: np.random.Generator) -> tuple[float, Any]:
    base, on = [], []
    for _ in range(pairs):
        for active in rng.permutation([False, True]):
            probe.active = bool(active)
            (on if active else base).append(_block(sim, 100))
    b, r = np.array(base), np.array(on)
    return float(np.median((r - b) / b)) * 100.0, b


def _wait(done: Any, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            raise RuntimeError("timed out waiting for the viewer")
        time.sleep(0.02)


def bench_overhead(report: Report, pairs: int) -> None:
    from khsim.live.server import FoxgloveSink, LiveServer
    from khsim.recording.probe import SimProbe
    from khsim.recording.publisher import Publisher
    from khsim.recording.schemas import TOPICS
    from khsim.scenario import load_scenario
    from khsim.simulation import Simulation
    from khsim.wander import Wanderer

    scenario = load_scenario("paper-table1")
    rng = np.random.default_rng(0)
    with Simulation(scenario, seed=1) as sim, LiveServer("127.0.0.1", 0) as live:
        sim.add_tick_callback(Wanderer(sim))
        sim.step(0.1)
        publisher = Publisher(scenario, sinks=[FoxgloveSink(live)], capture_logs=False)
        probe = SimProbe(sim, [publisher.write], wants=publisher.wants).attach()
        alone, base = _overhead(sim, probe, pairs, rng)
        report.row("sim-step-baseline-6robots", float(np.median(base)) / 100 * 1e6, "us/step")
        report.row("live-no-viewer", alone, "%", ratio=1 + alone / 100, target="<= 5")
        viewer = Viewer(live.url)
        _wait(lambda: live.subscriptions >= len(TOPICS))
        watched, _ = _overhead(sim, probe, pairs, rng)
        probe.active = False
        got = viewer.finish()
        report.row(
            "live-one-viewer",
            watched,
            "%",
            ratio=1 + watched / 100,
            target="<= 15",
            viewer_messages=float(got["messages"]),
        )
        probe.detach()
        publisher.close()


def bench_viewer_100(report: Report, seconds: float) -> None:
    from khsim.clutter import random_clutter
    from khsim.live.server import FoxgloveSink, LiveServer
    from khsim.recording.probe import SimProbe
    from khsim.recording.publisher import Publisher
    from khsim.recording.schemas import TOPICS
    from khsim.simulation import Simulation
    from khsim.wander import Wanderer

    scenario = random_clutter(20, 100, seed=1)
    with Simulation(scenario, seed=1) as sim, LiveServer("127.0.0.1", 0) as live:
        sim.add_tick_callback(Wanderer(sim))
        sink = FoxgloveSink(live)
        publisher = Publisher(scenario, sinks=[sink], capture_logs=False)
        probe = SimProbe(sim, [publisher.write], wants=publisher.wants).attach()
        viewer = Viewer(live.url)
        _wait(lambda: live.subscriptions >= len(TOPICS))
        sent0 = sink.messages
        wall0 = time.perf_counter()
        sim.step(seconds)
        wall = time.perf_counter() - wall0
        sent = sink.messages - sent0
        time.sleep(1.0)  # let the last messages reach the viewer
        got = viewer.finish()
        probe.detach()
        publisher.close()
    report.row(
        "viewer-100robots",
        got["messages"] / seconds,
        "msg/sim-s",
        msg_per_wall_s=got["messages"] / wall,
        mbytes_per_sim_s=got["bytes"] / seconds / 1e6,
        received_share=got["messages"] / max(sent, 1),
        realtime_factor=seconds / wall,
    )


def _messages() -> list[tuple[str, bytes, float]]:
    """The messages of 2 s of a 6-robot run, as the recorder encodes them."""
    from khsim.recording.probe import SimProbe
    from khsim.recording.publisher import Publisher, Sink
    from khsim.scenario import load_scenario
    from khsim.simulation import Simulation
    from khsim.wander import Wanderer

    out: list[tuple[str, bytes, float]] = []

    class Keep(Sink):
        def write(self, topic: str, payload: bytes, t: float) -> None:
            out.append((topic, bytes(payload), t))

    scenario = load_scenario("paper-table1")
    with Simulation(scenario, seed=1) as sim:
        sim.add_tick_callback(Wanderer(sim))
        publisher = Publisher(scenario, sinks=[Keep()], capture_logs=False)
        probe = SimProbe(sim, [publisher.write], wants=publisher.wants).attach()
        sim.step(2.0)
        probe.detach()
        publisher.close()
    return out


def _own_writer(path: Path, messages: list, repeats: int) -> float:
    from khsim.recording.mcap_sink import McapSink
    from khsim.recording.publisher import RunInfo

    sink = McapSink(path)
    sink.start(RunInfo())
    t0 = time.process_time()
    for r in range(repeats):
        for topic, payload, t in messages:
            sink.write(topic, payload, t + 2.0 * r)
    sink.close("complete", 0.0, 0)
    return (time.process_time() - t0) / (repeats * len(messages)) * 1e6


def _sdk_writer(path: Path, messages: list, repeats: int) -> float:
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    from khsim.recording.schemas import TOPICS

    context = foxglove.Context()
    options = MCAPWriteOptions(
        compression=MCAPCompression.Zstd,
        profile="khsim",
        chunk_size=512 * 1024,
        compression_threads=0,
        compression_level=3,
    )
    with open(path, "wb") as f:
        writer = foxglove.open_mcap(f, context=context, writer_options=options)
        logs = {}
        for name, spec in TOPICS.items():
            schema = foxglove.Schema(
                name=spec.schema_name, encoding="jsonschema", data=spec.schema_bytes()
            )
            channel = foxglove.Channel(
                name, schema=schema, message_encoding="json", context=context
            )
            logs[name] = channel.base.log
        t0 = time.process_time()
        for r in range(repeats):
            for topic, payload, t in messages:
                logs[topic](payload, max(0, round((t + 2.0 * r) * 1e9)))
        writer.close()
        return (time.process_time() - t0) / (repeats * len(messages)) * 1e6


def bench_writers(report: Report, repeats: int = 20) -> None:
    from khsim.recording.reader import read_messages

    messages = _messages()
    with tempfile.TemporaryDirectory() as tmp:
        own, sdk = [], []
        for _ in range(3):  # interleaved, best of 3 each
            own.append(_own_writer(Path(tmp) / "own.mcap", messages, repeats))
            sdk.append(_sdk_writer(Path(tmp) / "sdk.mcap", messages, repeats))
        readable = sum(1 for _ in read_messages(Path(tmp) / "sdk.mcap"))
        sizes = {k: (Path(tmp) / f"{k}.mcap").stat().st_size for k in ("own", "sdk")}
    n = repeats * len(messages)
    report.row("mcap-writer-own", min(own), "us/msg", bytes_per_msg=sizes["own"] / n)
    report.row(
        "mcap-writer-sdk",
        min(sdk),
        "us/msg",
        ratio=min(sdk) / min(own),
        bytes_per_msg=sizes["sdk"] / n,
        khsim_reader_reads=float(readable == n),
    )


def main(args: argparse.Namespace) -> int:
    report = Report(args.json)
    bench_overhead(report, args.pairs)
    bench_viewer_100(report, args.seconds_100)
    bench_writers(report)
    return 0
