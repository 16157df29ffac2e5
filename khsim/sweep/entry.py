"""One line of ``manifest.jsonl`` read back and checked, field by field.

The manifest is a file in the user's folder: it may have been edited, cut, or replaced.
:func:`parse_entry` gives the entry the engine and the report read (every field of the
type they expect: the tables and the Parquet file are built from these rows) or raises
:class:`BadEntry` saying what is wrong; :mod:`khsim.sweep.manifest` names the file and
the line.
"""

from __future__ import annotations

import json
from typing import Any

from khsim.sweep.limits import MAX_SEED
from khsim.sweep.results import KEYS, MEASURES

MAX_LINE_BYTES = 1 << 20  # a run's line: its row, per-robot lengths, a short traceback
MAX_NAME = 64  # a choice-valued [grid] value (coordination, reserve_order): a short name
_TEXT = ("scenario", "algorithm", "variant", "worker", "khsim_version", "error")
_COUNTS = ("collisions", "steps")
_REALS = ("path_ratio", "attpd", "auttd", "turns", "plan_seconds", "wall_seconds")


class BadEntry(ValueError):
    """Why a manifest line is not an entry."""


def parse_entry(line: str) -> dict[str, Any]:
    """The entry on ``line`` (JSON), checked; raises :class:`BadEntry`."""
    if len(line) > MAX_LINE_BYTES:
        raise BadEntry(f"{len(line)} characters; a line has at most {MAX_LINE_BYTES}")
    try:
        entry = json.loads(line)
    except RecursionError:
        raise BadEntry("nested too deep") from None
    except ValueError as err:
        raise BadEntry(f"not JSON ({getattr(err, 'msg', err)})") from None
    if not isinstance(entry, dict):
        raise BadEntry(f"expected a JSON object, got {type(entry).__name__}")
    _want(entry, "key", isinstance(entry.get("key"), str) and 0 < len(entry["key"]) <= 64, "a key")
    _want(entry, "final", isinstance(entry.get("final", True), bool), "true or false")
    _want(entry, "attempts", _count(entry.get("attempts", 1)), "a count")
    _want(entry, "traceback", isinstance(entry.get("traceback", ""), str), "a string")
    row = entry.get("row")
    _want(entry, "row", isinstance(row, dict), "an object")
    _check_row(row)
    if entry.get("final", True) and not row["error"]:
        _want(entry, "extra", isinstance(entry.get("extra"), dict), "an object (a finished run)")
    _check_extra(entry.get("extra"))
    return entry


def _want(table: dict[str, Any], key: str, ok: bool, what: str, where: str = "") -> None:
    if not ok:
        got = json.dumps(table.get(key))[:40] if key in table else "nothing"
        raise BadEntry(f"{where}{key}: expected {what}, got {got}")


def _count(v: Any) -> bool:
    return type(v) is int and v >= 0


def _real(v: Any) -> bool:
    return type(v) in (int, float)


def _check_row(row: dict[str, Any]) -> None:
    for key in KEYS + MEASURES:
        if key not in row:
            raise BadEntry(f"row.{key}: missing")
    for key in _TEXT:
        _want(row, key, isinstance(row[key], str), "a string", "row.")
    _want(row, "seed", _count(row["seed"]) and row["seed"] <= MAX_SEED, "a seed", "row.")
    _want(row, "success", isinstance(row["success"], bool), "true or false", "row.")
    for key in _COUNTS:
        _want(row, key, row[key] is None or _count(row[key]), "a count or null", "row.")
    for key in _REALS:
        _want(row, key, row[key] is None or _real(row[key]), "a number or null", "row.")
    if not row["error"]:  # the report adds these up
        for key in _COUNTS + _REALS[:4]:
            _want(row, key, row[key] is not None, "a number (the run has no error)", "row.")
    for key, v in row.items():
        if key not in KEYS + MEASURES:  # a [grid] value, or the coordination a run took
            ok = isinstance(v, bool) or _real(v) or (isinstance(v, list) and all(map(_real, v)))
            ok = ok or (isinstance(v, str) and len(v) <= MAX_NAME)  # a choice: a name
            _want(row, key, ok, "a grid value (a number, true/false, numbers or a name)", "row.")


def _check_extra(extra: Any) -> None:
    if extra is None:
        return
    if not isinstance(extra, dict):
        raise BadEntry(f"extra: expected an object, got {type(extra).__name__}")
    lengths = []
    for key in ("path_px", "shortest_px"):
        v = extra.get(key)
        if not (isinstance(v, list) and all(map(_real, v))):
            raise BadEntry(f"extra.{key}: expected a list of numbers")
        lengths.append(len(v))
    if lengths[0] != lengths[1]:
        raise BadEntry("extra: path_px and shortest_px differ in length")
