"""``khsim bench serial --json`` runs end to end and reports every case (tiny sizes)."""

from __future__ import annotations

import json
import subprocess
import sys


def test_bench_serial_reports_every_case() -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "khsim.cli",
            "bench",
            "serial",
            "--json",
            "--exchanges",
            "50",
            "--seconds",
            "0.25",
            "--pacing",
            "3",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    rows = {rec["case"]: rec for rec in map(json.loads, out.stdout.splitlines())}
    assert set(rows) == {
        "pty-echo-baseline",
        "pty-emulator",
        "pty-driver",
        "throughput-1",
        "throughput-6",
        "pacing-9600",
        "pacing-115200",
    }
    for case, rec in rows.items():
        assert rec["median_ms"] > 0 and rec["p99_ms"] >= rec["median_ms"], case
        assert ("ratio" in rec) == (case != "pty-echo-baseline"), case
    for baud in (9600, 115200):
        rec = rows[f"pacing-{baud}"]
        assert rec["server_ratio"] >= 1.0  # a reply never leaves before its wire time
        assert rec["median_ms"] >= rec["expected_ms"]
    assert rows["throughput-6"]["exchanges_per_s_per_robot"] > 0
