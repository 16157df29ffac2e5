"""Per-cell aggregates of a sweep: ``summary.json`` and ``report.md``.

The statistics are ``khsim paper``'s: mean ± std over seeds; two-sided Mann–Whitney U
(scipy) of steps and path ratio against the IPSO–IGSA cell with the same other values;
ATTPD (Eq. 39, Σ_k |shortest_k − mean over seeds of travelled_k|) where a cell's seeds share
one map, and the mean per-run Σ_k |travelled_k − shortest_k| where each seed draws its own
map (a ``{seed}`` scenario, as in Table 8). Lengths are in paper pixels. Runs that ended
in an error count in ``errors`` and in no other figure.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from khsim.sweep.folder import replacing
from khsim.sweep.grid import Run

BASELINE = "ipso-igsa"


def mann_whitney_p(a: Sequence[float], b: Sequence[float]) -> float:
    """Two-sided Mann–Whitney U p-value; NaN when it is undefined (as ``khsim paper``)."""
    from scipy.stats import mannwhitneyu

    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(x) < 2 or len(y) < 2 or (np.all(x == x[0]) and np.all(y == x[0])):
        return math.nan
    return float(mannwhitneyu(x, y, alternative="two-sided").pvalue)


def summarise(runs: list[Run], entries: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One aggregate per cell, in the sweep's order (cells with no finished run too)."""
    cells: dict[int, list[tuple[Run, dict[str, Any] | None]]] = {}
    for run in runs:
        cells.setdefault(run.cell, []).append((run, entries.get(run.key)))
    out = [_cell(members) for members in cells.values()]
    by_id = {_cell_id(c, with_algorithm=True): c for c in out}
    for c in out:
        base = by_id.get(_cell_id(c, with_algorithm=False))
        if base is None or base is c:
            c["p_steps"] = c["p_path_ratio"] = None
            continue
        c["p_steps"] = _none(mann_whitney_p(base["_steps"], c["_steps"]))
        c["p_path_ratio"] = _none(mann_whitney_p(base["_ratios"], c["_ratios"]))
    for c in out:
        del c["_steps"], c["_ratios"]
    return out


def _cell_id(c: dict[str, Any], with_algorithm: bool) -> str:
    parts = {k: c[k] for k in ("scenario", "variant", "params")}
    parts["algorithm"] = c["algorithm"] if with_algorithm else BASELINE
    return json.dumps(parts, sort_keys=True)


def _cell(members: list[tuple[Run, dict[str, Any] | None]]) -> dict[str, Any]:
    first = members[0][0]
    done = [(r, e) for r, e in members if e is not None and e.get("final", True)]
    ok = [(r, e) for r, e in done if not e["row"].get("error")]
    rows = [e["row"] for _, e in ok]
    steps = [r["steps"] for r in rows]
    ratios = [r["path_ratio"] for r in rows]
    return {
        "scenario": first.template,
        "algorithm": first.algorithm,
        "variant": first.variant,
        "params": dict(first.params),
        "runs": len(members),
        "finished": len(done),
        "errors": len(done) - len(ok),
        "success_rate": _mean([float(bool(r["success"])) for r in rows]),
        "collisions": int(sum(r["collisions"] for r in rows)),
        "mean_steps": _mean(steps),
        "std_steps": _std(steps),
        "mean_path_ratio": _mean(ratios),
        "std_path_ratio": _std(ratios),
        "max_path_ratio": round(float(max(ratios)), 6) if ratios else None,
        "n": len(rows),
        "ci95_steps": _ci95(steps),
        "ci95_path_ratio": _ci95(ratios),
        "attpd": _attpd(first, ok),
        "mean_turns": _mean([r["turns"] for r in rows]),
        "mean_auttd": _mean([r["auttd"] for r in rows]),
        "mean_plan_seconds": _mean([r["plan_seconds"] for r in rows]),
        "_steps": steps,
        "_ratios": ratios,
    }


def _attpd(first: Run, ok: list[tuple[Run, dict[str, Any]]]) -> float | None:
    if not ok:
        return None
    if "{seed}" in first.template:  # a map per seed: mean per-run deviation (Table 8)
        return _mean([e["row"]["attpd"] for _, e in ok])
    lengths = np.array([e["extra"]["path_px"] for _, e in ok], dtype=float)
    shortest = np.array(ok[0][1]["extra"]["shortest_px"], dtype=float)
    return round(float(np.abs(shortest - lengths.mean(axis=0)).sum()), 6)


