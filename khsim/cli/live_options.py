"""``--live [HOST:]PORT`` and ``--live-wait``: the live Foxglove server as a sink provider
(see ``SINK_PROVIDERS`` in :mod:`khsim.cli.commands._record_options`).

``--live`` alone serves on 127.0.0.1:8765 (Foxglove's default connection); ``--live 0``
picks a free port; ``--live 0.0.0.0:9000`` listens on every interface. The address is
printed before anything else the command prints (``--json``: ``{"live": "ws://..."}``).
``--live-wait`` holds the run until a viewer subscribes, so a short run is not over
before Foxglove has connected. ``--live-no-control`` serves the run to watch only (no
services, no parameters); ``--live-origin ORIGIN`` lets one more web site's pages connect
(:class:`khsim.sinks.live.guard.Origins` lists the others). Off loopback, a warning.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from khsim.sinks.live.guard import origin_text
from khsim.sinks.live.server import DEFAULT_HOST, DEFAULT_PORT, LiveError

if TYPE_CHECKING:
    from khsim.cli.commands._record_options import RunServer
    from khsim.sim.scenario import Scenario
    from khsim.sim.simulation import Simulation
    from khsim.sinks.live.loop_control import LoopControl

WAIT_POLL_S = 0.1


def live_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> ``(host, port)`` (an argparse type)."""
    host, sep, port_text = text.rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not [HOST:]PORT (e.g. 8765, 0 for any free port, 0.0.0.0:8765)"
            + ("; put --live after the scenario" if not sep else "")
        ) from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port {port} is not 0..65535")
    if sep and not host:
        raise argparse.ArgumentTypeError(f"{text!r}: no host before ':'")
    return host, port


live_address.bounded = "[HOST:]PORT, port 0 to 65535"  # (its own range check, for the CLI test)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--live`` and ``--live-wait``."""
    _add_live(
        parser,
        "serve the run live to Foxglove over WebSocket (default 127.0.0.1:8765; "
        "0 picks a free port); see docs/live.md",
    )
    parser.add_argument(
        "--live-wait",
        action="store_true",
        help="with --live: start the run only once a Foxglove viewer has subscribed",
    )
    parser.add_argument(
        "--live-no-control",
        action="store_true",
        help="with --live: watching only, no pause, step, speed-up or teleport from "
        "Foxglove (controls are on by default)",
    )
    _add_origin(parser)


def add_playback_argument(parser: argparse.ArgumentParser) -> None:
    """``khsim replay``'s ``--live [HOST:]PORT`` and ``--live-origin``."""
    _add_live(
        parser,
        "serve the recording to Foxglove with playback controls (play, pause, seek, "
        "speed) until Ctrl-C (default 127.0.0.1:8765; 0 picks a free port)",
    )
    _add_origin(parser)


def _add_origin(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--live-origin",
        action="append",
        type=origin_text,
        default=[],
        metavar="ORIGIN",
        help="with --live: let browser pages of ORIGIN (scheme://host[:port]) connect too, "
        "besides Foxglove's app, file:// and pages on localhost (repeatable; docs/live.md)",
    )


def _add_live(parser: argparse.ArgumentParser, help_text: str) -> None:
    """``--live [HOST:]PORT`` (bare: the default address), with its help."""
    parser.add_argument(
        "--live",
        nargs="?",
        type=live_address,
        const=(DEFAULT_HOST, DEFAULT_PORT),
        default=None,
        metavar="[HOST:]PORT",
        help=help_text,
    )


def serve_playback(args: argparse.Namespace) -> int:
    """``khsim replay RUN.mcap --live``: serve until a stop signal; exit status 0."""
    from khsim.base.signals import call_on_signals
    from khsim.sinks.live.playback import Player

    player = Player(args.recording, *args.live, origins=getattr(args, "live_origin", ()))
    announce(player.url, args)
    if getattr(args, "json", False):
        ready = {"ready": True, "messages": player.index.count, "duration_s": player.duration_s}
        print(json.dumps(ready), flush=True)
    else:
        print(
            f"serving {args.recording}: {player.index.count} messages, "
            f"{player.duration_s:.2f} s (Ctrl-C or SIGTERM to stop)",
            flush=True,
        )
    with call_on_signals(player.stop):
        player.serve()
    if getattr(args, "json", False):
        print(json.dumps({"stopped": True, "sent": player.sent}), flush=True)
    else:
        print(f"stopped: {player.sent} messages sent", flush=True)
    return 0


