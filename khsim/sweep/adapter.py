"""One sweep run, planning-only or hardware-in-the-loop: the only sweep module that calls
into ``planner`` (keep it that way: the planner's layout may change, this file absorbs it).

A run is a pure function of its payload (cell and seed, see :mod:`khsim.sweep.grid`):

* ``plan``: :class:`planner.step_planner.StepPlanner` with ``khsim paper``'s settings (a
  Khepera II, one body diameter per step, at most 400 steps), measured with
  :func:`planner.paper.metrics.run_metrics`, exactly as ``khsim paper`` measures its runs;
* ``hil``: the world, the firmware emulators and the HIL executive in one process, as
  ``khsim run SCENARIO --planner ALGO`` does (virtual clock, in-process links or ptys),
  optionally recorded to MCAP (and video). The world and the links are created here, in
  the worker, and closed before the run returns.

Lengths in the metrics are in paper pixels (mm ÷ 35/6), as in ``khsim paper``.
Per process, scenarios, planning worlds and shortest paths are cached (deterministic
preprocessing; the cache changes no result).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from khsim.base.pacing import DEFAULT_BAUD
from planner.names import MAX_STEPS, Variant

if TYPE_CHECKING:
    from khsim.sim.scenario import Scenario
    from planner.step_planner import PlannerConfig

MODES = ("plan", "hil")
VARIANTS = tuple(sorted(v.value for v in Variant))  # in the order sweep errors list them


@dataclass(frozen=True)
class Parameter:
    """A ``[grid]`` key: where it goes and what values it takes."""

    name: str
    target: str  # "optimizer", "planner", "fitness", "executive", "run"
    field: str  # the dataclass field it sets (or the run option)
    kind: str  # "int", "float", "bool", "ints:N", "floats:N", "choice"
    modes: tuple[str, ...] = MODES  # its range: khsim.sweep.limits.value_range(name)
    choices: tuple[str, ...] = ()  # a "choice" key's names


def transports() -> tuple[str, ...]:
    """Transports a ``hil`` sweep may name: those of a run in one process."""
    from khsim.integration.planned_run import RUN_TRANSPORTS

    return RUN_TRANSPORTS


def algorithms() -> tuple[str, ...]:
    """Optimisers a sweep may name, and the ``orca`` baseline."""
    from planner.names import OPTIMISERS, Algorithm

    return (*(str(a) for a in OPTIMISERS), str(Algorithm.ORCA))


_ALIASES = {"n_particles": "particles"}
_NOT_GRID = {
    "optimizer": {"kind"},
    "planner": {"algorithm", "variant", "optimizer", "fitness"},
    "fitness": set(),
    "executive": {"clock", "baud", "max_steps"},
}
_OPTIONAL_KINDS = {"goal_tol": "float", "gsa_frame": "float", "drive_speed": "int"}


@functools.cache
def parameters() -> dict[str, Parameter]:
    """Every ``[grid]`` key, by name (do not modify the dict)."""
    from planner.fitness import FitnessParams
    from planner.hil.executive import ExecutiveConfig
    from planner.names import Coordination
    from planner.optimizers import Params
    from planner.step_planner import PlannerConfig

    optional_choices = {"coordination": Coordination}  # None by default: the variant's
    out: dict[str, Parameter] = {}
    sources = (
        ("optimizer", Params, MODES),
        ("planner", PlannerConfig, MODES),
        ("fitness", FitnessParams, MODES),
        ("executive", ExecutiveConfig, ("hil",)),
    )
    for target, cls, modes in sources:
        for f in dataclasses.fields(cls):
            if f.name in _NOT_GRID[target]:
                continue
            name = _ALIASES.get(f.name, f.name)
            default = _default(f)
            enum = optional_choices.get(f.name) if target == "planner" else None
            kind = "choice" if enum else _OPTIONAL_KINDS.get(f.name) or _kind_of(default)
            choices = tuple(m.value for m in (enum or type(default))) if kind == "choice" else ()
            out[name] = Parameter(name, target, f.name, kind, modes, choices)
    out["robots"] = Parameter("robots", "run", "robots", "int", MODES)
    out["margin_mm"] = Parameter("margin_mm", "run", "margin_mm", "float", ("hil",))
    out["baud"] = Parameter("baud", "run", "baud", "int", ("hil",))
    return out


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    return f.default_factory()  # type: ignore[misc]


def _kind_of(value: Any) -> str:
    if isinstance(value, StrEnum):
        return "choice"
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float"
    if isinstance(value, tuple):
        inner = "ints" if all(isinstance(v, int) for v in value) else "floats"
        return f"{inner}:{len(value)}"
    raise TypeError(f"no grid kind for {value!r}")


# ----------------------------------------------------------------- scenarios
_SCENARIOS: dict[tuple, Any] = {}
_WORLDS: dict[tuple, Any] = {}
_SHORTEST: dict[tuple, Any] = {}


def load_scenario_source(source: dict[str, Any]) -> Scenario:
    """The scenario of a payload: ``{"name": builtin}`` or ``{"label", "text"}`` (TOML)."""
    from khsim.base.errors import ScenarioError
    from khsim.sim.scenario import load_scenario, parse_scenario, toml_guard

    if source.get("text") is None:
        return load_scenario(source["name"])
    label = source["label"]
    text = source["text"]  # robot profiles: relative to the scenario file's folder
    try:
        raw = toml_guard.loads(text)
    except toml_guard.TomlProblem as err:
        raise ScenarioError(label, err.where, err.reason) from None
    return parse_scenario(raw, label, Path(label).stem, text, Path(label).parent)


def _scenario(payload: dict[str, Any]) -> tuple[tuple, Scenario]:
    source = payload["scenario"]
    robots = payload["params"].get("robots")
    key = (source.get("name"), source.get("label"), source.get("text"), robots)
    if key not in _SCENARIOS:
        if len(_SCENARIOS) > 64:
            _SCENARIOS.clear()
            _WORLDS.clear()
            _SHORTEST.clear()
        sc = load_scenario_source(source)
        if robots is not None:
            sc = with_robots(sc, int(robots))
        _SCENARIOS[key] = sc
    return key, _SCENARIOS[key]


def with_robots(scenario: Scenario, count: int) -> Scenario:
    """``scenario`` with its first ``count`` robots; past its own, seeded random start/goal
    pairs in the free space (``khsim paper``'s 1-10 robots sweep, the same draws)."""
    from planner.paper.experiments import _extra_robots

    robots = list(scenario.robots[:count])
    if count > len(robots):
        robots += list(_extra_robots(scenario, count - len(robots)))
    return dataclasses.replace(scenario, robots=tuple(robots))


def _world(key: tuple, sc: Scenario, radius: float, quad_segs: int) -> Any:
    from planner.step_planner import PlanningWorld

    wkey = (key, radius, quad_segs)
    if wkey not in _WORLDS:
        _WORLDS[wkey] = PlanningWorld(sc, radius, quad_segs)
    return _WORLDS[wkey]


def _shortest(key: tuple, sc: Scenario) -> Any:
    from khsim.base.body import BODY_RADIUS_MM
    from planner.paper.metrics import shortest_paths

    if key not in _SHORTEST:
        _SHORTEST[key] = shortest_paths(sc, BODY_RADIUS_MM)
    return _SHORTEST[key]


# ----------------------------------------------------------------- configuration
def _split(params: dict[str, Any]) -> dict[str, dict[str, Any]]:
    table = parameters()
    out: dict[str, dict[str, Any]] = {
        "optimizer": {},
        "planner": {},
        "fitness": {},
        "executive": {},
        "run": {},
    }
    for name, value in params.items():
        p = table[name]
        out[p.target][p.field] = tuple(value) if isinstance(value, list) else value
    return out


def planner_config(payload: dict[str, Any], radius: float, **defaults: Any) -> PlannerConfig:
    """The :class:`PlannerConfig` of a run: ``defaults`` overridden by the grid."""
    from planner.fitness import FitnessParams
    from planner.optimizers import params_for
    from planner.step_planner import PlannerConfig

    parts = _split(payload["params"])
    options = {**defaults, **parts["planner"]}
    options.setdefault("radius", radius)
    return PlannerConfig(
        algorithm=payload["algorithm"],
        variant=payload["variant"],
        optimizer=params_for(payload["algorithm"], **parts["optimizer"]),
        fitness=FitnessParams(**parts["fitness"]),
        **options,
    )


# ----------------------------------------------------------------- one run
def run(payload: dict[str, Any]) -> dict[str, Any]:
    """Metrics of one run (see the module docstring); raises on a failing run."""
    key, sc = _scenario(payload)
    if payload["mode"] == "plan":
        return _plan(payload, key, sc)
    return _hil(payload, key, sc)


def _plan(payload: dict[str, Any], key: tuple, sc: Scenario) -> dict[str, Any]:
    import time

    from khsim.base.body import BODY_RADIUS_MM
    from planner.paper.experiments import STEP_MM
    from planner.paper.metrics import run_metrics
    from planner.step_planner import StepPlanner

    if payload["algorithm"] == "orca":
        return _orca(payload, key, sc)
    cfg = planner_config(payload, BODY_RADIUS_MM, step=STEP_MM, max_steps=MAX_STEPS)
    world = _world(key, sc, cfg.radius, cfg.plan_quad_segs)
    planner = StepPlanner(sc, cfg, rng=np.random.default_rng(payload["seed"]), world=world)
    t0 = time.perf_counter()
    result = planner.run()
    seconds = time.perf_counter() - t0
    m = run_metrics(result, sc)
    return _measures(
        key,
        sc,
        success=bool(m.success),
        collisions=int(m.collisions),
        steps=int(m.steps),
        path_mm=m.path_length,
        turns=m.turns,
        auttd_mm=m.auttd,
        plan_seconds=seconds,
    )


def _orca(payload: dict[str, Any], key: tuple, sc: Scenario) -> dict[str, Any]:
    """An ORCA run (planner.orca), measured as the step planner's runs; grid values
    other than ``step``, ``radius`` and ``goal_tol`` do not apply to it."""
    import time

    from khsim.base.body import BODY_RADIUS_MM
    from planner.orca import OrcaConfig, as_plan_result, run_orca
    from planner.paper.experiments import STEP_MM
    from planner.paper.metrics import run_metrics, turns

    if payload["mode"] != "plan":
        raise ValueError("orca runs in plan mode only")
    opts = _split(payload["params"])["planner"]
    cfg = OrcaConfig(
        radius=float(opts.get("radius", BODY_RADIUS_MM)),
        step=float(opts.get("step", STEP_MM)),
        goal_tol=opts.get("goal_tol"),
        max_time=float(opts.get("max_steps", MAX_STEPS)),
    )
    world = _world(key, sc, cfg.radius, 3)
    t0 = time.perf_counter()
    run_ = run_orca(sc, payload["variant"], payload["seed"], cfg, world=world)
    seconds = time.perf_counter() - t0
    m = run_metrics(as_plan_result(run_, cfg), sc)
    per_step = run_.trajectory[:: max(1, round(1.0 / cfg.dt))]  # turns between 1 s samples
    return _measures(
        key,
        sc,
        success=bool(run_.success),
        collisions=int(m.collisions),
        steps=int(run_.steps),
        path_mm=m.path_length,
        turns=turns(per_step),
        auttd_mm=m.auttd,
        plan_seconds=seconds,
    )


def _measures(key: tuple, sc: Scenario, **m: Any) -> dict[str, Any]:
    """The results columns of a run (lengths in paper px) and its per-robot extras."""
    from planner.paper.experiments import PX_MM

    sp = _shortest(key, sc)
    path = np.asarray(m["path_mm"], dtype=float)
    ratio = np.where(sp.upper > 0, path / np.where(sp.upper > 0, sp.upper, 1.0), 1.0)
    px = 1.0 / PX_MM
    return {
        "success": m["success"],
        "collisions": m["collisions"],
        "steps": m["steps"],
        "path_ratio": _num(float(ratio.mean())),
        "attpd": _num(float(np.abs(path - sp.upper).sum()) * px),
        "auttd": _num(float(m["auttd_mm"]) * px),
        "turns": _num(float(np.mean(m["turns"]))),
        "plan_seconds": _num(m["plan_seconds"]),
        "extra": {
            "path_px": [round(float(x) * px, 3) for x in path],
            "shortest_px": [round(float(x) * px, 3) for x in sp.upper],
        },
    }


def _num(x: float) -> float:
    return round(float(x), 6) if math.isfinite(x) else float(x)


class _TimedPlanner:
    """A step planner that adds up the time spent choosing waypoints."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.seconds = 0.0

    def next_waypoints(self, positions: Any) -> Any:
        import time

        t0 = time.perf_counter()
        try:
            return self.inner.next_waypoints(positions)
        finally:
            self.seconds += time.perf_counter() - t0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def _hil(payload: dict[str, Any], key: tuple, sc: Scenario) -> dict[str, Any]:
    from khsim.base.body import BODY_RADIUS_MM
    from khsim.integration.planned_run import run_planned
    from planner.hil.executive import ExecutiveConfig
    from planner.hil.factory import GOAL_TOLERANCE_MM, PLANNING_MARGIN_MM, StepPlannerAdapter
    from planner.paper.metrics import path_lengths, turns, uttd
    from planner.step_planner import StepPlanner

    missing = [i for i, r in enumerate(sc.robots) if r.goal is None]
    if missing:
        raise ValueError(f"scenario {sc.name!r}: robots {missing} have no goal")
    parts = _split(payload["params"])
    margin = parts["run"].get("margin_mm", PLANNING_MARGIN_MM)
    baud = int(parts["run"].get("baud", DEFAULT_BAUD))
    cfg = planner_config(payload, BODY_RADIUS_MM + margin, goal_tol=GOAL_TOLERANCE_MM)
    step_planner = StepPlanner(sc, cfg, rng=np.random.default_rng(payload["seed"]))
    planner = _TimedPlanner(StepPlannerAdapter(step_planner, cfg.algorithm, cfg.variant))
    config = ExecutiveConfig(**parts["executive"])
    if "max_steps" in payload["params"]:
        config.max_steps = int(payload["params"]["max_steps"])
    run_ = run_planned(
        sc,
        planner,
        transport=payload.get("transport", "inproc"),
        baud=baud,
        seed=payload["seed"],
        config=config,
        record=_recorder(payload, baud),
    )
    traj = np.array(run_.result.trajectory, dtype=float)
    goals = np.array([r.goal for r in sc.robots], dtype=float)
    truth = run_.truth
    return _measures(
        key,
        sc,
        success=bool(run_.result.success),
        collisions=int(truth.robot_contacts + truth.obstacle_contacts),
        steps=int(run_.result.steps),
        path_mm=path_lengths(traj),
        turns=turns(traj),
        auttd_mm=float(uttd(traj, goals).mean()),
        plan_seconds=planner.seconds,
    )


def _recorder(payload: dict[str, Any], baud: int) -> Any:
    """``run_planned``'s ``record`` hook for a recorded run, or None."""
    out = payload.get("record")
    if not out:
        return None
    from khsim.sinks.recording.session import record_run

    def record(sim: Any, server: Any) -> Any:
        return record_run(
            sim,
            out["mcap"],
            seed=payload["seed"],
            clock_mode="virtual",
            baud=baud,
            server=server,
            video=out.get("video"),
            command_line=["khsim", "sweep", payload.get("sweep", "")],
            extra_metadata={"sweep.run_key": payload["key"]},
            overwrite=True,  # a retried run replaces its lost attempt's partial file
        )

    for path in (out["mcap"], out.get("video")):
        if path:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            if Path(path).is_symlink():  # replaced with overwrite=True: never through a link
                raise ValueError(f"{path} is a symbolic link: a sweep writes no file through it")
    return record


def published_table8() -> dict[tuple[int, int], tuple]:
    """The paper's Table 8, ``{(obstacles, robots): (turns, steps, ATTPD, AUTTD)}``."""
    from planner.paper.published import PAPER_T8

    return dict(PAPER_T8)


def warm() -> None:
    """Import what a run needs (a worker's start-up, so its first run is not slower)."""
    import planner.paper.metrics  # noqa: F401
    import planner.step_planner  # noqa: F401
