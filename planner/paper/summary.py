"""``khsim paper``'s summary.json from the result rows, and the groupings of rows (by
variant and algorithm, by robot count) that the report and the figures share."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from planner.names import PAPER_ALGORITHMS, Experiment, Variant


def by_config(rows, experiment):
    g = defaultdict(list)
    for r in rows:
        if r["experiment"] == experiment:
            g[(r["variant"], r["algorithm"])].append(r)
    return g


def attpd_of(runs) -> float:
    lengths = np.array([r["path_px"] for r in runs], dtype=float)
    shortest = np.array(runs[0]["shortest_px"], dtype=float)
    return float(np.abs(shortest - lengths.mean(axis=0)).sum())


def summarise(rows) -> dict:
    """``summary[variant][algorithm]`` on paper-table1 (the keys the issue names)."""
    g = by_config(rows, Experiment.TABLE1)
    out: dict = {}
    for v in Variant:
        out[v] = {}
        for a in PAPER_ALGORITHMS:
            runs = g.get((v, a), [])
            if not runs:
                continue
            out[v][a] = {
                "runs": len(runs),
                "success_rate": float(np.mean([r["success"] for r in runs])),
                "collisions": int(sum(r["collisions"] for r in runs)),
                "mean_steps": float(np.mean([r["steps"] for r in runs])),
                "std_steps": float(np.std([r["steps"] for r in runs])),
                "mean_path_ratio": float(np.mean([r["mean_path_ratio"] for r in runs])),
                "attpd": attpd_of(runs),
                "mean_turns": float(np.mean([r["mean_turns"] for r in runs])),
                "min_separation_px": float(min(r["min_separation_px"] for r in runs)),
                "mean_plan_seconds": float(np.mean([r["plan_seconds"] for r in runs])),
                "yields": int(sum(r["yields"] for r in runs)),
                "subgoals": int(sum(r["subgoals"] for r in runs)),
            }
    return out


def by_robot_count(rows, experiment=Experiment.ROBOTS):
    g = defaultdict(list)
    for r in rows:
        if r["experiment"] == experiment:
            g[(r["n_robots"], r["variant"], r["algorithm"])].append(r)
    return g
