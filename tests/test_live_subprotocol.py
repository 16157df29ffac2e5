"""Which WebSocket subprotocols the live server accepts (docs/live.md, "Which viewers
connect"): foxglove-sdk's handshake takes ``foxglove.sdk.v1`` and answers HTTP 400 to a
client offering only the older ``foxglove.websocket.v1`` (Foxglove Studio 1.x, Lichtblick
up to 1.21). A client offering both, as newer Lichtblick builds do, gets ``foxglove.sdk.v1``.
If a foxglove-sdk upgrade changes this, these tests say so and the docs need updating."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from live_helpers import live_run
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect


def test_only_the_old_subprotocol_is_refused_with_400(tmp_path: Path) -> None:
    with live_run(tmp_path) as run:
        with pytest.raises(InvalidStatus) as refused:
            connect(run.url, subprotocols=["foxglove.websocket.v1"], open_timeout=10)
        assert refused.value.response.status_code == 400
        assert b"sec-websocket-protocol" in refused.value.response.body


@pytest.mark.parametrize(
    "offered", [["foxglove.sdk.v1"], ["foxglove.websocket.v1", "foxglove.sdk.v1"]]
)
def test_a_client_offering_the_sdk_subprotocol_connects(tmp_path: Path, offered) -> None:
    with live_run(tmp_path) as run, connect(run.url, subprotocols=offered, open_timeout=10) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        assert json.loads(ws.recv(timeout=10))["op"] == "serverInfo"
