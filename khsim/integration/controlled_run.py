"""World, emulators and a built-in controller in one process: ``khsim run SCENARIO
--controller NAME``.

As :mod:`khsim.integration.planned_run` does for the planner: the emulator server runs on the virtual
clock and serves every robot over a pty (or the in-process transport), served inline in
the controller's thread; the controller drives those links and nothing else. The world is
only judged at the end: for ``forage``, how many objects lie in the nest (within
``NEST_RADIUS_MM`` of the scenario's first lamp, on the table).

A controller is a function ``(drivers, stop) -> result`` where ``drivers`` are
:class:`planner.hil.khepera.Khepera` objects, one per robot, and ``stop()`` says when the
simulated time is up; ``CONTROLLERS`` names the built-in ones.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from khsim.base.errors import KhsimError
from khsim.base.pacing import DEFAULT_BAUD
from khsim.sim.scenario.model import NEST_RADIUS_MM, Scenario


def _forage(drivers: list[Any], stop: Callable[[], bool]) -> Any:
    from planner.hil.forage import forage

    return forage(drivers, stop)


CONTROLLERS: dict[str, Callable[[list[Any], Callable[[], bool]], Any]] = {"forage": _forage}


@dataclass
class ControlledRun:
    """What :func:`run_controlled` returns."""

    controller: str
    sim_time: float
    poses: np.ndarray  # (n, 3) true robot poses at the end
    objects: np.ndarray  # (k, 4) true object poses at the end
    delivered: int | None  # objects in the nest (None: the scenario has no lamp)
    exchanges: int
    result: Any = None

    def summary(self) -> dict[str, Any]:
        return {
            "controller": self.controller,
            "sim_time_s": round(self.sim_time, 3),
            "exchanges": self.exchanges,
            "delivered": self.delivered,
            "objects": len(self.objects),
            "final_object_poses_mm": [
                [round(float(v), 2) for v in row[:3]] for row in self.objects
            ],
        }


def delivered(scenario: Scenario, objects: np.ndarray) -> int | None:
    """Objects standing on the table within ``NEST_RADIUS_MM`` of the first lamp."""
    if not scenario.lights:
        return None
    nx, ny = scenario.lights[0].position
    count = 0
    for spec, (x, y, z, _) in zip(scenario.objects, objects.tolist(), strict=True):
        on_table = abs(z - 0.5 * spec.height) < 1.0
        count += on_table and math.hypot(x - nx, y - ny) <= NEST_RADIUS_MM
    return count


def _stop_rule(
    server: Any, scenario: Scenario, seconds: float, until_delivered: int | None
) -> Callable[[], bool]:
    """When a controlled run ends: after ``seconds``, or (checked once a simulated second)
    with ``until_delivered`` objects in the nest."""
    if until_delivered is None:
        return lambda: server.sim_time() >= seconds
    next_check = [0.0]

    def stop() -> bool:
        t = server.sim_time()
        if t >= seconds:
            return True
        if t < next_check[0]:
            return False
        next_check[0] = math.floor(t) + 1.0
        objects = server.call(lambda sim: sim.object_poses())
        return (delivered(scenario, objects) or 0) >= until_delivered

    return stop


def run_controlled(
    scenario: Scenario,
    controller: str,
    *,
    seconds: float,
    transport: str = "pty",
    baud: int = DEFAULT_BAUD,
    seed: int = 0,
    timeout: float = 2.0,
    record: Any = None,
    until_delivered: int | None = None,
) -> ControlledRun:
    """Serve ``scenario`` inline on the virtual clock and run ``controller`` for
    ``seconds`` of simulated time over its serial links. ``record(sim, server)`` as in
    :func:`khsim.integration.planned_run.run_planned`. ``until_delivered``: end earlier,
    at the first whole simulated second with that many objects in the nest."""
    from firmware_emu.inline import InlinePort
    from firmware_emu.server import Server
    from khsim.integration.planned_run import check_transport
    from planner.hil.khepera import Khepera, open_port

    if controller not in CONTROLLERS:
        raise KhsimError(f"unknown controller {controller!r} (built in: {', '.join(CONTROLLERS)})")
    check_transport(transport)
    if until_delivered is not None and not scenario.lights:
        raise KhsimError(f"{scenario.name} has no lamp, so no nest to deliver to")
    if until_delivered is not None and not 0 < until_delivered <= len(scenario.objects):
        raise KhsimError(
            f"{until_delivered} objects to deliver, but {scenario.name} has {len(scenario.objects)}"
        )
    server = Server.from_scenario(
        scenario, seed=seed, transport=transport, baud=baud, clock="virtual", window=0.0
    )
    with contextlib.ExitStack() as stack:
        stack.callback(server.close)
        session = stack.enter_context(record(server.sim, server)) if record else None
        stack.callback(server.stop)
        server.start_inline()
        drivers = []
        for i, port in enumerate(server.ports):
            raw = (
                server.client(i, timeout)
                if transport == "inproc"
                else open_port(port, baud, timeout)
            )
            link = stack.enter_context(InlinePort(raw, server, i))
            drivers.append(stack.enter_context(Khepera(link, baud=baud, timeout=timeout)))
        stop = _stop_rule(server, scenario, seconds, until_delivered)
        result = CONTROLLERS[controller](drivers, stop)
        poses, objects, t = server.call(lambda sim: (sim.poses(), sim.object_poses(), sim.time))
        run = ControlledRun(
            controller,
            t,
            poses,
            objects,
            delivered(scenario, objects),
            sum(d.exchanges for d in drivers),
            result,
        )
        if session is not None:
            scalars = {k: v for k, v in run.summary().items() if not isinstance(v, list)}
            session.recorder.metrics(float(t), scalars, [])
    return run
