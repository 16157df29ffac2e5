"""Hold Ctrl-C (and SIGTERM, SIGHUP) back while compiled planner code runs.

A ``KeyboardInterrupt`` raised while a numba kernel's dispatcher is calling back into
Python surfaces as ``SystemError: ... returned a result with an exception set``, which no
``except KeyboardInterrupt`` catches. Within :func:`deferred_interrupts` those signals
are only noted; when the block ends, the handler that was installed before runs for the
first one noted (the default SIGINT handler raises ``KeyboardInterrupt`` then, at a clean
point between planning steps).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Defer SIGINT/SIGTERM/SIGHUP to the end of the block (main thread only; a no-op
    elsewhere, where Python delivers no signals anyway)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted: list[tuple[int, Any]] = []

    def note(signum: int, frame: Any) -> None:
        noted.append((signum, frame))

    previous = {sig: signal.signal(sig, note) for sig in SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():  # None: not set from Python, i.e. default
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        if noted:
            signum, frame = noted[0]
            handler = previous[signum]
            if callable(handler):
                handler(signum, frame)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(signum)  # the default action, now that it is back
