"""``khsim bench planner --json`` runs end to end and reports every case with its ratio."""

from __future__ import annotations

import json
import subprocess
import sys


def test_bench_planner_reports_every_case() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "khsim.cli", "bench", "planner", "--json", "--crowd-steps", "2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    rows = {rec["case"]: rec for rec in map(json.loads, out.stdout.splitlines())}
    assert set(rows) == {
        "world",
        "jit-load",
        "step-geodesic",
        "run-geodesic",
        "step-geodesic-numpy",
        "step-paper",
        "run-paper",
        "step-paper-numpy",
        "baseline-step",
        "step-geodesic-reserve",
        "crowd-step-rules",
        "crowd-step-reserve",
        "crowd-baseline-step",
    }
    assert all(r["seconds"] >= 0 for r in rows.values())
    cases = ("step-geodesic-numpy", "step-paper-numpy", "baseline-step", "crowd-baseline-step")
    cases += ("step-geodesic-reserve", "crowd-step-reserve")
    for case in cases:
        assert rows[case]["ratio"] > 0  # a ratio against the compiled step, measured here
    assert rows["world"]["ratio"] is None
