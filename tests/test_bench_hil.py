"""``khsim bench hil``: the serve case end to end (a real ``khsim serve``, one driver thread
per robot, the compute replayed from a recorded run), fields as documented."""

from __future__ import annotations

import json
import subprocess
import sys


def test_bench_hil_serve_case_prints_its_fields() -> None:
    cmd = [sys.executable, "-m", "khsim.cli", "bench", "hil", "--json"]
    cmd += ["--cases", "serve-threads", "--rounds", "20"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=240, check=True).stdout
    (row,) = [json.loads(line) for line in out.splitlines()]
    assert row["case"] == "serve-threads"
    assert set(row) >= {"realtime_factor", "compute_s", "wall_s", "ratio", "sim_s"}
    assert row["exchanges"] == 6 * (20 + 2 + 1)  # reads, speed sets, the final stop
    # the recorded twin run was the same traffic; its overlaps depend on how the client
    # threads were scheduled (a loaded host serialises some), so its timeline is close
    assert 0.5 * row["sim_s"] <= row["compute_sim_s"] <= 2.0 * row["sim_s"]
    assert row["ratio"] == row["wall_s"] / row["compute_s"] and row["compute_s"] > 0
