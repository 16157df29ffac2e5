"""The view server's WebSocket protocol: what a tab is sent and what it may ask.

On connecting a tab gets a ``hello`` (the mode, the scene, the robot's body geometry
from :mod:`khsim.base.body`, the controls it may use and, live, what happened so far); then
binary frames of what moves (:mod:`khsim.sinks.view.frames`) and JSON for events, planner
steps, the selected robot's serial lines and the run's status. A tab sends JSON
``{"op": ..., "id": ...}``: ``select`` a robot, or a control that
:class:`~khsim.sinks.view.control.Controls` checks and does (in a worker thread); each is
answered with a ``reply``. A malformed message is ignored and counted, never answered
with a crash.

Each tab has a sender task that wakes when something changed and sends the newest state
only (frames it had no time for are dropped, never queued).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from aiohttp import WSMsgType, web

from khsim.base import body
from khsim.base.palette import palette_json
from khsim.sim.scenario import Scenario
from khsim.sinks.steering import SteeringError
from khsim.sinks.view.control import Controls
from khsim.sinks.view.frames import pack_frame, scene_json
from khsim.sinks.view.state import FRAME, LiveState

JSON = dict[str, Any]
LOG = logging.getLogger("khsim.sinks.view")
SERIAL_EVERY_S = 0.1  # the selected robot's serial lines, at most this often
MAX_MESSAGE = 256 * 1024  # bytes a page may send in one WebSocket message or POST


def body_json() -> JSON:
    """The robot's body as the page draws it (the one definition: :mod:`khsim.base.body`)."""
    return {
        "radius_mm": body.BODY_RADIUS_MM,
        "height_mm": body.BODY_HEIGHT_MM,
        "ir_polar_deg": list(body.IR_POLAR_DEG),
        "ir_direction_deg": list(body.IR_DIRECTION_DEG),
    }


@dataclass(eq=False)  # (hashed by identity: a set of tabs)
class Tab:
    ws: web.WebSocketResponse
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    seq: int = -1
    events: int = 0
    planner: int = -1
    selected: int | None = None
    serial_seq: int = -1
    serial_at: float = 0.0
    status: JSON | None = None
    malformed: int = 0
    frames_sent: int = 0


