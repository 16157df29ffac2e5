"""The foraging scenario and the built-in ``forage`` controller: over ptys on the virtual
clock, recorded; the recording resimulates to the same object poses; the run is the same
for the same seed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from khsim.integration.controlled_run import NEST_RADIUS_MM, delivered, run_controlled
from khsim.integration.replay import resimulate
from khsim.sim.scenario import load_scenario
from khsim.sinks.recording.reader import Recording

ROOT = Path(__file__).resolve().parents[2]


def _khsim(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "khsim", *args],
        capture_output=True, text=True, timeout=600, cwd=cwd, env=env,
    )  # fmt: skip


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[dict, Path]:
    """``khsim run foraging --controller forage`` over ptys for 40 s, recorded, --json."""
    out = tmp_path_factory.mktemp("forage")
    path = out / "forage.mcap"
    run = _khsim(
        "run", "foraging", "--controller", "forage", "--seconds", "40", "--json",
        "--record", str(path), cwd=out,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1]), path


def test_the_cli_run_forages_over_ptys_and_counts_the_nest(recorded) -> None:
    summary, path = recorded
    assert summary["controller"] == "forage" and summary["objects"] == 10
    assert summary["sim_time_s"] >= 40.0 and summary["exchanges"] > 1000
    # (none yet at 40 s since the fingers are bodies that push objects and meet walls:
    # the first reaches the nest after 80 s; the 600 s test below counts deliveries)
    assert isinstance(summary["delivered"], int) and summary["delivered"] >= 0
    assert summary["recording"] == str(path) and path.exists()
    # the count is the world's: objects on the table within the nest's radius of the lamp
    scenario = load_scenario("foraging")
    final = np.array([[*p, 0.0] for p in summary["final_object_poses_mm"]])
    assert delivered(scenario, final) == summary["delivered"]
    lamp = np.array(scenario.lights[0].position)
    starts = np.array([o.start[:2] for o in scenario.objects])
    assert (np.hypot(*(starts - lamp).T) > NEST_RADIUS_MM).all()  # none starts in the nest


def test_the_recording_holds_the_objects_and_resimulates_to_their_poses(recorded) -> None:
    summary, path = recorded
    rec = Recording(path)
    tf = next(iter(rec.messages(["/tf"])))
    frames = [t["child_frame_id"] for t in tf.data["transforms"]]
    assert frames == ["robot0", "robot1", *(f"object{k}" for k in range(10))]
    scene = next(iter(rec.messages(["/scene"])))
    assert {f"object{k}" for k in range(10)} <= {e["id"] for e in scene.data["entities"]}
    result = resimulate(rec)
    assert result["objects"] == 10 and result["object_pose_samples"] > 100
    assert result["max_object_position_error_mm"] == 0.0  # same machine: bit for bit
    assert result["max_position_error_mm"] == 0.0
    for robot in result["robots"]:
        assert robot["replies_identical"] == robot["replies_recorded"] > 100
    final = np.array(result["final_object_poses"])[:, :3]
    assert np.allclose(final, summary["final_object_poses_mm"], atol=0.01)


def test_a_forage_run_is_the_same_for_the_same_seed() -> None:
    scenario = load_scenario("foraging")
    a = run_controlled(scenario, "forage", seconds=15, transport="inproc", seed=4)
    b = run_controlled(scenario, "forage", seconds=15, transport="inproc", seed=4)
    assert a.exchanges == b.exchanges
    assert np.array_equal(a.objects, b.objects) and np.array_equal(a.poses, b.poses)
    moved = np.hypot(*(a.objects[:, :2] - [o.start[:2] for o in scenario.objects]).T)
    assert moved.max() > 20.0  # something was carried or pushed


def test_a_controller_on_robots_without_the_gripper_is_refused_clearly(tmp_path) -> None:
    run = _khsim("run", "empty", "--controller", "forage", "--seconds", "1", "--fast",
                 cwd=tmp_path)  # fmt: skip
    assert run.returncode == 2, run.stderr
    assert run.stderr.startswith("khsim: error: ") and "Traceback" not in run.stderr
    assert "gripper" in run.stderr


@pytest.mark.timeout(1800)  # up to 600 simulated seconds: minutes on a loaded 2-core machine
def test_at_least_three_objects_reach_the_nest_within_600_seconds() -> None:
    """The issue's bar: 3 within 600 s. (With the gripper's fingers a body of the world, 23
    mm past the rim, the robots lose time at walls and objects they push aside: seed 0
    delivers 7 of 10 by 600 s in-process, measured; 2 by 150 s, the third at 165 s.) The run
    ends at the first whole second with 3 in the nest, so it also shows that it ends early."""
    run = run_controlled(
        load_scenario("foraging"), "forage", seconds=600, transport="inproc", until_delivered=3
    )
    assert run.delivered >= 3 and run.sim_time < 600.0
    assert sum(f.delivered for f in run.result) >= run.delivered  # each put down at the nest


def test_khsim_serve_foraging_serves_the_turrets_to_an_outside_client(tmp_path) -> None:
    """``khsim serve foraging`` over ptys: robot 0 answers the gripper and refuses the
    camera, robot 1 answers both; the arm moves in time (realtime clock)."""
    import signal
    import time

    from planner.hil.khepera import Khepera, KheperaErrorReply

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "khsim", "serve", "foraging", "--json", "--baud", "115200"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=tmp_path)  # fmt: skip
    try:
        lines = []
        while not (lines and lines[-1].get("ready")):
            line = proc.stdout.readline()
            assert line, proc.stderr.read()
            lines.append(json.loads(line))
        ports = [rec["port"] for rec in lines if "robot" in rec]
        with (
            Khepera(ports[0], baud=115200, timeout=1.0) as a,
            Khepera(ports[1], baud=115200, timeout=1.0) as b,
        ):
            assert a.gripper_version() == b.gripper_version() == 1 == b.camera_version()
            with pytest.raises(KheperaErrorReply):
                a.camera_version()
            a.set_arm(249)
            seen = []
            deadline = time.monotonic() + 10
            while (not seen or seen[-1] != 249) and time.monotonic() < deadline:
                seen.append(a.read_arm())
                time.sleep(0.05)
            assert seen[-1] == 249 and any(180 < v < 249 for v in seen)  # it moved, in time
            assert len(b.read_image()) == 64
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
