"""The output folder's memory: which sweep it holds and which runs are finished.

* ``DIR/sweep.json``: the sweep's identity (:func:`khsim.sweep.grid.identity`) and its
  fingerprint. Another sweep file in the same folder is refused unless ``--new``.
* ``DIR/manifest.jsonl``: one JSON line per ended run, appended and flushed as each run
  ends: ``{"key", "final", "row", "extra"}``. ``final`` is false for a run that was lost
  (its workers kept dying) or refused by a worker of another khsim version: such runs are
  run again on resume. A line cut short by a kill is dropped (its run runs again). The
  last final line of a key wins, so nothing is counted twice.
* ``DIR/.lock``: held while a sweep writes the folder (one writer at a time).
"""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path
from typing import Any

from khsim import __version__
from khsim.errors import KhsimError

MANIFEST = "manifest.jsonl"
STATE = "sweep.json"


class FolderLock:
    """An exclusive, non-blocking lock on ``DIR/.lock``."""

    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / ".lock"
        self.fh: Any = None

    def __enter__(self) -> FolderLock:
        self.fh = open(self.path, "a")  # noqa: SIM115 - held for the whole sweep
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.fh.close()
            raise KhsimError(f"{self.path.parent}: another khsim sweep is writing it") from None
        return self

    def __exit__(self, *exc: object) -> None:
        fcntl.flock(self.fh, fcntl.LOCK_UN)
        self.fh.close()


def check_state(out_dir: Path, identity: dict[str, Any], fingerprint: str, new: bool) -> bool:
    """Refuse a folder holding another sweep (unless ``new``); record this one.
    Returns True when the folder held a different sweep (and ``new`` allowed it)."""
    state_path = out_dir / STATE
    changed = False
    if state_path.exists():
        try:
            old = json.loads(state_path.read_text(encoding="utf-8"))
            old_fp = old["fingerprint"]
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise KhsimError(f"{state_path}: not a khsim sweep state file ({err})") from None
        if old_fp != fingerprint:
            if not new:
                what = _difference(old.get("identity", {}), identity)
                raise KhsimError(
                    f"{out_dir} holds results of a different sweep ({what}); pass --new to "
                    "run this one there (finished runs it shares are kept), or use another --out"
                )
            changed = True
    else:
        foreign = [n for n in ("results.csv", "results.parquet") if (out_dir / n).exists()]
        if foreign and not (out_dir / MANIFEST).exists():
            raise KhsimError(
                f"{out_dir} holds {foreign[0]} but no {STATE}: not a khsim sweep folder; "
                "use another --out"
            )
    state = {"fingerprint": fingerprint, "identity": identity, "khsim_version": __version__}
    tmp = state_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(state, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, state_path)
    return changed


def _difference(old: dict[str, Any], new: dict[str, Any]) -> str:
    keys = [k for k in new if old.get(k) != new.get(k)]
    return "changed: " + ", ".join(keys) if keys else "changed sweep file"


class Manifest:
    """Append-only log of ended runs (see the module docstring)."""

    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / MANIFEST
        self.fh: Any = None

    def load(self) -> dict[str, dict[str, Any]]:
        """Entries by key: the last final one, else the last one. Drops a cut last line."""
        entries: dict[str, dict[str, Any]] = {}
        if not self.path.exists():
            return entries
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            with open(self.path, "r+b") as fh:
                fh.truncate(cut)
            data = data[:cut]
        for n, line in enumerate(data.decode("utf-8").splitlines(), 1):
            if not line.strip():
                continue
            try:
                entry = json.loads(line)
                key = entry["key"]
            except (ValueError, KeyError, TypeError):
                raise KhsimError(f"{self.path}: line {n}: not a manifest entry") from None
            if entry.get("final", True) or not entries.get(key, {}).get("final", False):
                entries[key] = entry
        return entries

    def append(self, entry: dict[str, Any]) -> None:
        if self.fh is None:
            self.fh = open(self.path, "a", encoding="utf-8")  # noqa: SIM115
        self.fh.write(json.dumps(entry, sort_keys=True, allow_nan=True) + "\n")
        self.fh.flush()

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()
            self.fh = None