class Protocol:
    """The ``/ws`` handler and every tab's sender, for a page in ``mode``."""

    def __init__(
        self,
        mode: str,
        scenario: Scenario,
        controls: Controls,
        state: LiveState | None,
        title: str,
        on_control: Callable[[str], None] | None = None,
    ) -> None:
        self.mode = mode
        self.scenario = scenario
        self.controls = controls
        self.state = state
        self.title = title
        self.on_control = on_control  # called (in the loop) after a control changed the state
        self.tabs: set[Tab] = set()
        self.malformed = 0  # malformed messages from pages, all tabs together
        self.planner_version = 0
        self._packed: tuple[int, bytes] | None = None

    def wake_all(self) -> None:
        for tab in self.tabs:
            tab.wake.set()

    async def close_all(self) -> None:
        for tab in list(self.tabs):  # the last picture and the run's end, then goodbye
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._send_updates(tab), 1.0)
            with contextlib.suppress(Exception):
                await tab.ws.close(code=1001, message=b"the run ended")

    async def websocket(self, request: web.Request) -> web.StreamResponse:
        ws = web.WebSocketResponse(
            max_msg_size=MAX_MESSAGE, compress=False, writer_limit=64 * 1024, heartbeat=None
        )
        await ws.prepare(request)
        tab = Tab(ws)
        self.tabs.add(tab)
        sender = asyncio.ensure_future(self._sender(tab))
        try:
            await ws.send_str(json.dumps(self._hello(tab)))
            tab.wake.set()
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await self._on_text(tab, msg.data)
                elif msg.type == WSMsgType.BINARY:
                    self._malformed(tab, "binary message")
                else:
                    break
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            self.tabs.discard(tab)
            sender.cancel()
            with contextlib.suppress(Exception):
                await ws.close()
        return ws

    def _hello(self, tab: Tab) -> JSON:
        hello: JSON = {
            "type": "hello",
            "mode": self.mode,
            "title": self.title,
            "scene": scene_json(self.scenario),
            "capabilities": self.controls.capabilities() if self.mode == "live" else {},
            "note": self.controls.note() if self.mode == "live" else "",
            "status": self.controls.status() if self.mode == "live" else {},
            "controllers": list(self.controls.controllers()) if self.mode == "live" else [],
            "body": body_json(),
            "palette": palette_json(),
        }
        if self.state is not None:
            with self.state.lock:
                hello["live"] = self.state.hello_json()
                tab.events = self.state.event_count
                tab.planner = self.planner_version
        return hello

    async def _sender(self, tab: Tab) -> None:
        try:
            while not tab.ws.closed:
                await tab.wake.wait()
                tab.wake.clear()
                await self._send_updates(tab)
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            return

    async def _send_updates(self, tab: Tab) -> None:
        if self.state is None:
            return
        out: list[str | bytes] = []
        state = self.state
        status = self.controls.status()
        with state.lock:
            if state.seq != tab.seq:
                out.append(self._frame(status["paused"]))
                tab.seq = state.seq
            count = state.event_count
            if count != tab.events:
                new = list(state.events)[-min(count - tab.events, len(state.events)) :]
                out.append(json.dumps({"type": "events", "events": new}))
                tab.events = count
            if self.planner_version != tab.planner:
                out.append(json.dumps(state.planner_json()))
                tab.planner = self.planner_version
            serial = self._serial_update(tab)
            if serial is not None:
                out.append(serial)
            ended = state.ended
        status["ended"] = ended
        status["tabs"] = len(self.tabs)
        if status != tab.status:
            out.append(json.dumps({"type": "status", **status}))
            tab.status = status
        for item in out:
            if isinstance(item, bytes):
                await tab.ws.send_bytes(item)
                tab.frames_sent += 1
            else:
                await tab.ws.send_str(item)

    def _frame(self, paused: bool) -> bytes:
        key = self.state.seq * 2 + bool(paused)
        if self._packed is None or self._packed[0] != key:
            self._packed = (key, pack_frame(self.state, self.controls.held(), paused))
        return self._packed[1]

    def _serial_update(self, tab: Tab) -> str | None:
        i = tab.selected
        if i is None:
            return None
        seq = int(self.state.serial_seq[i])
        now = time.monotonic()
        if seq == tab.serial_seq or now - tab.serial_at < SERIAL_EVERY_S:
            return None
        tab.serial_seq, tab.serial_at = seq, now
        return json.dumps(self.state.serial_json(i))

    async def _on_text(self, tab: Tab, text: str) -> None:
        try:
            msg = json.loads(text)
        except ValueError:
            self._malformed(tab, "not JSON")
            return
        except RecursionError:
            self._malformed(tab, "JSON nested too deeply")
            return
        if not isinstance(msg, dict) or not isinstance(msg.get("op"), str):
            self._malformed(tab, "not an object with an 'op'")
            return
        op = msg["op"]
        if op == "select":
            robot = msg.get("robot")
            n = self.state.n if self.state else 0
            ok = robot is None or (type(robot) is int and 0 <= robot < n)
            if not ok:
                self._malformed(tab, f"select: no robot {robot!r}")
                return
            tab.selected, tab.serial_seq = robot, -1
            tab.wake.set()
            return
        if self.mode != "live":
            await self._reply(tab, msg, error=f"{op}: nothing to control in {self.mode} mode")
            return
        try:
            result = await asyncio.get_running_loop().run_in_executor(
                None, self.controls.run, op, msg
            )
        except SteeringError as err:  # (a ViewCommandError too)
            if str(err).startswith("unknown control"):
                self._malformed(tab, str(err))
            await self._reply(tab, msg, error=str(err))
            return
        except Exception as err:  # a control failed in a way no page should crash
            LOG.warning("view: %s failed: %r", op, err)
            await self._reply(tab, msg, error=f"{op} failed: {err}")
            return
        if op == "teleport" and self.state is not None:
            self.state.set_pose(msg["robot"], *result.pop("pose"))
            if self.on_control is not None:
                self.on_control(FRAME)
        await self._reply(tab, msg, **result)
        for other in self.tabs:
            other.wake.set()

    async def _reply(self, tab: Tab, msg: JSON, error: str | None = None, **extra: Any) -> None:
        reply = {"type": "reply", "op": msg.get("op"), "id": msg.get("id"), "ok": error is None}
        if error is not None:
            reply["error"] = error
        reply.update(extra)
        with contextlib.suppress(ConnectionError, RuntimeError):
            await tab.ws.send_str(json.dumps(reply))

    def _malformed(self, tab: Tab, why: str) -> None:
        """Ignore a bad message from a page; log the first few of each tab."""
        self.malformed += 1
        tab.malformed += 1
        if tab.malformed <= 5 or tab.malformed % 100 == 0:
            LOG.warning("view: ignored a malformed message from a page (%s)", why)
