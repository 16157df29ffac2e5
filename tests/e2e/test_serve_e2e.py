"""End to end: ``khsim serve`` in a subprocess, the planner's driver on the port it prints.

The robot faces a wall 125 mm ahead; driving forward with D, the counters (H) climb and
the front IR readings (N) rise as it closes in. SIGTERM then shuts the server down
cleanly: exit status 0, symlink removed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from planner.hil.khepera import Khepera

SCENARIO = """
name = "wall-ahead"
[arena]
width = 500
height = 300
[[obstacle]]  # a wall across the robot's path, 125 mm ahead of its nose
polygon = [[260, 40], [300, 40], [300, 260], [260, 260]]
height = 60
[[robot]]
start = [100, 150, 0]
"""


def start_server(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, list[dict]]:
    path = tmp_path / "wall.toml"
    path.write_text(SCENARIO)
    cmd = [sys.executable, "-m", "khsim.cli", "serve", str(path), "--json", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[dict] = []
    while True:
        line = proc.stdout.readline()
        if not line:
            proc.kill()
            pytest.fail(f"khsim serve ended early: {proc.stderr.read()}")
        lines.append(json.loads(line))
        if lines[-1].get("ready"):
            return proc, lines


def stop_server(proc: subprocess.Popen) -> int:
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_driver_drives_a_served_robot_towards_a_wall(tmp_path: Path) -> None:
    link = str(tmp_path / "khepera{i}")
    proc, lines = start_server(tmp_path, "--baud", "115200", "--speedup", "2", "--link", link)
    try:
        robots = [rec for rec in lines if "robot" in rec]
        assert robots == [{"robot": 0, "port": robots[0]["port"], "link": link.format(i=0)}]
        assert lines[-1]["ready"] is True
        assert os.readlink(robots[0]["link"]) == robots[0]["port"]
        with Khepera(robots[0]["link"], baud=115200, timeout=1.0) as robot:
            assert robot.version() == ("5.02", "5.01")
            counters = [robot.read_position()]
            front = [max(robot.read_proximity()[2:4])]
            robot.set_speed(20, 20)  # 160 mm/s
            deadline = time.monotonic() + 30
            while front[-1] < front[0] + 400 and time.monotonic() < deadline:
                time.sleep(0.05)
                counters.append(robot.read_position())
                front.append(max(robot.read_proximity()[2:4]))
            robot.stop()
    finally:
        rc = stop_server(proc)
    assert rc == 0, proc.stderr.read()
    assert not os.path.lexists(robots[0]["link"])
    lefts = [c[0] for c in counters]
    rights = [c[1] for c in counters]
    assert lefts == sorted(lefts) and rights == sorted(rights)  # forward, never back
    assert lefts[-1] > 500 and rights[-1] > 500  # > 40 mm of wheel travel
    assert front[-1] >= front[0] + 400, front  # the wall came into view and grew near


def test_serve_reports_a_broken_scenario_without_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[arena]\nwidth = -5\n")
    out = subprocess.run(
        [sys.executable, "-m", "khsim.cli", "serve", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2
    assert "khsim: error:" in out.stderr and "Traceback" not in out.stderr


def test_serve_over_tcp_and_stop(tmp_path: Path) -> None:
    proc, lines = start_server(tmp_path, "--tcp", "--baud", "0")
    try:
        port = lines[0]["port"]
        assert port.startswith("socket://127.0.0.1:")
        with Khepera(port, timeout=1.0) as robot:
            robot.write_bus(42, 5)
            assert robot.read_bus(5) == 42
    finally:
        rc = stop_server(proc)
    assert rc == 0
    last = json.loads(proc.stdout.read().strip().splitlines()[-1])
    assert last["stopped"] is True and last["sim_time_s"] > 0
    assert last["exchanges"] >= 2  # W and R (the driver may flush with more)
