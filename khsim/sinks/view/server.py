"""The view's HTTP + WebSocket server: aiohttp on its own asyncio loop, in a thread.

aiohttp because it is one asyncio library that does both HTTP and WebSocket, with
backpressure on sends (a send waits while a slow tab's buffer is full, and only that tab's
sender waits) and no other dependency than its own; the standard library has no
WebSocket server.

This module is the server's life cycle (bind, serve in a thread, wake the tabs, close);
the HTTP routes are :mod:`khsim.sinks.view.routes`, the WebSocket protocol (``/ws``)
:mod:`khsim.sinks.view.protocol`. :mod:`khsim.sinks.view.access` guards every route: the Host
allow-list (no DNS rebinding), the session token in the printed URL (every route but the
page and its static files) and the Origin check (a page elsewhere cannot steer the
robots or write files).

The publishing thread only sets a flag and, at most once per wake-up, calls into the
loop, which wakes every tab's sender.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import socket
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

from aiohttp import web

from khsim.base.errors import KhsimError
from khsim.sim.scenario import Scenario
from khsim.sinks.view.access import Access
from khsim.sinks.view.checker import TIMEOUT_S as CHECK_TIMEOUT_S
from khsim.sinks.view.checker import DraftChecker
from khsim.sinks.view.control import Controls
from khsim.sinks.view.protocol import MAX_MESSAGE, Protocol, Tab
from khsim.sinks.view.routes import Routes
from khsim.sinks.view.state import FRAME, LiveState

if TYPE_CHECKING:
    from khsim.sinks.view.playback import Timeline

MODES = ("live", "playback", "edit")
MAX_RATE_HZ = 120.0  # frames per second to a tab at most
STATUS_EVERY_S = 0.25  # status and link holders are looked at this often anyway
BLANK = Scenario("new-table", 1000.0, 800.0, source="<new>")


class ViewError(KhsimError):
    """The view server cannot start (port in use, bad host, ...)."""


class ViewServer:
    """Serves the page in ``mode`` (``live``: ``state`` and ``controls``; ``playback``:
    ``timeline``; ``edit``: ``scenario`` or a blank table)."""

    def __init__(
        self,
        mode: str,
        *,
        scenario: Scenario | None = None,
        state: LiveState | None = None,
        controls: Controls | None = None,
        timeline: Timeline | None = None,
        host: str = "127.0.0.1",
        port: int = 8080,
        save_dir: Path | None = None,
        title: str | None = None,
        check_timeout_s: float = CHECK_TIMEOUT_S,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {mode!r}")
        self.mode = mode
        self.state = state
        self.scenario = scenario or (state.scenario if state else None) or BLANK
        self.controls = controls or Controls(self.scenario)
        self.timeline = timeline
        self.host = host
        self.port = port
        self.save_dir = Path.cwd() if save_dir is None else Path(save_dir)
        self.title = title or self.scenario.name
        self.access = Access(host)
        self.checker = DraftChecker(check_timeout_s)
        apply = self.controls.apply if mode == "live" else None
        self.routes = Routes(self.checker, self.save_dir, timeline, apply)
        self.protocol = Protocol(
            mode, self.scenario, self.controls, state, self.title, on_control=self.notify
        )
        self.url = ""  # with the session token: what to open
        self.base_url = ""  # without it
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._runner: web.AppRunner | None = None
        self._kick_pending = False
        self._last_kick = 0.0

    @property
    def tabs(self) -> set[Tab]:
        """The tabs connected now."""
        return self.protocol.tabs

    @property
    def malformed(self) -> int:
        """Malformed messages from pages, all tabs together."""
        return self.protocol.malformed

    # ------------------------------------------------------------ life cycle

    def start(self) -> str:
        """Bind (errors raise here, in the caller's thread), serve in a thread; the URL."""
        sock = _listen(self.host, self.port)
        self.port = sock.getsockname()[1]
        self.access.port = self.port
        shown = f"[{self.host}]" if ":" in self.host else self.host
        self.base_url = f"http://{shown}:{self.port}/"
        self.url = f"{self.base_url}?token={self.access.token}"
        self._loop = asyncio.new_event_loop()
        ready = threading.Event()
        failure: list[BaseException] = []
        self._thread = threading.Thread(
            target=self._serve, args=(sock, ready, failure), name="khsim-view", daemon=True
        )
        self._thread.start()
        ready.wait(10.0)
        if failure:
            raise ViewError(f"view server failed to start: {failure[0]}")
        return self.url

    def _serve(self, sock: socket.socket, ready: threading.Event, failure: list) -> None:
        loop = self._loop
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._setup(sock))
        except BaseException as err:  # reported to start()
            failure.append(err)
            ready.set()
            return
        ready.set()
        loop.call_later(STATUS_EVERY_S, self._tick)
        try:
            loop.run_forever()
        finally:
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()

    async def _setup(self, sock: socket.socket) -> None:
        app = web.Application(client_max_size=MAX_MESSAGE, middlewares=[self.access.middleware])
        self.routes.add_to(app)
        app.router.add_get("/ws", self.protocol.websocket)
        self._runner = web.AppRunner(
            app, access_log=None, handle_signals=False, shutdown_timeout=1.0
        )
        await self._runner.setup()
        await web.SockSite(self._runner, sock).start()

    def close(self) -> None:
        """Say goodbye to every tab and stop (idempotent)."""
        loop, self._loop = self._loop, None
        if loop is None or self._thread is None:
            return
        with contextlib.suppress(Exception):
            asyncio.run_coroutine_threadsafe(self._shutdown(), loop).result(5.0)
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(loop.stop)
        self._thread.join(5.0)
        self._thread = None

    async def _shutdown(self) -> None:
        await self.protocol.close_all()
        if self._runner is not None:
            await self._runner.cleanup()
        self.checker.close()

    # ------------------------------------------------------------ from the publishing thread

    def notify(self, kind: str) -> None:
        """Something changed in the state (any thread; returns at once)."""
        if kind != FRAME:
            self.protocol.planner_version += kind == "planner"
        if self._kick_pending or self._loop is None:
            return
        self._kick_pending = True
        with contextlib.suppress(RuntimeError):  # the loop is closing
            self._loop.call_soon_threadsafe(self._kick)

    def run_ended(self, status: str) -> None:
        """The run is over: tabs are told (and keep the last picture)."""
        self.notify("event")

    def _kick(self) -> None:
        now = time.monotonic()
        wait = self._last_kick + 1.0 / MAX_RATE_HZ - now
        loop = self._loop
        if wait > 0 and loop is not None:
            loop.call_later(wait, self._kick)
            return
        self._kick_pending = False
        self._last_kick = now
        self.protocol.wake_all()

    def _tick(self) -> None:
        if self._loop is None:
            return
        self.protocol.wake_all()
        self._loop.call_later(STATUS_EVERY_S, self._tick)


def _listen(host: str, port: int) -> socket.socket:
    """A listening socket on ``host:port`` (0: any free port), or a clear error."""
    if not 0 <= int(port) <= 65535:
        raise ViewError(f"port {port}: must be 0..65535 (0 picks a free one)")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as err:
        raise ViewError(f"--host {host}: {err.strerror}") from None
    family, _, _, _, address = infos[0]
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        sock.listen(128)
    except OSError as err:
        sock.close()
        if err.errno == errno.EADDRINUSE:
            raise ViewError(
                f"{host}:{port}: port in use; choose another with --port (0 picks a free one)"
            ) from None
        raise ViewError(f"{host}:{port}: cannot listen: {err.strerror}") from None
    sock.setblocking(False)
    return sock
