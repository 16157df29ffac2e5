"""What a worker executes for one run: the adapter's run, timed, with the worker's name
and version; a run that raises becomes a result with its error (the sweep goes on)."""

from __future__ import annotations

import os
import socket
import time
import traceback
from typing import Any

from khsim import __version__


def worker_name() -> str:
    """``host:pid`` of the process running the task."""
    return f"{socket.gethostname()}:{os.getpid()}"


def execute(payload: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep run; never raises for an error of the run itself."""
    from khsim.sweep import adapter

    t0 = time.perf_counter()
    out: dict[str, Any] = {"worker": worker_name(), "khsim_version": __version__}
    out["started"] = time.time()  # epoch, for the benchmark's per-worker timelines
    if payload.get("version", __version__) != __version__:
        out["error"] = (
            f"worker runs khsim {__version__}, the sweep was planned with {payload['version']}"
        )
        out["final"] = False  # another worker may run it
    else:
        try:
            out["metrics"] = adapter.run(payload)
        except Exception as err:  # a failing run is a row with its error
            out["error"] = one_line(err)
            out["traceback"] = traceback.format_exc(limit=-8)
    out["wall_seconds"] = round(time.perf_counter() - t0, 6)
    return out


def one_line(err: BaseException, limit: int = 400) -> str:
    text = " ".join(f"{type(err).__name__}: {err}".split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def warm() -> None:
    """A worker's start-up: import what runs need."""
    from khsim.sweep import adapter

    adapter.warm()
