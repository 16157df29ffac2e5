"""The results table: one row per run, written as ``results.csv`` and ``results.parquet``.

Columns: ``scenario``, ``algorithm``, ``variant``, ``seed``, one per ``[grid]`` key,
``coordination`` where the grid does not name it (what the run planned with: its variant's
default, empty for ORCA), then :data:`MEASURES`. Rows are in the sweep's order (not the order runs ended), so the table
of a sweep is the same whichever backend ran it, except :data:`CLOCK_COLUMNS` (timings
and the worker's name). Both files are replaced whole (written beside, then renamed:
:func:`khsim.sweep.folder.replacing`).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from khsim.sweep.folder import replacing
from khsim.sweep.grid import Run

KEYS = ("scenario", "algorithm", "variant", "seed")
METRICS = ("success", "collisions", "steps", "path_ratio", "attpd", "auttd", "turns")
MEASURES = METRICS + ("plan_seconds", "wall_seconds", "worker", "khsim_version", "error")
CLOCK_COLUMNS = ("plan_seconds", "wall_seconds", "worker")
PARQUET_HINT = "pip install -e '.[cluster]' (or pip install pyarrow)"


def columns(grid_keys: tuple[str, ...]) -> list[str]:
    coordination = [] if "coordination" in grid_keys else ["coordination"]
    return list(KEYS) + list(grid_keys) + coordination + list(MEASURES)


def make_row(run: Run, result: dict[str, Any] | None, error: str = "") -> dict[str, Any]:
    """The row of ``run`` from the task's result (None, with ``error``: no result)."""
    result = result or {}
    metrics = result.get("metrics") or {}
    row: dict[str, Any] = {
        "scenario": run.scenario,
        "algorithm": run.algorithm,
        "variant": run.variant,
        "seed": run.seed,
    }
    row.update(run.params)
    if "coordination" not in run.params:
        row["coordination"] = _default_coordination(run.algorithm, run.variant)
    for name in METRICS + ("plan_seconds",):
        row[name] = metrics.get(name)
    if not metrics:
        row["success"] = False
    row["wall_seconds"] = result.get("wall_seconds")
    row["worker"] = result.get("worker", "")
    row["khsim_version"] = result.get("khsim_version", "")
    row["error"] = result.get("error") or error
    return row


def _default_coordination(algorithm: str, variant: str) -> str:
    """The coordination a run that names none planned with ("" for ORCA, which has none)."""
    from planner.names import Algorithm, default_coordination

    return "" if algorithm == Algorithm.ORCA else str(default_coordination(variant))


def write_csv(path: Path, rows: list[dict[str, Any]], cols: list[str]) -> None:
    with replacing(path) as fh:
        writer = csv.DictWriter(fh, fieldnames=cols)
        writer.writeheader()
        for row in rows:
            writer.writerow({c: _csv_value(row.get(c)) for c in cols})


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, list | tuple):
        return json.dumps(list(v))
    return v


def parquet_available() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def write_parquet(path: Path, rows: list[dict[str, Any]], cols: list[str]) -> bool:
    """Write the table; False (nothing written) when pyarrow is not installed."""
    if not parquet_available():
        return False
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = {
        "scenario": pa.string(),
        "algorithm": pa.string(),
        "variant": pa.string(),
        "coordination": pa.string(),
        "seed": pa.int64(),
        "success": pa.bool_(),
        "collisions": pa.int64(),
        "steps": pa.int64(),
        "worker": pa.string(),
        "khsim_version": pa.string(),
        "error": pa.string(),
    }
    floats = ("path_ratio", "attpd", "auttd", "turns", "plan_seconds", "wall_seconds")
    arrays = []
    for c in cols:
        values = [row.get(c) for row in rows]
        kind = types.get(c, pa.float64() if c in floats else None)
        arrays.append(pa.array(values, type=kind))
    table = pa.Table.from_arrays(arrays, names=cols)
    with replacing(path, "wb") as fh:
        pq.write_table(table, fh)
    return True


def read_csv(path: Path) -> list[dict[str, str]]:
    """The rows of a ``results.csv`` as text (what tests and tools compare)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))