def loop_control(args: argparse.Namespace, sim: Simulation) -> LoopControl | None:
    """A :class:`~khsim.sinks.live.loop_control.LoopControl` for a loop stepping ``sim`` itself
    (``khsim run``) when anything watches it (``--live``, ``--view``), else None (the loop
    runs as fast as it goes). It is the run's one set of controls: Foxglove's and every
    browser tab's pause, step, pace and teleport go to it. Paced at real time, or at
    ``--view-speed`` when only the browser watches."""
    live, view = getattr(args, "live", None), getattr(args, "view", None)
    if live is None and view is None:
        return None
    from khsim.sinks.live.loop_control import LoopControl

    speedup = getattr(args, "view_speed", 1.0) if live is None else 1.0
    return LoopControl(sim, speedup=speedup)


def controllable(server: RunServer | None) -> bool:
    """Whether ``server`` takes the control calls (a firmware Server or a LoopControl)."""
    return all(hasattr(server, name) for name in ("pause", "resume", "step_ticks", "teleport"))


@contextlib.contextmanager
def open_sinks(
    args: argparse.Namespace,
    *,
    scenario: Scenario,
    server: RunServer | None = None,
    sim: Simulation | None = None,
) -> Iterator[list]:
    """``[FoxgloveSink]`` when ``--live`` was given, else ``[]``; the server stops (its
    viewers disconnected) when the block ends."""
    address = getattr(args, "live", None)
    if address is None:
        yield []
        return
    from khsim.sinks.live.controls import Controls
    from khsim.sinks.live.server import FoxgloveSink, LiveServer

    controls = None
    wanted = not getattr(args, "live_no_control", False)
    if wanted and server is not None and controllable(server):
        controls = Controls(server, robots=len(scenario.robots) if scenario else 0)
    name = f"khsim {scenario.name}" if scenario is not None else "khsim"
    origins = getattr(args, "live_origin", ())
    with LiveServer(*address, name=name, controls=controls, origins=origins) as live:
        announce(live.url, args)
        sink = FoxgloveSink(live)
        if getattr(args, "live_wait", False):
            if hasattr(server, "hold_until"):  # the loop waits, once the run is set up
                server.hold_until(lambda: live.subscriptions > 0, lambda: _say_waiting(args))
            else:
                wait_for_viewer(live, args)
        yield [sink]


def announce(url: str, args: argparse.Namespace) -> None:
    """Say where the live server is (one JSON line with ``--json``); warn on stderr when
    it listens beyond this machine."""
    if getattr(args, "json", False):
        print(json.dumps({"live": url}), flush=True)
    else:
        print(f"live: {url} (Foxglove: Open connection, Foxglove WebSocket)", flush=True)
    host = (getattr(args, "live", None) or (DEFAULT_HOST, 0))[0]
    if not is_loopback(host):
        print(
            f"khsim: warning: --live {host} is not a loopback address: any program that "
            "can reach this machine can watch the run and, unless --live-no-control, "
            "pause, step and teleport it; there is no authentication (browser pages "
            "are held to the allowed origins only; docs/live.md)",
            file=sys.stderr,
            flush=True,
        )


def is_loopback(host: str) -> bool:
    """Whether ``host`` is reached from this machine only (127.0.0.0/8, ::1, localhost)."""
    import ipaddress

    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _say_waiting(args: argparse.Namespace | None) -> None:
    if args is None or not getattr(args, "json", False):
        print("live: waiting for a viewer to subscribe...", file=sys.stderr, flush=True)


def wait_for_viewer(live: Any, args: argparse.Namespace | None = None) -> None:
    """Block until a viewer subscribes to something (Ctrl-C / SIGTERM still stop)."""
    _say_waiting(args)
    while not live.subscriptions:
        time.sleep(WAIT_POLL_S)


__all__ = ["LiveError", "add_arguments", "live_address", "open_sinks"]
