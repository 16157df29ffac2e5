"""What a backend reports for each run it was given."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

RetryHook = Callable[[int, int, str], None]  # (run index, failed attempts so far, reason)


@dataclass
class Outcome:
    """One run's end: its value, the exception the task raised, or ``lost`` (its workers
    died ``attempts`` times: more than the retries allowed)."""

    index: int
    value: Any = None
    error: BaseException | None = None
    lost: str | None = None
    attempts: int = 1

    def result(self) -> Any:
        """The value; re-raises the task's exception; a lost run raises RuntimeError."""
        if self.error is not None:
            raise self.error
        if self.lost is not None:
            raise RuntimeError(f"run {self.index} lost: {self.lost}")
        return self.value
