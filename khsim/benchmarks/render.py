"""``khsim bench render``: the 2D renderer, video encoding and recording, with baselines.

Cases:

* ``render-<W>x<H>-<n>robots``: frames per second of the 2D top-down renderer (trails
  of 300 samples, IR rays, goals); ``ratio`` against the baseline ``blit-<W>x<H>`` (only
  copying the precomputed background, the floor of any per-frame work).
* ``render-encode-1920x1080-6robots-<preset>``: render + H.264 encode (yuv420p) fps for
  x264 presets; ``ratio`` against render alone. The target is >= 60 fps with ``veryfast``
  (the default) or, on slow or busy machines, ``superfast``/``ultrafast``.
* ``record-overhead``: extra CPU time of the simulation step with a recorder attached
  (default rates), as % of the plain step time; min of interleaved repeats. Target <= 10 %.
* ``mcap-bytes-per-robot-second``: file size / (robots x simulated seconds).

With ``--json`` each case is one line ``{"case", "value", "unit", ...}``.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from khsim.render.frame import FrameBuilder
from khsim.render.topdown import TopDownRenderer
from khsim.scenario import Scenario

HELP = "2D render fps, render+encode fps, recording overhead and MCAP size, with baselines"
SIZES = ((1280, 720), (1920, 1080))
PRESETS = ("ultrafast", "superfast", "veryfast")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=120, help="frames per render case")
    parser.add_argument(
        "--sim-seconds", type=float, default=10.0, help="simulated s per overhead run"
    )
    parser.add_argument("--repeats", type=int, default=5, help="interleaved repeats (min is kept)")


class Report:
    def __init__(self, as_json: bool) -> None:
        self.as_json = as_json

    def row(self, case: str, value: float, unit: str, **extra: float | str) -> None:
        if self.as_json:
            print(
                json.dumps({"case": case, "value": round(value, 3), "unit": unit, **extra}),
                flush=True,
            )
            return
        more = "  ".join(
            f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in extra.items()
        )
        print(f"{case:44s} {value:10.2f} {unit:8s} {more}", flush=True)


def _scenario(n: int) -> Scenario:
    """A table sized for ``n`` robots (no obstacles needed to measure drawing)."""
    from khsim.clutter import random_clutter

    return random_clutter(8 if n <= 10 else 20, n, seed=1)


def _frames(scenario: Scenario, count: int) -> list:
    """``count`` frames of a seeded random walk with growing trails and random IR."""
    rng = np.random.default_rng(0)
    n = len(scenario.robots)
    b = FrameBuilder(scenario)
    pose = np.array([r.start for r in scenario.robots], dtype=float)
    pose[:, 2] = np.radians(pose[:, 2])
    frames = []
    ids = list(range(n))
    for k in range(300 + count):
        pose[:, 2] += rng.normal(0, 0.1, n)
        pose[:, 0] = np.clip(pose[:, 0] + 4 * np.cos(pose[:, 2]), 40, scenario.width - 40)
        pose[:, 1] = np.clip(pose[:, 1] + 4 * np.sin(pose[:, 2]), 40, scenario.height - 40)
        t = k * 0.02
        b.apply(
            "/robots/poses",
            {
                "robots": ids,
                "x_mm": pose[:, 0].tolist(),
                "y_mm": pose[:, 1].tolist(),
                "heading_rad": pose[:, 2].tolist(),
            },
            t,
        )
        b.apply(
            "/robots/proximity",
            {"robots": ids, "values": rng.integers(0, 1024, (n, 8)).tolist()},
            t,
        )
        if k >= 300:
            frames.append(b.frame())
    return frames


def _fps(fn, frames: list) -> float:
    fn(frames[0])  # warm up
    t0 = time.perf_counter()
    for f in frames:
        fn(f)
    return len(frames) / (time.perf_counter() - t0)


def bench_render(report: Report, count: int) -> None:
    for n in (6, 100):
        scenario = _scenario(n)
        frames = _frames(scenario, count)
        for w, h in SIZES:
            r = TopDownRenderer(scenario, w, h)
            if n == 6:
                blit = _fps(lambda _f, r=r: np.copyto(r._canvas, r.background), frames)
                report.row(f"blit-{w}x{h}", blit, "fps")
                base = blit
            fps = _fps(r.render, frames)
            report.row(
                f"render-{w}x{h}-{n}robots", fps, "fps", ratio=fps / base if n == 6 else fps / blit
            )


def bench_encode(report: Report, count: int) -> None:
    from khsim.video import VideoWriter

    scenario = _scenario(6)
    frames = _frames(scenario, count)
    r = TopDownRenderer(scenario, 1920, 1080)
    render_only = _fps(r.render, frames)
    with tempfile.TemporaryDirectory() as tmp:
        for preset in PRESETS:
            path = Path(tmp) / f"{preset}.mp4"
            with VideoWriter(path, 1920, 1080, 30, preset=preset) as vw:
                fps = _fps(lambda f, vw=vw: vw.write(r.render(f)), frames)
            size = os.path.getsize(path)
            report.row(
                f"render-encode-1920x1080-6robots-{preset}",
                fps,
                "fps",
                ratio=fps / render_only,
                kbytes_per_frame=size / 1024 / (len(frames) + 1),
            )


def _run(scenario: Scenario, seconds: float, path: Path | None) -> float:
    from khsim.recording import Recorder, SimProbe
    from khsim.simulation import Simulation
    from khsim.wander import Wanderer

    with Simulation(scenario, seed=1) as sim:
        sim.add_tick_callback(Wanderer(sim))
        sim.step(0.1)
        rec = Recorder(path, scenario, seed=1) if path else None
        if rec:
            SimProbe(sim, [rec.write]).attach()
        t0 = time.process_time()  # CPU time: less sensitive to other processes than wall time
        sim.step(seconds)
        dt = time.process_time() - t0
        if rec:
            rec.close()
    return dt


def bench_recording(report: Report, seconds: float, repeats: int) -> None:
    from khsim.scenario import load_scenario

    scenario = load_scenario("paper-table1")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        base, rec = [], []
        for _ in range(repeats):
            base.append(_run(scenario, seconds, None))
            rec.append(_run(scenario, seconds, path))
        b, r = min(base), min(rec)
        ticks = round(seconds / 0.01)
        report.row("sim-step-baseline-6robots", b / ticks * 1e6, "us/step")
        report.row("record-overhead", (r - b) / b * 100.0, "%", ratio=r / b, target="<= 10")
        report.row("mcap-bytes-per-robot-second", os.path.getsize(path) / (6 * seconds), "B")


def main(args: argparse.Namespace) -> int:
    report = Report(args.json)
    bench_render(report, args.frames)
    bench_encode(report, args.frames)
    bench_recording(report, args.sim_seconds, args.repeats)
    return 0
