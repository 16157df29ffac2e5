"""How a planned run shows on the terminal (``drive``, ``run --planner``, ``demo``): one
line (or JSON object) per planning step, then a summary."""

from __future__ import annotations

import json
import math
import sys
from typing import Any

from firmware_emu.decisions import COMMAND_NAMES
from khsim.cli.commands._words import plural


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
    """The run's final summary, as text or as one JSON object: the same fields either way,
    in one style (``name: value``), the odometry's view and the simulator's side by side."""
    if as_json:
        print(json.dumps({"event": "summary", **summary}), flush=True)
        return
    lines = [f"{header}: {plural(summary['steps'], 'planning step')}, {_verdict(summary)}"]
    lines += _robot_lines(summary)
    lines += _fleet_lines(summary)
    print("\n".join(lines), flush=True)


def _verdict(summary: dict[str, Any]) -> str:
    if summary.get("interrupted"):
        return "interrupted: all robots stopped"
    verdict = "all robots at their goals" if summary["success"] else "NOT all robots at goals"
    if summary.get("stalled"):
        verdict += " (stalled: nothing moved for many steps)"
    return verdict


def _robot_lines(summary: dict[str, Any]) -> list[str]:
    """One line a robot: goal error (odometry, and the simulator's where known), path."""
    n = len(summary["path_lengths_mm"])
    truth = summary.get("true_goal_errors_mm", [None] * n)
    odo_err = summary.get("odometry_errors_mm", [None] * n)
    withheld = summary.get("withheld_drives", [0] * n)
    held = summary.get("held_drives", [0] * n)
    lines = []
    for i in range(n):
        err = summary["goal_errors_mm"][i]
        text = "no goal" if err is None else f"goal error {err:.1f} mm"
        if err is not None and truth[i] is not None:
            text += f" (simulator {truth[i]:.1f} mm)"
        text += f", path {summary['path_lengths_mm'][i]:.1f} mm"
        text += f", {plural(summary['safety_stops'][i], 'safety stop')}"
        if withheld[i]:
            text += f", {plural(withheld[i], 'drive')} withheld"
        if held[i]:
            text += f", {plural(held[i], 'drive')} held for a stopped teammate"
        if odo_err[i] is not None:
            text += f", odometry off by {odo_err[i]:.1f} mm"
        lines.append(f"  robot {i}: {text}")
    return lines


def _fleet_lines(summary: dict[str, Any]) -> list[str]:
    sep = _mm(summary["min_separation_mm"]) + " by odometry"
    if "true_min_separation_mm" in summary:
        sep += f", {_mm(summary['true_min_separation_mm'])} in the simulator"
    collide = f"{plural(summary['collisions'], 'collision')} by odometry"
    if "true_robot_contacts" in summary:
        collide += (
            f"; in the simulator {plural(summary['true_robot_contacts'], 'robot contact')}, "
            f"{plural(summary['true_obstacle_contacts'], 'obstacle contact')}, "
            f"min clearance to obstacles {_mm(summary['true_min_clearance_mm'])}"
        )
    counts = ", ".join(
        f"{k} {COMMAND_NAMES.get(k, '?')} {v}" for k, v in summary["exchanges_by_command"].items()
    )
    lines = [
        f"  min separation: {sep}",
        f"  collisions: {collide}",
        f"  serial exchanges: {summary['exchanges']} ({counts})",
        f"  line time: {summary['line_time_s']:.2f} s (the wire time of every exchange)",
    ]
    if "sim_time_s" in summary:
        lines.append(f"  simulated time: {summary['sim_time_s']:.2f} s")
    return lines


def _mm(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f} mm"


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
