"""The paper's experiments as independent, seeded jobs, run in parallel processes.

Three experiments (see ``khsim paper``):

* ``table1``: the paper's map (``paper-table1``, 6 robots), every variant × algorithm ×
  seed: Tables 3, 4, 5, Fig. 14 (UTTD per step), Fig. 15 (turns), ``summary.json``.
* ``robots``: the same map with 1–10 robots (Fig. 13, Table 6). Robots 1–6 are the
  scenario's; robots 7–10 get start/goal pairs drawn once with a fixed seed
  (:data:`EXTRA_SEED`) in the free space, apart from every other start and goal.
* ``clutter``: the Table 8 grid on :func:`khsim.sim.clutter.random_clutter` maps
  (10/20/30 obstacles × 5–25 robots), IPSO–IGSA only (Table 8 reports only it).

Units: robots are Khepera II sized (r = 35 mm) and step one body diameter (70 mm) per
planning step. The paper's robots are 6 px with steps of ~12 px (its paths of 130–275 px
take 11–31 steps), so at the map's scale of 35/6 mm/px ours *are* the paper's robots; all
lengths in results are reported in paper pixels (mm ÷ 35/6) to sit beside its numbers.
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, replace

import numpy as np

from khsim.base.body import BODY_RADIUS_MM
from khsim.sim.scenario import RobotSpec, Scenario, load_scenario
from planner.deadlock import EventKind
from planner.names import (
    MAX_STEPS,
    PAPER_ALGORITHMS,
    Algorithm,
    Coordination,
    Experiment,
    Variant,
)
from planner.paper.metrics import run_metrics, shortest_paths
from planner.step_planner import PlannerConfig, PlanningWorld, StepPlanner

PX_MM = BODY_RADIUS_MM / 6.0  # one paper pixel in mm (the paper's 6 px robot is a Khepera II)
STEP_MM = 2.0 * BODY_RADIUS_MM  # one body diameter per planning step (≈ 12 px)
EXTRA_SEED = 2016
TABLE8_GRID = tuple((o, r) for r in (5, 10, 15, 20, 25) for o in (10, 20, 30))

FIELDS = [
    "experiment",
    "scenario",
    "n_obstacles",
    "n_robots",
    "variant",
    "algorithm",
    "seed",
    "success",
    "steps",
    "collisions",
    "min_separation_px",
    "min_clearance_px",
    "mean_path_ratio",
    "mean_turns",
    "total_turns",
    "auttd_px",
    "yields",
    "subgoals",
    "plan_seconds",
    "path_px",
    "shortest_px",
    "shortest_lower_px",
    "arrival_step",
    "turns",
    "uttd_px",
]


@dataclass(frozen=True)
class Job:
    experiment: Experiment
    variant: Variant
    algorithm: Algorithm
    seed: int
    n_robots: int = 6
    n_obstacles: int = 7
    scenario: str = "paper-table1"


# ----------------------------------------------------------------- scenarios
_CACHE: dict[str, tuple[Scenario, PlanningWorld, object]] = {}


def paper_map_with(n_robots: int) -> Scenario:
    """``paper-table1`` with its first ``n_robots`` robots, extended past 6 by seeded
    random start/goal pairs (same rules as the file's: clear of obstacles and walls, apart
    from every other start and goal)."""
    base = load_scenario("paper-table1")
    robots = list(base.robots[:n_robots])
    if n_robots > len(robots):
        robots += list(_extra_robots(base, n_robots - len(robots)))
    return replace(base, robots=tuple(robots), name=f"paper-table1-{n_robots}r")


# Draws of a start/goal pair before giving up: a table that holds no more robots would
# otherwise be drawn on forever (the paper's 10 robots take a few hundred).
MAX_EXTRA_DRAWS = 20_000


def _extra_robots(base: Scenario, count: int) -> Iterator[RobotSpec]:
    from planner.visibility import VisibilityGraph

    rng = np.random.default_rng(EXTRA_SEED)
    clear = VisibilityGraph.for_scenario(base, 16 * PX_MM, quad_segs=2, outer=True)
    taken = [np.array(r.start[:2]) for r in base.robots] + [np.array(r.goal) for r in base.robots]
    apart = 40 * PX_MM
    made = 0
    for _ in range(MAX_EXTRA_DRAWS):
        if made == count:
            return
        pair = rng.uniform([0, 0], [base.width, base.height], size=(2, 2))
        if not clear.in_free(pair).all():
            continue
        if np.linalg.norm(pair[0] - pair[1]) < 100 * PX_MM:
            continue
        if any(np.linalg.norm(p - t) < apart for p in pair for t in taken):
            continue
        taken += [pair[0], pair[1]]
        made += 1
        d = pair[1] - pair[0]
        heading = float(np.degrees(np.arctan2(d[1], d[0])))
        yield RobotSpec((float(pair[0, 0]), float(pair[0, 1]), heading), tuple(map(float, pair[1])))
    if made < count:
        raise ValueError(
            f"only {made} of {count} more robots fit on {base.name!r}: no clear start/goal "
            f"pair in {MAX_EXTRA_DRAWS} random draws"
        )


def _scenario(job: Job) -> tuple[Scenario, PlanningWorld, object]:
    key = f"{job.experiment}:{job.n_obstacles}:{job.n_robots}:{job.scenario}"
    if job.experiment == Experiment.CLUTTER:
        key += f":{job.seed}"
    if key not in _CACHE:
        if job.experiment == Experiment.CLUTTER:
            from khsim.sim.clutter import random_clutter

            sc = random_clutter(job.n_obstacles, job.n_robots, job.seed)
        elif job.experiment == Experiment.ROBOTS:
            sc = paper_map_with(job.n_robots)
        else:
            sc = load_scenario(job.scenario)
        world = PlanningWorld(sc, BODY_RADIUS_MM)
        if len(_CACHE) > 64:
            _CACHE.clear()
        _CACHE[key] = (sc, world, shortest_paths(sc, BODY_RADIUS_MM))
    return _CACHE[key]


# ----------------------------------------------------------------- one job
def run_job(job: Job) -> dict:
    """Plan one run and measure it; returns one CSV row (lengths in paper px)."""
    sc, world, sp = _scenario(job)
    cfg = PlannerConfig(
        algorithm=job.algorithm,
        variant=job.variant,
        radius=BODY_RADIUS_MM,
        step=STEP_MM,
        max_steps=MAX_STEPS,
        # the harness compares the optimisers, which choose the moves under the rules only
        # (spacetime plans them itself): every variant runs with the rules
        coordination=Coordination.RULES,
    )
    planner = StepPlanner(sc, cfg, rng=np.random.default_rng(job.seed), world=world)
    t0 = time.perf_counter()
    result = planner.run()
    seconds = time.perf_counter() - t0
    m = run_metrics(result, sc)
    px = 1.0 / PX_MM
    ratio = m.path_length / np.where(sp.upper > 0, sp.upper, 1.0)
    ratio = np.where(sp.upper > 0, ratio, 1.0)
    kinds = [e.kind for e in result.events]
    return {
        "experiment": job.experiment,
        "scenario": sc.name,
        "n_obstacles": len(sc.obstacles),
        "n_robots": len(m.path_length),
        "variant": job.variant,
        "algorithm": job.algorithm,
        "seed": job.seed,
        "success": int(m.success),
        "steps": m.steps,
        "collisions": m.collisions,
        "min_separation_px": _num(m.min_separation * px),
        "min_clearance_px": _num(m.min_clearance * px),
        "mean_path_ratio": _num(float(ratio.mean())),
        "mean_turns": _num(float(m.turns.mean())),
        "total_turns": int(m.turns.sum()),
        "auttd_px": _num(m.auttd * px),
        "yields": kinds.count(EventKind.YIELD),
        "subgoals": kinds.count(EventKind.SUBGOAL),
        "plan_seconds": _num(seconds),
        "path_px": json.dumps([round(float(x) * px, 3) for x in m.path_length]),
        "shortest_px": json.dumps([round(float(x) * px, 3) for x in sp.upper]),
        "shortest_lower_px": json.dumps([round(float(x) * px, 3) for x in sp.lower]),
        "arrival_step": json.dumps([int(x) for x in m.arrival_step]),
        "turns": json.dumps([int(x) for x in m.turns]),
        "uttd_px": json.dumps([round(float(x) * px, 2) for x in m.uttd]),
    }


def _num(x: float) -> float | str:
    return round(float(x), 6) if np.isfinite(x) else str(x)


# ----------------------------------------------------------------- job lists
def table1_jobs(runs: int) -> list[Job]:
    return [
        Job(Experiment.TABLE1, v, a, s)
        for v in Variant
        for a in PAPER_ALGORITHMS
        for s in range(runs)
    ]


def robots_jobs(runs: int, counts: Iterable[int] = range(1, 11)) -> list[Job]:
    return [
        Job(Experiment.ROBOTS, v, a, s, n_robots=n)
        for n in counts
        for v in Variant
        for a in PAPER_ALGORITHMS
        for s in range(runs)
    ]


def clutter_jobs(runs: int, grid: Iterable[tuple[int, int]] = TABLE8_GRID) -> list[Job]:
    return [
        Job(
            Experiment.CLUTTER,
            v,
            Algorithm.IPSO_IGSA,
            s,
            n_robots=r,
            n_obstacles=o,
            scenario="clutter",
        )
        for o, r in grid
        for v in Variant
        for s in range(runs)
    ]


def run_jobs(
    jobs: list[Job],
    out_csv: str,
    workers: int = 1,
    progress: bool = True,
    cluster: str | None = None,
) -> list[dict]:
    """Run ``jobs`` over ``workers`` processes, or on a Dask ``cluster`` (``local[:N]`` or
    ``tcp://HOST:PORT``; the backends of ``khsim sweep``), appending each finished row to
    ``out_csv`` at once (an interrupted run keeps every finished row)."""
    from tqdm import tqdm

    from khsim.parallel.backends import open_backend

    rows: list[dict] = []
    new = not os.path.exists(out_csv) or os.path.getsize(out_csv) == 0
    with open(out_csv, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=FIELDS)
        if new:
            writer.writeheader()
        bar = tqdm(total=len(jobs), disable=not progress, unit="run", desc="khsim paper")
        with open_backend(cluster, workers) as backend:
            for done in backend.run(run_job, jobs):
                row = done.result()
                rows.append(row)
                writer.writerow(row)
                fh.flush()
                bar.update()
        bar.close()
    return rows


def read_rows(path: str) -> list[dict]:
    """Rows of a ``results.csv`` with numbers and lists decoded."""
    out = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            out.append(decode_row(row))
    return out


def decode_row(row: dict) -> dict:
    r = dict(row)
    for k in ("n_obstacles", "n_robots", "seed", "success", "steps", "collisions"):
        r[k] = int(r[k])
    for k in ("total_turns", "yields", "subgoals"):
        r[k] = int(r[k])
    for k in (
        "min_separation_px",
        "min_clearance_px",
        "mean_path_ratio",
        "mean_turns",
        "auttd_px",
        "plan_seconds",
    ):
        r[k] = float(r[k])
    for k in ("path_px", "shortest_px", "shortest_lower_px", "arrival_step", "turns", "uttd_px"):
        if isinstance(r[k], str):
            r[k] = json.loads(r[k])
    return r


def job_key(job: Job) -> tuple:
    return tuple(asdict(job).values())
