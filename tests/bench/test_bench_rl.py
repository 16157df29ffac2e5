"""``khsim bench rl --json`` runs end to end: one row per case, with its same-run ratio."""

from __future__ import annotations

import json
import subprocess
import sys


def test_bench_rl_reports_every_case_with_its_bare_baseline() -> None:
    cmd = [sys.executable, "-m", "khsim.cli", "bench", "rl", "--json", "--repeat", "1"]
    cmd += ["--agent-steps", "300", "--cases", "single", "vector-16", "parallel-paper-table1"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    rows = {rec["case"]: rec for rec in map(json.loads, out.stdout.splitlines())}
    assert set(rows) == {"single", "vector-16", "parallel-paper-table1"}
    assert [rows[c]["robots"] for c in rows] == [1, 16, 6]
    for r in rows.values():
        assert r["agent_steps_per_s"] > 0 and r["bare_agent_steps_per_s"] > 0
        # the ratios compare robots stepped: the same bodies for the same periods
        ratio = r["bare_agent_steps_per_s"] / r["robot_steps_per_s"]
        assert abs(r["cost_ratio"] - ratio) < 0.01 * ratio + 0.002
        resting = r["bare_resting_agent_steps_per_s"] / r["robot_steps_per_s"]
        assert abs(r["cost_ratio_resting"] - resting) < 0.01 * resting + 0.002
        floor = r["bare_agent_steps_per_s"] / r["bare_steered_agent_steps_per_s"]
        assert abs(r["cost_ratio_floor"] - floor) < 0.01 * floor + 0.002
    # every robot of one env and of the vector env is an agent stepping; the PettingZoo
    # env's world also steps the robots of agents whose episodes ended
    for case in ("single", "vector-16"):
        assert rows[case]["robot_steps_per_s"] == rows[case]["agent_steps_per_s"]
    par = rows["parallel-paper-table1"]
    assert par["robot_steps_per_s"] >= par["agent_steps_per_s"]
    # the least Gymnasium env of one robot: timed for the single case only
    one = rows["single"]
    floor = one["bare_agent_steps_per_s"] / one["bare_gym_agent_steps_per_s"]
    assert abs(one["cost_ratio_gym_floor"] - floor) < 0.01 * floor + 0.002
    assert "cost_ratio_gym_floor" not in par and "cost_ratio_gym_floor" not in rows["vector-16"]
    # 24 IR rays per robot, and 8 to the one lamp of paper-table1
    assert rows["vector-16"]["rays_per_period"] == 16 * 32


def test_bench_rl_refuses_an_unknown_case() -> None:
    cmd = [sys.executable, "-m", "khsim.cli", "bench", "rl", "--cases", "vector-7"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "invalid choice" in out.stderr


def test_bench_rl_reports_the_steered_baseline() -> None:
    """The third bare side (each tick every heading read and the velocity set along it)
    is reported with its same-run ratio."""
    cmd = [sys.executable, "-m", "khsim.cli", "bench", "rl", "--json", "--repeat", "1"]
    cmd += ["--agent-steps", "100", "--cases", "single"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    (row,) = map(json.loads, out.stdout.splitlines())
    assert row["bare_steered_agent_steps_per_s"] > 0
    steered = row["bare_steered_agent_steps_per_s"] / row["robot_steps_per_s"]
    assert abs(row["cost_ratio_steered"] - steered) < 0.01 * steered + 0.002
