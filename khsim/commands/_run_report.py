"""How a planned run shows on the terminal (``drive``, ``run --planner``, ``demo``): one
line (or JSON object) per planning step, then a summary."""

from __future__ import annotations

import json
import math
import sys
from typing import Any


class StepPrinter:
    """The executive's ``on_step``: one short line (or JSON object) per planning step."""

    def __init__(self, as_json: bool) -> None:
        self.as_json = as_json

    def __call__(self, step: int, positions: Any, waypoints: Any, info: dict[str, Any]) -> None:
        at_goal = [bool(b) for b in info["at_goal"]]
        if self.as_json:
            rec = {
                "event": "step",
                "step": step,
                "positions": [[round(float(v), 2) for v in p] for p in info["arrived"]],
                "waypoints": [[round(float(v), 2) for v in w] for w in waypoints],
                "at_goal": at_goal,
            }
            if "best_fitness" in info:
                rec["best_fitness"] = [_num(v) for v in info["best_fitness"]]
            print(json.dumps(rec), flush=True)
            return
        line = f"step {step:3d}: {sum(at_goal)}/{len(at_goal)} at goal"
        stops = sum(info.get("safety_stops", []))
        if stops:
            line += f", {stops} safety stops so far"
        print(line, flush=True)


def print_summary(summary: dict[str, Any], as_json: bool, header: str = "") -> None:
    """The run's final summary, as text or as one JSON object."""
    if as_json:
        print(json.dumps({"event": "summary", **summary}), flush=True)
        return
    out = sys.stdout
    verdict = "all robots at their goals" if summary["success"] else "NOT all robots at goals"
    if summary.get("stalled"):
        verdict += " (stalled: nothing moved for many steps)"
    if summary.get("interrupted"):
        verdict = "interrupted: all robots stopped"
    print(f"{header}: {summary['steps']} steps, {verdict}", file=out)
    for i, (err, length, stops) in enumerate(
        zip(
            summary["goal_errors_mm"],
            summary["path_lengths_mm"],
            summary["safety_stops"],
            strict=True,
        )
    ):
        err_txt = "no goal" if err is None else f"goal error {err:6.1f} mm"
        held = summary.get("withheld_drives", [0] * (i + 1))[i]
        held_txt = f" ({held} drives withheld)" if held else ""
        print(
            f"  robot {i}: {err_txt}, path {length:7.1f} mm, {stops} safety stops{held_txt}",
            file=out,
        )
    sep = summary["min_separation_mm"]
    sep_txt = "n/a" if sep is None else f"{sep:.1f} mm"
    print(
        f"  odometry: min separation {sep_txt}, {summary['collisions']} collisions; "
        f"{summary['exchanges']} exchanges "
        f"({', '.join(f'{k} {v}' for k, v in summary['exchanges_by_command'].items())}), "
        f"line time {summary['line_time_s']:.2f} s",
        file=out,
    )
    for key, value in summary.items():
        if key.startswith("true_"):
            print(f"  {key[5:].replace('_', ' ')} (simulator): {value}", file=out)
        elif key in ("odometry_errors_mm", "sim_time_s"):
            print(f"  {key.replace('_', ' ')}: {value}", file=out)
    out.flush()


def _num(v: Any) -> float | None:
    f = float(v)
    return round(f, 4) if math.isfinite(f) else None


EXIT_NOT_ALL_AT_GOAL = 1
EXIT_LINK_LOST = 3
EXIT_INTERRUPTED = 130


def exit_status(result: Any) -> int:
    """0 all robots at their goals; 1 not all (steps ran out, stalled); 3 a link was lost
    or stopped answering (the others were sent ``D,0,0``); 130 interrupted."""
    if result.interrupted:
        return EXIT_INTERRUPTED
    if result.link_lost is not None:
        print(
            f"khsim: error: {result.link_lost.describe()}; the other robots were sent D,0,0",
            file=sys.stderr,
        )
        return EXIT_LINK_LOST
    return 0 if result.success else EXIT_NOT_ALL_AT_GOAL
