"""Watching learning envs live: the live Foxglove server's sink as an env's sink, and
``khsim env ID --live``, each against a real WebSocket client on 127.0.0.1."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import khsim.rl
from khsim.cli.commands.env import ENVS, PARALLEL
from khsim.sinks.live.client import FoxgloveClient
from khsim.sinks.live.server import FoxgloveSink, LiveServer

ROOT = Path(__file__).resolve().parents[1]


def test_a_vector_env_is_served_live_through_its_sinks():
    with LiveServer("127.0.0.1", 0, name="khsim rl") as live:
        sink = FoxgloveSink(live)
        env = gym.make_vec(
            "khsim.rl:KheperaAvoid-v0",
            num_envs=4,
            vectorization_mode="vector_entry_point",
            sinks=(sink,),
        )
        with FoxgloveClient(live.url) as viewer:
            viewer.wait(lambda: "/tf" in viewer.channels, "/tf advertised")
            viewer.subscribe(["/tf", "/robots/proximity"])
            viewer.wait(lambda: live.subscriptions >= 2, "subscribed")
            obs, _ = env.reset(seed=3)
            for _ in range(10):
                obs, *_ = env.step(np.full((4, 2), 0.2, np.float32))
            viewer.wait(lambda: viewer.count("/robots/proximity") >= 11, "every step's readings")
            last = viewer.messages("/robots/proximity")[-1]
            tf = viewer.messages("/tf")[-1].json()
        env.close()
    assert last.log_time == round(1.0e9)  # ten 100 ms control periods after the start
    assert last.json()["values"] == obs[:, :8].astype(int).tolist()
    assert len(tf["transforms"]) == 4  # every table's robot


@pytest.mark.slow
def test_khsim_env_live_serves_the_episode_to_a_viewer(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "khsim", "env", "KheperaAvoid-v0", "--max-steps", "15"]
    cmd += ["--live", "0", "--live-wait", "--speed", "50", "--json"]
    cmd += ["--record", str(tmp_path / "watched.mcap")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        url = json.loads(proc.stdout.readline())["live"]
        with FoxgloveClient(url) as viewer:
            viewer.wait(lambda: "/tf" in viewer.channels, "/tf advertised")
            viewer.subscribe(["/tf"])
            viewer.wait(lambda: viewer.count("/tf") >= 16, "the start and 15 steps")
            times = [m.log_time for m in viewer.messages("/tf")]
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    row = json.loads(out.splitlines()[-1])
    assert row["event"] == "episode" and row["steps"] == 15
    assert times[-1] == round(1.5e9)  # the env's timeline: 15 periods of 100 ms
    assert (tmp_path / "watched.mcap").stat().st_size > 0


def test_the_command_knows_every_env():
    assert set(ENVS) == set(khsim.rl.ENV_IDS) and PARALLEL not in ENVS


@pytest.mark.parametrize("bad", [["Nope-v0"], ["KheperaAvoid-v0", "--policy", "/nonexistent.npz"]])
def test_khsim_env_refuses_bad_input_in_one_line(bad, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "khsim", "env", *bad],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "error" in proc.stderr


@pytest.mark.slow
def test_khsim_env_runs_a_policy_as_the_env_does(tmp_path):
    """``khsim env ID --policy FILE``: the episode's reward is the in-process env's for
    the same policy and seed (bit for bit, same machine)."""
    from khsim.rl.policy import MLPPolicy

    count = MLPPolicy.param_count("avoid", (4,))
    policy = MLPPolicy.from_flat("avoid", (4,), np.random.default_rng(3).normal(size=count))
    path = policy.save(tmp_path / "p.npz")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "khsim", "env", "KheperaAvoid-v0", "--policy", str(path)]
    cmd += ["--max-steps", "25", "--seed", "4", "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    row = json.loads(out.stdout.splitlines()[-1])
    local = gym.make("khsim.rl:KheperaAvoid-v0", max_steps=25)
    obs, _ = local.reset(seed=4)
    done, total = False, 0.0
    while not done:
        obs, rew, term, trunc, _ = local.step(policy.act(obs[None, :]).astype(np.float32)[0])
        total += rew
        done = term or trunc
    local.close()
    assert total > 1.0  # this policy drives (a policy that stands still would earn 0)
    assert row["reward"] == round(total, 4) and row["steps"] <= 25