def _mean(x: Sequence[float]) -> float | None:
    return round(float(np.mean(x)), 6) if len(x) else None


def _std(x: Sequence[float]) -> float | None:
    return round(float(np.std(x)), 6) if len(x) else None


def _ci95(x: Sequence[float]) -> float | None:
    from khsim.sweep.figures import ci95

    return round(ci95(list(x)), 6) if len(x) else None


def _none(p: float) -> float | None:
    return None if not math.isfinite(p) else p


# ----------------------------------------------------------------- files
def write_summary(path: Path, name: str, cells: list[dict[str, Any]], totals: dict) -> None:
    data = {"sweep": name, **totals, "cells": cells}
    with replacing(path) as fh:
        fh.write(json.dumps(data, indent=2, sort_keys=True) + "\n")


def render_markdown(
    name: str,
    cells: list[dict[str, Any]],
    totals: dict,
    failures: list[dict],
    command: str,
    figures: Sequence[Path] = (),
) -> str:
    keys = list(dict.fromkeys(k for c in cells for k in c["params"]))
    lines = [f"# khsim sweep: {name}", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += [
        f"{totals['finished']} of {totals['runs']} runs finished, {totals['errors']} with an "
        "error. Mean ± std over seeds; p = two-sided Mann–Whitney U against IPSO–IGSA with "
        "the same other values; lengths in paper pixels (mm ÷ 35/6); ATTPD as in `khsim "
        "paper` (per-run mean where every seed draws its own map).",
        "",
    ]
    head = ["scenario", "algorithm", "variant", *keys, "runs", "errors", "success", "n"]
    head += ["collisions", "steps", "steps 95 % CI", "p(steps)", "path / shortest"]
    head += ["ratio 95 % CI", "max ratio", "p(ratio)", "ATTPD", "AUTTD", "turns"]
    head += ["plan s"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in cells:
        cells_ = [c["scenario"], c["algorithm"], c["variant"]]
        cells_ += [_text(c["params"].get(k, "–")) for k in keys]
        cells_ += [f"{c['finished']}/{c['runs']}", str(c["errors"])]
        cells_ += [_pct(c["success_rate"]), str(c["n"]), str(c["collisions"])]
        cells_ += [_ms(c["mean_steps"], c["std_steps"]), _ci(c["mean_steps"], c["ci95_steps"])]
        cells_ += [_p(c["p_steps"]), _ms(c["mean_path_ratio"], c["std_path_ratio"], 3)]
        cells_ += [_ci(c["mean_path_ratio"], c["ci95_path_ratio"], 3), _f(c["max_path_ratio"], 3)]
        cells_ += [_p(c["p_path_ratio"])]
        cells_ += [_f(c["attpd"]), _f(c["mean_auttd"]), _f(c["mean_turns"])]
        cells_ += [_f(c["mean_plan_seconds"])]
        lines.append("| " + " | ".join(cells_) + " |")
    if figures:
        lines += ["", "## Figures", ""]
        lines += [
            "Means with their 95 % interval (Student t) per cell and per robot count; "
            "the paper's published IPSO–IGSA steps as ×. PNG here, PDF and SVG beside.",
            "",
        ]
        lines += [f"![{p.stem}]({p.name})" for p in figures]
    if failures:
        lines += ["", f"## Runs with an error ({len(failures)})", ""]
        for row in failures[:50]:
            lines.append(
                f"- {row['scenario']} {row['algorithm']} {row['variant']} seed {row['seed']}: "
                f"{row['error']}"
            )
        if len(failures) > 50:
            lines.append(f"- ... and {len(failures) - 50} more (see results.csv)")
    return "\n".join(lines) + "\n"


def _text(v: Any) -> str:
    return json.dumps(v) if isinstance(v, list) else str(v)


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.0f} %"


def _f(x: float | None, digits: int = 2) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _ms(m: float | None, s: float | None, digits: int = 2) -> str:
    return "–" if m is None else f"{m:.{digits}f} ± {s:.{digits}f}"


def _ci(m: float | None, h: float | None, digits: int = 2) -> str:
    return "–" if m is None or h is None else f"{m - h:.{digits}f}–{m + h:.{digits}f}"


def _p(p: float | None) -> str:
    return "–" if p is None else (f"{p:.3f}" if p >= 0.001 else "<0.001")
