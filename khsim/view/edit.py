"""Edit mode's server side: a draft scenario from the page, checked by the scenario
validator itself (:func:`khsim.scenario.load_scenario`), written as TOML.

The page sends the draft shaped like the TOML file (``name``, ``arena``, ``obstacle``,
``robot``, ``light``, and ``object``, which the page carries through unedited); :func:`check` answers with the TOML text or the validator's
``field: reason``, which the page shows next to the thing the field names
(``obstacle[2].polygon``, ``robot[0].goal``, ``arena.width``, ...).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from khsim.errors import KhsimError, ScenarioError
from khsim.scenario import Scenario, load_scenario, scenario_to_toml

JSON = dict[str, Any]
SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,79}$")


class EditError(KhsimError):
    """A draft that cannot be saved (a bad file name, an existing file, ...)."""


def draft(scenario: Scenario) -> JSON:
    """``scenario`` shaped like its TOML file (what the page edits)."""
    return {
        "name": scenario.name,
        "description": scenario.description,
        "arena": {"width": scenario.width, "height": scenario.height},
        "obstacle": [
            {"polygon": [list(p) for p in o.polygon], "height": o.height}
            for o in scenario.obstacles
        ],
        "robot": [
            {
                "start": list(r.start),
                **({"goal": list(r.goal)} if r.goal is not None else {}),
                **({"turret": list(r.turrets)} if r.turrets else {}),
            }
            for r in scenario.robots
        ],
        "light": [{"position": list(x.position), "height": x.height} for x in scenario.lights],
        "object": [_object_draft(o) for o in scenario.objects],
    }


def _object_draft(o: Any) -> JSON:
    size = {"radius": o.size[0]} if o.shape == "cylinder" else {"size": list(o.size)}
    return {
        "shape": o.shape,
        **size,
        "height": o.height,
        "mass": o.mass,
        "grey": o.grey,
        "resistivity": o.resistivity,
        "start": list(o.start),
    }


def check(raw: Any) -> tuple[Scenario, str]:
    """Validate a draft; returns the scenario and its TOML text, raises ScenarioError."""
    if not isinstance(raw, dict):
        raise ScenarioError("<page>", "file", f"expected a table, got {type(raw).__name__}")
    clean = {k: v for k, v in raw.items() if not (k == "description" and not v)}
    for key in ("obstacle", "robot", "light", "object"):
        if clean.get(key) == []:
            del clean[key]
    scenario = load_scenario(clean)
    return scenario, scenario_to_toml(scenario)


def error_json(err: ScenarioError) -> JSON:
    """What the page needs to put the message next to the thing it names."""
    return {"ok": False, "field": err.field, "reason": err.reason, "message": str(err)}


def with_goal(scenario: Scenario, robot: int, xy: tuple[float, float]) -> Scenario:
    """``scenario`` with robot ``robot``'s goal moved to ``xy`` (validated)."""
    raw = draft(scenario)
    raw["robot"][robot]["goal"] = [float(xy[0]), float(xy[1])]
    return check(raw)[0]


def check_position(scenario: Scenario, xy: tuple[float, float]) -> None:
    """Refuse a place on the table where a robot cannot stand (a wall, an obstacle)."""
    raw = draft(scenario)
    raw["robot"] = [{"start": [float(xy[0]), float(xy[1]), 0.0]}]
    check(raw)


def save(raw: Any, name: str, folder: Path, overwrite: bool = False) -> Path:
    """Validate the draft and write it as ``folder/<name>.toml``; returns the path.

    ``name`` is a plain file name (letters, digits, ``.``, ``_``, ``-``; ``.toml`` is
    added), never a path: a page cannot write outside ``folder``. An existing file is
    kept unless ``overwrite``."""
    name = str(name).removesuffix(".toml")
    if not SAFE_NAME.match(name):
        raise EditError(
            f"file name {name!r}: use letters, digits, '.', '_' and '-' only (no folders)"
        )
    _, text = check(raw)
    path = folder / f"{name}.toml"
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o644)
    except FileExistsError:
        raise EditError(f"{path}: already exists (tick 'overwrite' to replace it)") from None
    except OSError as err:
        raise EditError(f"{path}: cannot write: {err.strerror}") from None
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    return path
