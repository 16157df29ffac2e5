"""``khsim bench hil`` end to end: the serve case (a real ``khsim serve``, one driver thread
per robot, the compute replayed from a recorded run) and a planned case (the run timed
with no observer, its compute from the same seed's commands), fields as documented."""

from __future__ import annotations

import json
import subprocess
import sys


def test_bench_hil_serve_case_prints_its_fields() -> None:
    cmd = [sys.executable, "-m", "khsim.cli", "bench", "hil", "--json"]
    cmd += ["--cases", "serve-threads", "--rounds", "20", "--independent", "both"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=240, check=True).stdout
    plain, row = [json.loads(line) for line in out.splitlines()]
    assert (plain["case"], plain["independent_clients"]) == ("serve-threads", False)
    assert (row["case"], row["independent_clients"]) == ("serve-threads", True)
    assert plain["exchanges"] == row["exchanges"]
    # where the wall went: the server loop's time on a CPU, the clients' CPU time
    assert row["server_cpu_s"] > 0 and row["clients_cpu_s"] > 0
    assert set(row) >= {"realtime_factor", "compute_s", "wall_s", "ratio", "sim_s"}
    assert row["exchanges"] == 6 * (20 + 2 + 1)  # reads, speed sets, the final stop
    # the recorded twin run was the same traffic; its overlaps depend on how the client
    # threads were scheduled (a loaded host serialises some), so its timeline is close
    assert 0.5 * row["sim_s"] <= row["compute_sim_s"] <= 2.0 * row["sim_s"]
    assert row["ratio"] == row["wall_s"] / row["compute_s"] and row["compute_s"] > 0


def test_bench_hil_planned_case_times_the_run_against_its_compute() -> None:
    cmd = [sys.executable, "-m", "khsim.cli", "bench", "hil", "--json", "--cases", "inproc"]
    cmd += ["--repeat", "2"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=True).stdout
    (row,) = [json.loads(line) for line in out.splitlines()]
    assert row["case"] == "inproc" and row["repeat"] == 2
    # the benchmark's run is paper-table1's planned run: every robot at its goal, 24 steps
    assert row["success"] is True and row["steps"] == 24
    assert row["sim_s"] == 63.68
    assert row["compute_s"] == row["world_s"] + row["planning_s"]
    assert row["world_s"] > 0 and row["planning_s"] > 0
    assert row["ratio"] == row["wall_s"] / row["compute_s"]
    assert row["realtime_factor"] == row["sim_s"] / row["wall_s"]
