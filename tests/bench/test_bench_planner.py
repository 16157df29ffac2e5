"""``khsim bench planner --json`` runs end to end and reports every case with its ratio."""

from __future__ import annotations

import json
import subprocess
import sys


def test_bench_planner_reports_every_case() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "khsim.cli", "bench", "planner", "--json"]
        + ["--crowd-steps", "1", "--crowd-baseline-robots", "1"],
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
        "baseline-step-paper",
        "step-geodesic-reserve",
        "step-geodesic-spacetime",
        "crowd-step-rules",
        "crowd-step-reserve",
        "crowd-step-spacetime",
        "crowd-step-paper",
        "crowd-baseline-step",
        "crowd-baseline-step-paper",
    }
    assert all(r["seconds"] >= 0 for r in rows.values())
    cases = ("step-geodesic-numpy", "step-paper-numpy", "baseline-step", "crowd-baseline-step")
    cases += ("baseline-step-paper", "crowd-baseline-step-paper")
    cases += ("step-geodesic-reserve", "crowd-step-reserve")
    cases += ("step-geodesic-spacetime", "crowd-step-spacetime")
    for case in cases:
        assert rows[case]["ratio"] > 0  # a ratio against the compiled step, measured here
    assert rows["world"]["ratio"] is None


def test_text_output_names_what_each_ratio_compares_with() -> None:
    from khsim.cli.benchmarks.planner import format_rows

    lines = format_rows(
        [
            ("world", 0.2, None),
            ("baseline-step", 2.0, 300.0),
            ("crowd-step-reserve", 3.0, 2.0),
            ("crowd-baseline-step-paper", 9.0, 90.0),
        ],
        as_json=False,
    )
    assert lines[0].startswith("world") and "ratio" not in lines[0]
    assert lines[1].endswith("ratio 300.0x (vs the compiled step)")
    assert lines[2].endswith("ratio 2.0x (vs crowd-step-rules)")
    assert lines[3].endswith("ratio 90.0x (vs crowd-step-paper)")


def test_threads_add_the_shared_steps_against_one_thread() -> None:
    """``--threads 2`` adds the geodesic steps with the swarms on two threads, each with
    its ratio against the same step on one, named with the thread count."""
    import os

    out = subprocess.run(
        [sys.executable, "-m", "khsim.cli", "bench", "planner", "--json", "--threads", "2"]
        + ["--crowd-steps", "1", "--crowd-baseline-robots", "1"],
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ, NUMBA_NUM_THREADS="2"),
    )
    assert out.returncode == 0, out.stderr
    rows = {rec["case"]: rec for rec in map(json.loads, out.stdout.splitlines())}
    for case in ("step-geodesic-2-threads", "crowd-step-rules-2-threads"):
        assert rows[case]["ratio"] > 0
    from khsim.cli.benchmarks.planner import format_rows

    line = format_rows([("crowd-step-rules-2-threads", 0.05, 0.6)], as_json=False)[0]
    assert line.endswith("ratio 0.6x (vs crowd-step-rules, one thread)")
