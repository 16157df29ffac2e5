"""Recording planned runs: ``khsim drive --record``, ``khsim run --planner --record`` and
``khsim demo`` write MCAP files holding the serial traffic, planner steps and metrics."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import av
import pytest

from khsim.cli import main as khsim_main
from khsim.sinks.recording.reader import open_recording

SCENARIO = """
name = "rec-swap"
[arena]
width = 1000
height = 800
[[obstacle]]
polygon = [[450, 620], [550, 620], [550, 700], [450, 700]]
[[robot]]
start = [150, 400, 0]
goal = [850, 400]
[[robot]]
start = [850, 420, 180]
goal = [150, 380]
"""


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    path = tmp_path / "rec-swap.toml"
    path.write_text(SCENARIO)
    return path


def topic_counts(path: Path) -> dict[str, int]:
    return open_recording(path).summary()["messages"]


def test_run_planner_fast_records_serial_steps_and_metrics(
    scenario_file: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run.mcap"
    rc = khsim_main(
        ["run", str(scenario_file), "--planner", "ipso-igsa", "--fast", f"--record={out}"]
    )
    assert rc == 0
    counts = topic_counts(out)
    assert counts["/serial"] > 100  # every exchange, both directions
    assert counts["/planner/steps"] % 2 == 0 and counts["/planner/steps"] >= 4
    assert counts["/metrics"] == 1
    assert counts["/tf"] > 100  # the simulator's poses at the probe's rate
    metrics = [r.data for r in open_recording(out).messages(["/metrics"])]
    assert metrics[0]["summary"]["success"] is True
    # the summary counts the planner steps the run took, as the run and its metrics do
    assert open_recording(out).summary()["planner_steps"] == metrics[0]["summary"]["steps"]
    assert metrics[0]["summary"]["true_robot_contacts"] == 0
    events = [
        (m.data["name"], m.data["message"], m.t)
        for m in open_recording(out).messages(["/log"])
        if m.data["name"].startswith("khsim.event.")
    ]
    arrivals = sorted(msg.split(":")[0] for name, msg, _ in events if name.endswith("goal_reached"))
    assert arrivals == ["robot 0", "robot 1"]  # each robot once, as it reaches its goal
    assert [n for n, _, _ in events][:2] == ["khsim.event.client_connected"] * 2
    assert all(t > 0 for n, _, t in events if n.endswith("goal_reached"))


def test_drive_record_holds_both_directions_of_every_link(
    scenario_file: Path, tmp_path: Path
) -> None:
    serve = subprocess.Popen(
        [sys.executable, "-m", "khsim.cli", "serve", str(scenario_file), "--json",
         "--baud", "115200", "--clock", "virtual"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        ports = []
        for line in serve.stdout:
            rec = json.loads(line)
            if rec.get("ready"):
                break
            ports.append(rec["port"])
        out = tmp_path / "drive.mcap"
        cmd = [sys.executable, "-m", "khsim.cli", "drive", "--scenario", str(scenario_file),
               "--baud", "115200", "--clock", "virtual", f"--record={out}",
               "--coordination", "rules"]  # the optimiser chooses the moves  # fmt: skip
        for p in ports:
            cmd += ["--port", p]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
    finally:
        serve.terminate()
        serve.wait(timeout=20)
    rec = open_recording(out)
    seen = {(r.data["robot"], r.data["direction"]) for r in rec.messages(["/serial"])}
    assert seen == {(0, "rx"), (0, "tx"), (1, "rx"), (1, "tx")}
    first = next(m for m in (r.data for r in rec.messages(["/serial"])) if m["direction"] == "tx")
    assert first["text"].endswith("\\r\\n")  # a reply line, as the robot sent it
    steps = [r.data for r in rec.messages(["/planner/steps"])]
    assert {m["optimiser"] for m in steps} == {"ipso-igsa"}
    # Each planned robot's step carries the fitness of its chosen move.
    assert any(isinstance(m["best_fitness"], float) for m in steps)
    assert rec.metadata["khsim.run"]["clock_mode"] == "drive-virtual"


def test_demo_writes_recording_video_and_stills(scenario_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "demo"
    rc = khsim_main(
        ["demo", "--scenario", str(scenario_file), "--fast", "--out", str(out),
         "--baud", "115200", "--stills", "3", "--video-size", "320x240"]
    )  # fmt: skip
    assert rc == 0
    counts = topic_counts(out / "rec-swap.mcap")
    assert counts["/metrics"] == 1 and counts["/serial"] > 0
    with av.open(str(out / "rec-swap.mp4")) as video:
        stream = video.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert (stream.width, stream.height) == (320, 240)
        assert sum(1 for _ in video.decode(stream)) > 10
    stills = sorted((out / "stills").glob("*.png"))
    assert len(stills) == 3 and stills[0].name.endswith("initial.png")
