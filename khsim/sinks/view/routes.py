"""The view server's HTTP routes: the page, its static files, a recording's timeline and
edit mode's check, save and apply.

``/`` the page, ``/static/<file>`` its script and style, ``/api/timeline`` a recording's
timeline (playback), ``POST /api/check``, ``POST /api/save`` and ``POST /api/apply``
(edit mode: drafts are checked off the loop, bounded in time, by
:mod:`khsim.sinks.view.checker`; apply hands a checked draft to the running table). The
WebSocket is :mod:`khsim.sinks.view.protocol`'s; :mod:`khsim.sinks.view.access` guards every route
(Host allow-list, token, Origin) as a middleware of the application these are added to.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from aiohttp import web

from khsim.base.errors import KhsimError, ScenarioError
from khsim.sim.scenario import Scenario
from khsim.sinks.view import edit
from khsim.sinks.view.checker import DraftChecker

if TYPE_CHECKING:
    from khsim.sinks.view.playback import Timeline

JSON = dict[str, Any]
LOG = logging.getLogger("khsim.sinks.view")
STATIC_TYPES = {".js": "text/javascript", ".css": "text/css", ".png": "image/png"}
Apply = Callable[[Scenario], JSON]  # the running table takes a checked draft (blocking)


class Routes:
    """The HTTP handlers (``add_to(app)``); ``timeline`` is a playback's
    :class:`~khsim.sinks.view.playback.Timeline`, ``apply`` what takes a draft to the run."""

    def __init__(
        self,
        checker: DraftChecker,
        save_dir: Path,
        timeline: Timeline | None = None,
        apply: Apply | None = None,
    ) -> None:
        self.checker = checker
        self.save_dir = save_dir
        self.timeline = timeline
        self.apply = apply
        self._timeline_bytes: bytes | None = None
        self._static = resources.files("khsim.sinks.view") / "static"

    def add_to(self, app: web.Application) -> None:
        app.router.add_get("/", self.index)
        app.router.add_get("/static/{name}", self.static_file)
        app.router.add_get("/api/timeline", self.timeline_bytes)
        app.router.add_post("/api/check", self.check)
        app.router.add_post("/api/save", self.save)
        app.router.add_post("/api/apply", self.apply_draft)

    # ------------------------------------------------------------ the page

    async def index(self, request: web.Request) -> web.StreamResponse:
        return self._file("index.html", "text/html")

    async def static_file(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["name"]
        kind = next((v for k, v in STATIC_TYPES.items() if name.endswith(k)), None)
        if kind is None or "/" in name or name.startswith("."):
            raise web.HTTPNotFound()
        return self._file(name, kind)

    def _file(self, name: str, content_type: str) -> web.StreamResponse:
        item = self._static / name
        if not item.is_file():
            raise web.HTTPNotFound()
        return web.Response(
            body=item.read_bytes(),
            content_type=content_type,
            charset="utf-8" if content_type.startswith("text") else None,
            headers={"Cache-Control": "no-cache"},
        )

    async def timeline_bytes(self, request: web.Request) -> web.StreamResponse:
        if self.timeline is None:
            raise web.HTTPNotFound(text="no recording is played back here")
        if self._timeline_bytes is None:
            from khsim.sinks.view.playback import pack_timeline

            self._timeline_bytes = pack_timeline(self.timeline)
        return web.Response(body=self._timeline_bytes, content_type="application/octet-stream")

    # ------------------------------------------------------------ edit mode

    async def _body(self, request: web.Request) -> JSON:
        try:
            body = await request.json()
        except (ValueError, UnicodeDecodeError):
            raise web.HTTPBadRequest(text="expected a JSON body") from None
        except RecursionError:
            raise web.HTTPBadRequest(text="the JSON body is nested too deeply") from None
        if not isinstance(body, dict):
            raise web.HTTPBadRequest(text="expected a JSON object")
        return body

    async def check(self, request: web.Request) -> web.StreamResponse:
        body = await self._body(request)
        try:
            _, text = await self.checker.run(edit.check, body.get("scenario"))
        except ScenarioError as err:
            return web.json_response(edit.error_json(err))
        except KhsimError as err:
            return web.json_response(_file_error(err))
        return web.json_response({"ok": True, "toml": text})

    async def save(self, request: web.Request) -> web.StreamResponse:
        """The draft is checked in the checker's worker (bounded in time), then written
        in another thread: one too slow to check is never written later."""
        body = await self._body(request)
        overwrite = body.get("overwrite", False)
        try:
            path = edit.save_path(body.get("name", ""), self.save_dir, overwrite)
            _, text = await self.checker.run(edit.check, body.get("scenario"))
            loop = asyncio.get_running_loop()
            await loop.run_in_executor(None, edit.write, path, text, overwrite)
        except ScenarioError as err:
            return web.json_response(edit.error_json(err))
        except KhsimError as err:
            return web.json_response(_file_error(err))
        LOG.info("view: scenario saved to %s", path)
        return web.json_response({"ok": True, "path": str(path)})

    async def apply_draft(self, request: web.Request) -> web.StreamResponse:
        """The draft, checked as a save is, goes to the running table (robots put at
        their starts, goals set); what a running world cannot take is said, not done."""
        if self.apply is None:
            return web.json_response(
                {"ok": False, "field": "file", "message": "no running table to apply it to"}
            )
        body = await self._body(request)
        try:
            scenario, _ = await self.checker.run(edit.check, body.get("scenario"))
            loop = asyncio.get_running_loop()
            result = await loop.run_in_executor(None, self.apply, scenario)
        except ScenarioError as err:
            return web.json_response(edit.error_json(err))
        except KhsimError as err:
            return web.json_response(_file_error(err))
        return web.json_response({"ok": True, **result})


def _file_error(err: KhsimError) -> JSON:
    return {"ok": False, "field": "file", "message": str(err)}
