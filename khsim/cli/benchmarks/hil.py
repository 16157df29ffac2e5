"""``khsim bench hil``: virtual-clock hardware-in-the-loop runs against their own compute.

Cases (the demo's run: paper-table1, 6 robots, 9600 baud, virtual clock, IPSO-IGSA
geodesic with the rules, seed 1):

* ``inproc``: ``khsim run --planner --fast``: world + emulators + executive in one
  process, in-process links;
* ``pty``: the same over real ptys;
* ``serve-threads``: ``khsim serve --clock virtual`` in a subprocess, one client thread
  per robot in this process (the project's pyserial driver, ``planner.hil.Khepera``), each
  looping ``D`` / ``N`` / ``H`` (a wander);
* ``serve-processes``: the same clients, one process per robot.

``--independent both`` gives each serve case twice, without and with
``--independent-clients`` (replies that must end next sent early; the same timeline).

For each: ``wall_s`` (the run, process start-up and imports excluded), ``realtime_factor``
(simulated / wall seconds), ``compute_s`` (the same run's work done alone: a fresh world
with one firmware per robot stepped through the same ticks, fed the same serial commands
at the same ticks, no I/O and no threads; plus the planner's own time, measured around
its calls in the run) and ``ratio`` = wall / compute.

The planned cases' commands and their ticks come from one more run of the same seed with
an observer on the server (the timed runs have none; the runs must agree, or the benchmark
fails). With ``--repeat N`` they are timed N times, each followed by its world alone; the
fastest of each counts (the least disturbed by the host), so the ratio compares best with
best. The serve cases' commands come from one more, recorded serve run of the same
clients (its compute), so their wall is not charged for the recorder; ``--repeat N`` times
their serve run N times (the fastest counts). Each client closes its port when it is done,
as a client process does when it ends. Serve rows also give ``server_cpu_s``, the seconds
the server loop spent on a CPU during the clients' run (Linux: ``/proc/PID/schedstat``; the
rest of its wall it waited for input), and ``clients_cpu_s``, the clients' CPU time in
their loops, all together. The serve runs use ``--independent-clients`` (their
clients are one per robot, see ``firmware_emu.clock``); ``--independent no`` or ``both``
runs them without it too.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from khsim.base import argtypes
from khsim.base.pacing import DEFAULT_BAUD

HELP = "virtual-clock HIL runs (in-process, ptys, khsim serve) against their own compute"
SCENARIO = "paper-table1"
BAUD = DEFAULT_BAUD


CASES = ("inproc", "pty", "serve-threads", "serve-processes")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--seed", type=argtypes.seed, default=1, help="world and planner seed, %(type)s"
    )
    parser.add_argument(
        "--rounds",
        type=argtypes.int_in(1, 100_000),
        default=300,
        help="serve-threads: rounds per robot, %(type)s",
    )
    parser.add_argument(
        "--repeat",
        type=argtypes.int_in(1, 20),
        default=1,
        help="timed runs per case (planned cases: each followed by its world alone); the "
        "fastest of each counts, %(type)s",
    )
    parser.add_argument(
        "--independent",
        choices=("yes", "no", "both"),
        default="yes",
        help="serve cases: run khsim serve with --independent-clients (its clients are one "
        "per robot), without, or both in turn (default yes)",
    )
    parser.add_argument(
        "--cases", nargs="+", choices=CASES, default=list(CASES), help="cases to run (all)"
    )


def main(args: argparse.Namespace) -> int:
    rows = []
    modes = {"yes": (True,), "no": (False,), "both": (False, True)}[args.independent]
    for case in args.cases:
        if case.startswith("serve-"):
            rows += [_serve_case(args.seed, args.rounds, case, m, args.repeat) for m in modes]
        else:
            rows.append(_planned_case(case, args.seed, args.repeat))
    for row in rows:
        if args.json:
            print(json.dumps(row))
        else:
            mode = " (independent clients)" if row.get("independent_clients") else ""
            print(
                f"{row['case'] + mode:37s} {row['sim_s']:7.2f} s simulated in {row['wall_s']:6.2f} s "
                f"({row['realtime_factor']:5.1f}x real time); compute {row['compute_s']:6.2f} s;"
                f" wall / compute {row['ratio']:.2f}" + _cpu_text(row)
            )
    return 0


def _cpu_text(row: dict) -> str:
    if row.get("server_cpu_s") is None:
        return ""
    return f"; on a CPU: server {row['server_cpu_s']:.2f} s, clients {row['clients_cpu_s']:.2f} s"


def _row(case: str, sim_s: float, wall_s: float, compute_s: float, **extra: Any) -> dict:
    return {
        "case": case,
        "realtime_factor": sim_s / wall_s,
        "compute_s": compute_s,
        "wall_s": wall_s,
        "ratio": wall_s / compute_s,
        "sim_s": sim_s,
        **extra,
    }


class _Timed:
    """Wrap a planner: the same answers, with the seconds spent in it counted."""

    def __init__(self, planner: Any) -> None:
        self._planner = planner
        self.seconds = 0.0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._planner, name)

    def next_waypoints(self, positions: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self._planner.next_waypoints(positions)
        finally:
            self.seconds += time.perf_counter() - t0

    def at_goal(self, positions: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self._planner.at_goal(positions)
        finally:
            self.seconds += time.perf_counter() - t0


def _planned_case(transport: str, seed: int, repeat: int = 1) -> dict:
    from khsim.integration.planned_run import run_planned
    from khsim.sim.scenario import load_scenario
    from planner.hil.factory import build_planner

    scenario = load_scenario(SCENARIO)
    # The commands the world is fed, and when: from a run of the same seed with an observer
    # (the same run, deterministic), so the timed runs carry none.
    rx: list[tuple[float, int, bytes]] = []
    first = run_planned(
        scenario,
        build_planner(scenario, "ipso-igsa", "geodesic", seed, coordination="rules"),
        transport="inproc",
        baud=BAUD,
        seed=seed,
        on_exchange=lambda robot, d, data, t_sim, _w: (
            rx.append((t_sim, robot, data)) if d == "rx" else None
        ),
    )
    walls, planning, worlds = [], [], []
    for _ in range(repeat):  # timed run and world alone in turn: both see the same host
        planner = _Timed(
            build_planner(scenario, "ipso-igsa", "geodesic", seed, coordination="rules")
        )
        t0 = time.perf_counter()
        run = run_planned(scenario, planner, transport=transport, baud=BAUD, seed=seed)
        walls.append(time.perf_counter() - t0)
        planning.append(planner.seconds)
        if run.sim_time != first.sim_time or run.result.steps != first.result.steps:
            raise RuntimeError("the same seed gave another run: the benchmark's compute is void")
        worlds.append(_world_alone(scenario, seed, rx, run.sim_time, watch=True))
    world_s = min(worlds)
    return _row(
        transport,
        run.sim_time,
        min(walls),
        world_s + min(planning),
        world_s=world_s,
        planning_s=min(planning),
        repeat=repeat,
        steps=run.result.steps,
        success=run.result.success,
    )


def _world_alone(
    scenario: Any, seed: int, rx: list[tuple[float, int, bytes]], sim_s: float, watch: bool
) -> float:
    """Seconds to step a fresh world + firmwares through ``sim_s``, fed ``rx`` at its ticks."""
    from firmware_emu.firmware import Firmware
    from khsim.base.body import CONTROL_DT
    from khsim.integration.planned_run import TruthWatch
    from khsim.sim.simulation import Simulation

    feeds = sorted((math.floor(t / CONTROL_DT + 1e-6), k, r, d) for k, (t, r, d) in enumerate(rx))
    end_tick = math.floor(sim_s / CONTROL_DT + 1e-6)
    with Simulation(scenario, seed=seed) as sim:
        fws = [Firmware(robot, robot_id=i) for i, robot in enumerate(sim.robots)]
        for fw in fws:
            sim.add_tick_callback(fw.tick)
        truth = TruthWatch(scenario) if watch else None
        t0 = time.perf_counter()
        for tick, _, robot, data in feeds:
            _step_to(sim, tick, truth)
            fws[robot].feed(data)
        _step_to(sim, end_tick, truth)
        return time.perf_counter() - t0


def _step_to(sim: Any, tick: int, truth: Any) -> None:
    from khsim.base.body import CONTROL_DT

    while sim.ticks < tick:
        sim.step(CONTROL_DT)
        if truth is not None:
            truth(sim)


def _serve_case(
    seed: int, rounds: int, case: str = "serve-threads", independent: bool = True, repeat: int = 1
) -> dict:
    from khsim.sim.scenario import load_scenario
    from khsim.sinks.recording.reader import open_recording

    with tempfile.TemporaryDirectory(prefix="khsim-bench-hil-") as tmp:
        processes = case == "serve-processes"
        runs = [_serve_run(seed, rounds, None, processes, independent) for _ in range(repeat)]
        best = min(runs, key=lambda r: r.wall)
        rec_path = Path(tmp) / "serve.mcap"
        recorded = _serve_run(seed, rounds, rec_path, processes, independent)
        rx = _recorded_rx(open_recording(rec_path))
        compute = _world_alone(load_scenario(SCENARIO), seed, rx, recorded.sim_s, watch=False)
    return _row(
        case,
        best.sim_s,
        best.wall,
        compute,
        exchanges=best.exchanges,
        compute_sim_s=recorded.sim_s,
        server_cpu_s=best.server_cpu_s,
        clients_cpu_s=best.clients_cpu_s,
        independent_clients=independent,
        repeat=repeat,
    )


@dataclass(frozen=True)
class _ServeRun:
    wall: float  # s, from the clients' start to the last one's end
    sim_s: float
    exchanges: int
    server_cpu_s: float | None  # the server loop's time on a CPU meanwhile (Linux)
    clients_cpu_s: float  # the clients' CPU time in their loops, all together


def _serve_run(
    seed: int,
    rounds: int,
    record: Path | None,
    processes: bool = False,
    independent: bool = True,
) -> _ServeRun:
    """A ``khsim serve`` driven by one client thread (or process) per robot."""
    cmd = [sys.executable, "-m", "khsim.cli", "serve", SCENARIO, "--clock", "virtual"]
    cmd += ["--baud", str(BAUD), "--seed", str(seed), "--json"]
    if independent:
        cmd.append("--independent-clients")
    if record is not None:
        cmd.append(f"--record={record}")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ports = _ports(proc)
        cpu0 = _on_cpu_s(proc.pid)
        wall, clients_cpu = (_drive_processes if processes else _drive_threads)(ports, rounds)
        cpu1 = _on_cpu_s(proc.pid)
        proc.terminate()
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    last = json.loads(out.strip().splitlines()[-1])
    if not last.get("stopped"):
        raise RuntimeError(f"khsim serve did not stop cleanly: {err}")
    server_cpu = None if cpu0 is None or cpu1 is None else cpu1 - cpu0
    return _ServeRun(
        wall, float(last["sim_time_s"]), int(last["exchanges"]), server_cpu, clients_cpu
    )


def _on_cpu_s(pid: int) -> float | None:
    """Seconds the main thread of process ``pid`` (the server loop) has run on a CPU, from
    ``/proc/PID/schedstat`` (nanoseconds); None where there is no such file."""
    try:
        return int(Path(f"/proc/{pid}/schedstat").read_text().split()[0]) / 1e9
    except (OSError, ValueError, IndexError):
        return None


def _drive_threads(ports: list[str], rounds: int) -> tuple[float, float]:
    """(wall s, the client threads' CPU s in all)."""
    from planner.hil import Khepera

    links = [Khepera(p, baud=BAUD, timeout=10.0) for p in ports]
    cpu = [0.0] * len(links)
    threads = [
        threading.Thread(target=_wander_and_close, args=(link, i, rounds, cpu))
        for i, link in enumerate(links)
    ]
    t0 = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return time.perf_counter() - t0, sum(cpu)


def _wander_and_close(robot: Any, index: int, rounds: int, cpu: list[float]) -> None:
    """A thread's client: its wander, then its port closed, as a client process's is when
    it ends (a link left open with no client talking holds every later exchange up for the
    gathering window, see firmware_emu.clock). Its CPU seconds go to ``cpu[index]``."""
    t0 = time.thread_time()
    try:
        _wander(robot, index, rounds)
    finally:
        robot.close()
        cpu[index] = time.thread_time() - t0


def _drive_processes(ports: list[str], rounds: int) -> tuple[float, float]:
    """(wall s, the client processes' CPU s in all)."""
    ctx = multiprocessing.get_context("spawn")
    ready, go = ctx.Barrier(len(ports) + 1), ctx.Event()
    cpu = ctx.Array("d", len(ports))
    procs = [
        ctx.Process(target=_client_process, args=(p, i, rounds, ready, go, cpu))
        for i, p in enumerate(ports)
    ]
    for pr in procs:
        pr.start()
    ready.wait(timeout=120)  # every client has its port open
    t0 = time.perf_counter()
    go.set()
    for pr in procs:
        pr.join()
    wall = time.perf_counter() - t0
    if any(pr.exitcode != 0 for pr in procs):
        raise RuntimeError(f"a client process failed: {[pr.exitcode for pr in procs]}")
    return wall, float(sum(cpu[:]))


def _client_process(port: str, index: int, rounds: int, ready: Any, go: Any, cpu: Any) -> None:
    from planner.hil import Khepera

    with Khepera(port, baud=BAUD, timeout=10.0) as robot:
        ready.wait(timeout=120)
        go.wait()
        t0 = time.process_time()
        _wander(robot, index, rounds)
        cpu[index] = time.process_time() - t0


def _ports(proc: subprocess.Popen) -> list[str]:
    ports = []
    while True:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"khsim serve ended early: {proc.stderr.read()}")
        rec = json.loads(line)
        if "port" in rec:
            ports.append(rec["port"])
        if rec.get("ready"):
            return ports


def _wander(robot: Any, index: int, rounds: int) -> None:
    """A fixed client loop: every 10th round new wheel speeds, else read IR and counters."""
    for r in range(rounds):
        if r % 10 == 0:
            turn = ((r // 10 + index) % 5 - 2) * 2
            robot.set_speed(8 + turn, 8 - turn)
        if r % 2:
            robot.read_proximity()
        else:
            robot.read_position()
    robot.set_speed(0, 0)


def _recorded_rx(rec: Any) -> list[tuple[float, int, bytes]]:
    import base64

    out = []
    for m in rec.messages(["/serial"]):
        if m.data["direction"] == "rx":
            out.append(
                (
                    float(m.data["t_sim"]),
                    int(m.data["robot"]),
                    base64.b64decode(m.data["data_base64"]),
                )
            )
    return out
