"""The browser page's facts come from the server's hello (one source each): the robot's body
from khsim.base.body and the robots' colours from khsim.base.palette's rule, whose numbers
the hello carries. Checked against the real view server on loopback."""

from __future__ import annotations

import asyncio
import colorsys
import json
from pathlib import Path

import aiohttp

from khsim.base import body
from khsim.base.palette import robot_color_rgb
from khsim.sinks.view.server import ViewServer


def _hello(tmp_path: Path) -> dict:
    srv = ViewServer("edit", port=0, save_dir=tmp_path)
    srv.start()
    try:

        async def go() -> dict:
            url = srv.base_url.replace("http://", "ws://") + f"ws?token={srv.access.token}"
            async with aiohttp.ClientSession() as s, s.ws_connect(url) as ws:
                return json.loads((await ws.receive(timeout=30)).data)

        return asyncio.run(go())
    finally:
        srv.close()


def _page_rgb(palette: dict, i: int) -> tuple[float, ...]:
    """view.js's robotRGB before rounding, from the hello's numbers only."""
    base = palette["base_rgb"]
    if i < len(base):
        return tuple(base[i])
    hue = (i * palette["golden"]) % 1.0
    return colorsys.hsv_to_rgb(hue, palette["saturation"], palette["value"])


def test_the_hello_carries_the_body_and_the_palette_the_page_draws_with(tmp_path: Path) -> None:
    hello = _hello(tmp_path)
    assert hello["type"] == "hello"
    assert hello["body"]["radius_mm"] == body.BODY_RADIUS_MM
    assert hello["body"]["ir_direction_deg"] == list(body.IR_DIRECTION_DEG)
    # every robot's colour, the ten named ones and the golden-ratio hues past them
    for i in range(40):
        assert _page_rgb(hello["palette"], i) == robot_color_rgb(i), i
