"""Progress of a sweep: a bar with ETA on stderr, or JSON lines on stdout (``--json``).

JSON events, one object per line: ``start`` (``total``, ``finished`` before this
invocation, ``todo``, ``backend``), ``run`` (per ended run: ``done``, ``todo``,
``eta_s``, ``key``, the row's keys and ``error``), ``retry`` (a run whose worker died, sent
again), ``end`` (``status``: ``done`` or ``interrupted``, counts, output files).
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

from khsim.sweep.grid import Run


class Progress:
    def __init__(self, as_json: bool = False, bar: bool = True) -> None:
        self.as_json = as_json
        self.show_bar = bar and not as_json
        self.bar: Any = None
        self.todo = 0
        self.done = 0
        self.t0 = time.perf_counter()

    def emit(self, event: str, **data: Any) -> None:
        if self.as_json:
            print(json.dumps({"event": event, **data}), flush=True)

    def start(self, total: int, finished: int, todo: int, backend: str) -> None:
        self.todo, self.done, self.t0 = todo, 0, time.perf_counter()
        self.emit("start", total=total, finished=finished, todo=todo, backend=backend)
        if self.show_bar and todo:
            from tqdm import tqdm

            self.bar = tqdm(total=todo, unit="run", desc="khsim sweep", file=sys.stderr)

    def eta(self) -> float | None:
        if not self.done:
            return None
        elapsed = time.perf_counter() - self.t0
        return round(elapsed / self.done * (self.todo - self.done), 1)

    def ran(self, run: Run, row: dict[str, Any], attempts: int) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.update()
        keys = {k: row[k] for k in ("scenario", "algorithm", "variant", "seed")}
        self.emit(
            "run",
            done=self.done,
            todo=self.todo,
            eta_s=self.eta(),
            key=run.key,
            **keys,
            params=run.params,
            success=row["success"],
            worker=row["worker"],
            attempts=attempts,
            error=row["error"],
        )

    def retry(self, run: Run, attempt: int, reason: str) -> None:
        if self.bar is not None:
            self.bar.write(f"khsim sweep: run {run.key} sent again ({reason})", file=sys.stderr)
        self.emit("retry", key=run.key, failed_attempts=attempt, reason=reason)

    def end(self, status: str, **data: Any) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        self.emit("end", status=status, **data)
