"""``khsim bench render``: the 2D renderer, video encoding and recording, with baselines.

Cases:

* ``render-<W>x<H>-<n>robots``: frames per second of the 2D top-down renderer (trails
  of 300 samples, IR rays, goals); ``ratio`` against the baseline ``blit-<W>x<H>`` (only
  copying the precomputed background, the floor of any per-frame work).
* ``render-encode-1920x1080-6robots-<preset>``: render + H.264 encode (yuv420p) fps for
  x264 presets, encoding on the writer's thread; ``-no-overlap``: ``ultrafast`` rendering
  and encoding in turn; ``ratio`` against render alone, ``cpu_ms_per_frame`` the process
  CPU per frame (what the frame costs whatever the load). Target >= 60 fps (ultrafast,
  the default).
* ``render-encode-3840x2160-6robots-ultrafast``: the same for the 2D view at 4K. Target
  >= 30 fps.
* ``render-encode-3d-1920x1080-6robots``: the 3D view (OpenGL through EGL, the fixed
  camera) rendered and encoded (``ultrafast``) at 1080p; ``ratio`` against
  ``render-encode-3d-tiny-1920x1080-6robots``, PyBullet's TinyRenderer (the old 3D view)
  doing the same in the same run (on fewer frames: it is slow). Target >= 30 fps. Skipped,
  with a line saying why, where no EGL driver starts.
* ``record-overhead``: extra CPU time of the simulation step with a recorder attached
  (default rates), as % of the plain step time: median over pairs of 1 s blocks of one
  simulation, recorder off / on in random order (robust to other load). Target <= 10 %.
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
from typing import TYPE_CHECKING

import numpy as np

from khsim.base import argtypes
from khsim.sinks.render.frame import FrameBuilder

if TYPE_CHECKING:
    from khsim.sim.scenario import Scenario
    from khsim.sinks.render.topdown import TopDownRenderer

HELP = "2D and 3D render fps, render+encode fps, recording overhead and MCAP size, with baselines"
TINY_FRAMES = 20  # TinyRenderer at 1080p: a few frames per second
SIZES = ((1280, 720), (1920, 1080))
PRESETS = ("ultrafast", "superfast", "veryfast")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--frames",
        type=argtypes.int_in(1, 100_000),
        default=120,
        help="frames per render case, %(type)s",
    )
    parser.add_argument(
        "--encode-repeats",
        type=argtypes.repeats,
        default=3,
        help="render+encode: best of, %(type)s",
    )
    parser.add_argument(
        "--pairs",
        type=argtypes.int_in(1, 10_000),
        default=30,
        help="recording overhead: pairs of 1 s blocks (off/on), %(type)s",
    )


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


def _renderer(scenario: Scenario, width: int, height: int) -> TopDownRenderer:
    from khsim.sinks.render.topdown import TopDownRenderer  # OpenCV: only when measuring

    return TopDownRenderer(scenario, width, height)


def _scenario(n: int) -> Scenario:
    """A table sized for ``n`` robots (no obstacles needed to measure drawing)."""
    from khsim.sim.clutter import random_clutter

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
            r = _renderer(scenario, w, h)
            if n == 6:
                out = np.empty_like(r.background)
                blit = _fps(lambda _f, r=r, out=out: np.copyto(out, r.background), frames)
                report.row(f"blit-{w}x{h}", blit, "fps")
                base = blit
            fps = _fps(r.render, frames)
            report.row(
                f"render-{w}x{h}-{n}robots", fps, "fps", ratio=fps / base if n == 6 else fps / blit
            )


def bench_encode(report: Report, count: int, repeats: int = 3) -> None:
    """Render + encode at 1080p: x264 presets with the encoder thread (the default), and
    ``ultrafast`` without it (render and encode in turn) as the baseline of the overlap;
    best of ``repeats`` round-robin runs. ``cpu_ms_per_frame`` (the least seen) is process
    CPU time per frame: what a frame costs whatever the load."""
    from khsim.sinks.video import VideoWriter

    scenario = _scenario(6)
    frames = _frames(scenario, count)
    r = _renderer(scenario, 1920, 1080)
    render_only = _fps(r.render, frames)
    cases = [(p, True) for p in PRESETS] + [("ultrafast", False)]
    best: dict[tuple[str, bool], tuple[float, float, int]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):  # round robin, best of: the load of other processes drifts
            for preset, background in cases:
                path = Path(tmp) / f"{preset}-{background}.mp4"
                t0, c0 = time.perf_counter(), time.process_time()
                with VideoWriter(path, 1920, 1080, 30, preset=preset, background=background) as vw:
                    for f in frames:
                        vw.write(r.render(f))
                fps = len(frames) / (time.perf_counter() - t0)
                cpu = (time.process_time() - c0) / len(frames) * 1e3
                old = best.get((preset, background), (0.0, float("inf"), 0))
                best[preset, background] = (max(fps, old[0]), min(cpu, old[1]), path.stat().st_size)
    for (preset, background), (fps, cpu, size) in best.items():
        name = f"render-encode-1920x1080-6robots-{preset}" + ("" if background else "-no-overlap")
        report.row(
            name,
            fps,
            "fps",
            ratio=fps / render_only,
            cpu_ms_per_frame=cpu,
            kbytes_per_frame=size / 1024 / len(frames),
        )


def _encode_fps(renderer, frames: list, w: int, h: int, repeats: int) -> tuple[float, float]:
    """Best of ``repeats``: render + encode (``ultrafast``, encoder thread) frames per
    second, and the least process CPU time per frame (ms)."""
    from khsim.sinks.video import VideoWriter

    renderer.render(frames[0])  # warm up (the 3D view draws its static scene once)
    best_fps, best_cpu = 0.0, float("inf")
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            with VideoWriter(Path(tmp) / "bench.mp4", w, h, 30, preset="ultrafast") as vw:
                for f in frames:
                    vw.write(renderer.render(f))
            best_fps = max(best_fps, len(frames) / (time.perf_counter() - t0))
            best_cpu = min(best_cpu, (time.process_time() - c0) / len(frames) * 1e3)
    return best_fps, best_cpu


def bench_encode_4k(report: Report, count: int, repeats: int = 3) -> None:
    scenario = _scenario(6)
    frames = _frames(scenario, count)
    fps, cpu = _encode_fps(_renderer(scenario, 3840, 2160), frames, 3840, 2160, repeats)
    report.row(
        "render-encode-3840x2160-6robots-ultrafast",
        fps,
        "fps",
        cpu_ms_per_frame=cpu,
        target=">= 30",
    )


def bench_3d(report: Report, count: int, repeats: int = 3) -> None:
    """The 3D view against TinyRenderer, render + encode at 1080p, in the same run."""
    from khsim.sinks.render.gl3d import GL3DRenderer, RenderError
    from khsim.sinks.render.view3d import View3DRenderer

    scenario = _scenario(6)
    frames = _frames(scenario, count)
    try:
        gl = GL3DRenderer(scenario, 1920, 1080)
    except RenderError as err:
        print(f"render-encode-3d-1920x1080-6robots: skipped: {err}", flush=True)
        return
    fps, cpu = _encode_fps(gl, frames, 1920, 1080, repeats)
    gl.close()
    tiny = View3DRenderer(scenario, 1920, 1080)
    tiny_fps, tiny_cpu = _encode_fps(tiny, frames[: min(TINY_FRAMES, count)], 1920, 1080, 1)
    tiny.close()
    report.row(
        "render-encode-3d-1920x1080-6robots",
        fps,
        "fps",
        ratio=fps / tiny_fps,
        cpu_ms_per_frame=cpu,
        target=">= 30",
    )
    report.row(
        "render-encode-3d-tiny-1920x1080-6robots", tiny_fps, "fps", cpu_ms_per_frame=tiny_cpu
    )


def _block(sim, ticks: int) -> float:
    """CPU seconds of ``ticks`` control ticks."""
    t0 = time.process_time()  # CPU time: less sensitive to other processes than wall time
    sim.step(ticks * 0.01)
    return time.process_time() - t0


def bench_recording(report: Report, pairs: int = 30) -> None:
    """Recording overhead by paired blocks of one simulation: each pair runs 1 s of
    simulated time with the probe and recorder off and 1 s with them on (in a seeded
    random order), so the two sides see the same load; median of the per-pair ratios."""
    from khsim.sim.scenario import load_scenario
    from khsim.sim.simulation import Simulation
    from khsim.sim.wander import Wanderer
    from khsim.sinks.recording import Recorder, SimProbe

    scenario = load_scenario("paper-table1")
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp, Simulation(scenario, seed=1) as sim:
        path = Path(tmp) / "bench.mcap"
        sim.add_tick_callback(Wanderer(sim))
        sim.step(0.1)
        rec = Recorder(path, scenario, seed=1)
        probe = SimProbe(sim, [rec.write]).attach()
        base, on = [], []
        recorded_s = 0.0
        for _ in range(pairs):
            for active in rng.permutation([False, True]):
                probe.active = bool(active)
                dt = _block(sim, 100)  # 1 s: every stream's sampling pattern repeats
                (on if active else base).append(dt)
                recorded_s += 1.0 if active else 0.0
        probe.detach()
        rec.close()
        size = os.path.getsize(path)
    b, r = np.array(base), np.array(on)
    overhead = float(np.median((r - b) / b)) * 100.0
    report.row("sim-step-baseline-6robots", float(np.median(b)) / 100 * 1e6, "us/step")
    report.row(
        "record-overhead",
        overhead,
        "%",
        ratio=float(np.median(r / b)),
        pairs=float(pairs),
        target="<= 10",
    )
    report.row("mcap-bytes-per-robot-second", size / (6 * recorded_s), "B")


def main(args: argparse.Namespace) -> int:
    report = Report(args.json)
    bench_render(report, args.frames)
    bench_encode(report, args.frames, args.encode_repeats)
    bench_encode_4k(report, args.frames, args.encode_repeats)
    bench_3d(report, args.frames, args.encode_repeats)
    bench_recording(report, args.pairs)
    return 0
