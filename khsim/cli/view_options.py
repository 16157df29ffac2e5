"""``--view [PORT]`` for ``serve``, ``run`` and ``drive``: the browser view as a live sink
of the run's one publish path (a provider of
:data:`khsim.cli.commands._record_options.SINK_PROVIDERS`).

::

    add_arguments(parser)                          # --view [PORT]
    with open_sinks(args, scenario=sc, server=srv, sim=sim) as sinks:
        ...                                        # [] when --view is not given

The URL is printed when the server is up (``view: URL``, or ``{"url": URL}`` with
``--json``), before anything else the command prints about the run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from khsim.base import argtypes
from khsim.sinks.view import DEFAULT_PORT
from khsim.sinks.view.control import MAX_SPEED, MIN_SPEED

if TYPE_CHECKING:
    from khsim.cli.commands._record_options import RunServer
    from khsim.sim.scenario import Scenario
    from khsim.sim.simulation import Simulation
    from khsim.sinks.steering import Steering

# (the server, aiohttp and the controls are imported only when --view is given: every
# khsim command line builds this option)

DEFAULT_HOST = "127.0.0.1"


port_number = argtypes.tcp_port  # 0 picks a free port


class _SpeedOrMax(argtypes.Bounded):
    """argparse type: ``max`` (None: as fast as it goes) or X times real time."""

    def __call__(self, text: str) -> float | None:
        if text.strip().lower() == "max":
            return None
        return super().__call__(text)

    def range_text(self) -> str:
        return super().range_text() + " or max"


view_speed = _SpeedOrMax(float, MIN_SPEED, MAX_SPEED)


def add_speed_argument(parser: argparse.ArgumentParser) -> None:
    """``--view-speed X|max``: the pace of a viewed run that has no clock of its own."""
    parser.add_argument(
        "--view-speed",
        type=view_speed,
        default=1.0,
        metavar="X|max",
        help="with a page: pace a run without a wall clock of its own (khsim run, the "
        "virtual clock) at X times real time, %(type)s (default 1; + and - change it)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--view [PORT]`` and ``--view-speed``."""
    add_speed_argument(parser)
    parser.add_argument(
        "--view",
        nargs="?",
        type=port_number,
        const=DEFAULT_PORT,
        default=None,
        metavar="PORT",
        help=f"show the run in a browser at http://127.0.0.1:PORT/, %(type)s (default "
        f"{DEFAULT_PORT}; 0 picks a free port)",
    )


class LiveView:
    """A running view of one run: its state, controls, server and sink."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        server: RunServer | None = None,
        steering: Steering | None = None,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        speed: float | None = 1.0,
    ) -> None:
        from khsim.sinks.view.control import Controls, LoopControls, ServerControls
        from khsim.sinks.view.server import ViewServer
        from khsim.sinks.view.sink import ViewSink
        from khsim.sinks.view.state import LiveState

        self.state = LiveState(scenario)
        if server is not None and hasattr(server, "clock"):  # a firmware server
            from khsim.integration.autopilot import Autopilot

            controls: Controls = ServerControls(server, scenario, steering, speed, Autopilot)
        elif server is not None and hasattr(server, "step_ticks"):  # a run loop's control
            controls = LoopControls(server, scenario)
        else:
            controls = Controls(scenario, steering)
        self.controls = controls
        self.server = ViewServer("live", state=self.state, controls=controls, host=host, port=port)
        autopilot = getattr(controls, "autopilot", None)
        if autopilot is not None:  # the planner started from the page: its waypoints drawn
            autopilot.on_step = self._planner_step
        self.sink = ViewSink(self.state, self.server.notify, self.server.run_ended)
        self.sink.autopilot = autopilot

    def _planner_step(self, step: int, positions: Any, waypoints: Any, info: dict) -> None:
        self.state.planner_steps(step, waypoints, str(info.get("optimiser", "")))
        self.server.notify("planner")

    def start(self) -> str:
        try:
            return self.server.start()
        except BaseException:
            self.controls.close()
            raise

    def close(self) -> None:
        self.controls.close()
        self.server.close()


@contextlib.contextmanager
def open_sinks(
    args: argparse.Namespace,
    *,
    scenario: Scenario,
    server: RunServer | None = None,
    sim: Simulation | None = None,
) -> Iterator[list[Any]]:
    """The view's sink when ``--view`` is given (else none), served while the block runs."""
    port = getattr(args, "view", None)
    if port is None:
        yield []
        return
    view = LiveView(
        scenario,
        server=server,
        steering=getattr(args, "steering", None),
        host=getattr(args, "view_host", DEFAULT_HOST),
        port=port,
        speed=getattr(args, "view_speed", 1.0),
    )
    announce(
        view.start(),
        bool(getattr(args, "json", False)),
        view.server.host,
        open_browser=bool(getattr(args, "view_open", False)),
    )
    try:
        yield [view.sink]
    finally:
        view.close()


def announce(
    url: str, as_json: bool, host: str = DEFAULT_HOST, *, open_browser: bool = False
) -> None:
    """Print where the page is (first, before what the command prints of its run), with
    its session token; warn on stderr when ``host`` is not a loopback address; with
    ``open_browser`` (``khsim view --open``), open that URL in the user's browser."""
    from khsim.sinks.view.access import exposure_warning

    print(json.dumps({"url": url}) if as_json else f"view: {url}", flush=True)
    warning = exposure_warning(host)
    if warning:
        print(warning, file=sys.stderr, flush=True)
    if open_browser:
        import webbrowser

        if not webbrowser.open(url):
            print("khsim: warning: no browser could be opened: open the URL above", file=sys.stderr)
