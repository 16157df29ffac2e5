"""``khsim bench sweep --json`` runs end to end (tiny grid) and reports every case."""

from __future__ import annotations

import json
import subprocess
import sys


def test_bench_sweep_reports_both_backends_and_the_targets() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "khsim.cli", "bench", "sweep", "--json"]
        + ["--workers", "1", "--seeds", "1", "--passes", "1"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    rows = {r["case"]: r for r in map(json.loads, out.stdout.splitlines())}
    assert set(rows) == {"local-pool", "dask-localcluster", "target"}
    for case in ("local-pool", "dask-localcluster"):
        r = rows[case]
        assert r["runs"] == 3 and r["workers"] == 1 and r["errors"] == 0
        assert r["identical"] is True  # the same table from both backends
        assert r["runs_per_s"] > 0 and r["seconds"] > 0 and r["overhead_ms_per_run"] >= 0
    assert rows["local-pool"]["ratio"] == 1.0 and rows["dask-localcluster"]["ratio"] > 0
    assert set(rows["target"]) == {"case", "dask_within_10pct", "overhead_le_20ms"}
