"""A sweep's runs: every cell (scenario × algorithm × variant × ``[grid]`` values) × seed.

Order: scenarios, algorithms, variants, then the ``[grid]`` keys in file order, seeds
innermost. A run's *key* is a hash of its cell, its seed and the khsim version: the same
key is the same computation, whichever backend ran it. A run's *payload* is everything a
worker needs (scenario files travel as their text, so workers need no shared folder,
except for recordings, which are written under the output folder).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from khsim import __version__
from khsim.sim.scenario.load import read_scenario_text
from khsim.sweep.spec import SweepSpec


@dataclass(frozen=True)
class Run:
    index: int  # position in the sweep's order
    cell: int  # index of its cell (runs of one cell differ only by seed)
    template: str  # the scenario as the sweep file writes it
    scenario: str  # the template with {seed} expanded
    algorithm: str
    variant: str
    seed: int
    params: dict[str, Any]  # the [grid] values of this cell
    key: str
    payload: dict[str, Any] = field(repr=False)


def _digest(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


class _Sources:
    """Scenario payloads; a file is read once, its text goes with each run."""

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec
        self._files: dict[str, dict[str, Any]] = {}

    def __call__(self, name: str) -> dict[str, Any]:
        path = self.spec.scenario_path(name)
        if path is None:
            return {"name": name, "text": None}
        if name not in self._files:  # capped and checked as a scenario file is
            text = read_scenario_text(path, name)
            text = text.replace("\r\n", "\n").replace("\r", "\n")  # as read_text did
            self._files[name] = {"label": name, "text": text}
        return self._files[name]


def identity(spec: SweepSpec, sources: _Sources | None = None) -> dict[str, Any]:
    """What makes a sweep this sweep (not its description): compared on resume."""
    sources = sources or _Sources(spec)
    files = {}
    for template in spec.scenarios:
        for seed in spec.seeds if "{seed}" in template else spec.seeds[:1]:
            src = sources(template.format(seed=seed))
            if src["text"] is not None:
                files[src["label"]] = hashlib.sha256(src["text"].encode()).hexdigest()
    return {
        "name": spec.name,
        "mode": spec.mode,
        "scenarios": list(spec.scenarios),
        "scenario_files": files,
        "algorithms": list(spec.algorithms),
        "variants": list(spec.variants),
        "seeds": list(spec.seeds),
        "grid": {k: list(v) for k, v in spec.grid},
        "record": spec.record,
        "video": spec.video,
        "transport": spec.transport,
    }


def fingerprint(spec: SweepSpec) -> str:
    return _digest(identity(spec))[:16]


def expand(spec: SweepSpec, out_dir: str | Path | None = None) -> list[Run]:
    """Every run of ``spec``; ``out_dir`` (absolute, for workers) holds recordings."""
    sources = _Sources(spec)
    keys = spec.grid_keys
    combos = list(itertools.product(*(values for _, values in spec.grid)))
    runs: list[Run] = []
    cell = 0
    for template, algorithm, variant in itertools.product(
        spec.scenarios, spec.algorithms, spec.variants
    ):
        for combo in combos:
            params = dict(zip(keys, combo, strict=True))
            for seed in spec.seeds:
                base = Run(len(runs), cell, template, "", algorithm, variant, seed, params, "", {})
                runs.append(_complete(spec, sources, base, out_dir))
            cell += 1
    return runs


def _default_coordination(run: Run) -> str | None:
    """The coordination a run gets without naming one, where it is not the rules (the
    ``geodesic`` default, ``spacetime``, since it replaced them); None otherwise."""
    from planner.names import Algorithm, Coordination, default_coordination

    if "coordination" in run.params or run.algorithm == Algorithm.ORCA:
        return None
    coordination = default_coordination(run.variant)
    return None if coordination is Coordination.RULES else str(coordination)


def _complete(spec: SweepSpec, sources: _Sources, run: Run, out_dir: str | Path | None) -> Run:
    """``run`` with its expanded scenario, key and payload."""
    name = run.template.format(seed=run.seed)
    source = sources(name)
    text = source["text"]
    what = {
        "mode": spec.mode,
        "scenario": name,
        "scenario_sha256": None if text is None else hashlib.sha256(text.encode()).hexdigest(),
        "algorithm": run.algorithm,
        "variant": run.variant,
        "params": run.params,
        "seed": run.seed,
        "version": __version__,
    }
    if spec.mode == "hil":
        what.update(transport=spec.transport, record=spec.record, video=spec.video)
    default = _default_coordination(run)
    if default is not None:  # a run that planned with the rules before is not this one
        what["coordination"] = default
    key = _digest(what)[:20]
    payload = {
        "mode": spec.mode,
        "scenario": source,
        "algorithm": run.algorithm,
        "variant": run.variant,
        "seed": run.seed,
        "params": run.params,
        "transport": spec.transport,
        "record": _record_paths(spec, out_dir, name, run, key),
        "key": key,
        "version": __version__,
        "sweep": spec.name,
    }
    return replace(run, scenario=name, key=key, payload=payload)


def _record_paths(
    spec: SweepSpec, out_dir: str | Path | None, name: str, run: Run, key: str
) -> dict[str, str | None] | None:
    if not spec.record or out_dir is None:
        return None
    stem = re.sub(r"[^A-Za-z0-9._+-]", "_", Path(name).stem if name.endswith(".toml") else name)
    file = f"{stem}-{run.algorithm}-{run.variant}-s{run.seed}-{key[:8]}"
    base = Path(out_dir).resolve() / "recordings" / file
    return {
        "mcap": str(base.with_suffix(".mcap")),
        "video": str(base.with_suffix(".mp4")) if spec.video else None,
    }
