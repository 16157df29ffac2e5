"""The view's place on the one publish path: a :class:`~khsim.sinks.recording.publisher.Sink`.

It takes the publisher's message dicts as they are (``encoded = False``: nothing is
encoded for it), folds each into the :class:`~khsim.sinks.view.state.LiveState` and tells the
view server what changed. Both are quick and never wait for a page: the publishing
thread (the simulation) goes on at once whatever the tabs do.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from khsim.sinks.recording.publisher import RunInfo, Sink
from khsim.sinks.view.state import TOPICS, LiveState


class ViewSink(Sink):
    """Feeds ``state`` and calls ``notify(kind)`` (from the publishing thread) on changes."""

    encoded = False

    def __init__(
        self,
        state: LiveState,
        notify: Callable[[str], None],
        on_close: Callable[[str], None] | None = None,
    ) -> None:
        self.state = state
        self.notify = notify
        self.on_close = on_close
        # the page's autopilot (khsim.integration.autopilot.Autopilot) when it has one: a
        # recording of the run hooks the planner the page starts (``Autopilot.recording``)
        self.autopilot: Any = None

    def start(self, run: RunInfo) -> None:
        pass

    def wants(self, topic: str) -> bool:
        return topic in TOPICS

    def write(self, topic: str, payload: Any, t: float) -> None:
        changed = self.state.apply(topic, payload, t)
        if changed is not None:
            self.notify(changed)

    def close(self, status: str, duration_s: float, messages: int) -> None:
        with self.state.lock:
            self.state.ended = status
        if self.on_close is not None:
            self.on_close(status)
