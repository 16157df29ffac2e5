"""Sampling a running simulation into recorded messages.

A :class:`SimProbe` hooks the simulation's 10 ms control tick and, every ``k``-th tick,
publishes the robots' poses (``/tf``), sensors (with the IR rays drawn for the 3D
view, ``/robots/ir_rays``) and wheel state to its
sinks (a :class:`~khsim.sinks.recording.writer.Recorder`, a live video renderer, ...). Rates
are whole numbers of control ticks counted from t = 0, so the instants sampled are
deterministic.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from khsim.base.body import CONTROL_DT
from khsim.sim.scenario.profile import robot_calibrations
from khsim.sinks.recording import foxglove

if TYPE_CHECKING:
    from khsim.sim.simulation import Simulation

JSON = dict[str, Any]
Sink = Callable[[str, JSON, float], None]


def _every(hz: float) -> int:
    """Control ticks between samples at ``hz`` (0 disables the stream)."""
    return 0 if hz <= 0 else max(1, round(1.0 / (hz * CONTROL_DT)))


class SimProbe:
    """Publishes a simulation's robot state at fixed rates to ``sinks``.

    ``sim`` is a :class:`khsim.sim.simulation.Simulation` (its ``poses()``,
    ``proximity_array()`` and ``ambient_array()`` are read in one call each) or anything
    with ``robots`` whose items have ``pose``, ``encoders``, ``wheel_speeds``,
    ``proximity()`` and ``ambient()``. Sensor streams start at the first sensing tick and
    are off for a simulation built with ``sensing=False`` (reading them would sense on
    demand and so change the run being recorded).
    """

    def __init__(
        self,
        sim: Simulation,
        sinks: list[Sink],
        *,
        pose_hz: float = 50.0,
        sensor_hz: float = 25.0,
        ambient_hz: float = 5.0,
        ir_rays: bool = True,
        ir_ray_hz: float = 12.5,
        wants: Callable[[str], bool] | None = None,
    ) -> None:
        self.sim = sim
        self.robots = list(sim.robots)
        self.ids = list(range(len(self.robots)))
        self.sinks = list(sinks)
        sensing = bool(getattr(sim, "sensing", True))
        self._pose_every = _every(pose_hz)
        self._sensor_every = _every(sensor_hz) if sensing else 0
        self._ambient_every = _every(ambient_hz) if sensing else 0
        self.active = True
        # /robots/ir_rays with every proximity sample at most ``ir_ray_hz`` (default every
        # second one: the lines are for the eye, the readings are on /robots/proximity)
        self.ir_rays = ir_rays
        self._ray_every = max(_every(ir_ray_hz), self._sensor_every) if ir_rays else 0
        self._segments: list | None = None
        # whether a topic's message would be used now (``Publisher.wants``): a message
        # nobody takes (a live view with no viewer) is not even built
        self._wants = wants or _always
        self._sim_poses = getattr(sim, "poses", None)
        self._sim_prox = getattr(sim, "proximity_array", None)
        self._sim_amb = getattr(sim, "ambient_array", None)
        scenario = getattr(sim, "scenario", None)
        has_objects = bool(getattr(scenario, "objects", ()))
        self._sim_objects = getattr(sim, "object_poses", None) if has_objects else None

    def _ray_segments(self) -> list:
        """Each robot's IR rays by reading, from its own IR response (a robot profile's,
        else the built-in fit): built at the first ray message."""
        if self._segments is None:
            scenario = getattr(self.sim, "scenario", None)
            cals = robot_calibrations(scenario) if scenario is not None else []
            cals = cals or [None] * len(self.ids)
            self._segments = [foxglove.ir_ray_segments(c) for c in cals]
        return self._segments

    def attach(self) -> SimProbe:
        """Register on the simulation's control tick (``sim.add_tick_callback``)."""
        self.sim.add_tick_callback(self.on_tick)
        return self

    def detach(self) -> None:
        """Stop sampling (and unregister when the simulation allows it)."""
        self.active = False
        remove = getattr(self.sim, "remove_tick_callback", None)
        if remove is not None:
            with contextlib.suppress(ValueError):
                remove(self.on_tick)

    def on_tick(self, sim_time: float) -> None:
        """The tick callback: samples whatever streams are due at ``sim_time``."""
        if not self.active:
            return
        tick = round(sim_time / CONTROL_DT)
        poses = bool(self._pose_every) and tick % self._pose_every == 0
        sensors = bool(self._sensor_every) and tick % self._sensor_every == 0 and tick > 0
        ambient = bool(self._ambient_every) and tick % self._ambient_every == 0 and tick > 0
        if poses or sensors or ambient:  # (tick > 0: nothing is sensed before the first tick)
            self.sample(sim_time, poses=poses, sensors=sensors, ambient=ambient)

    def sample(
        self, t: float, *, poses: bool = True, sensors: bool = True, ambient: bool = True
    ) -> None:
        """Publish the selected streams now, stamped ``t`` (e.g. once more at the end)."""
        sensors = sensors and bool(self._sensor_every)
        ambient = ambient and bool(self._ambient_every)
        wants = self._wants
        if poses and wants("/tf"):
            self._publish_poses(t)
        if sensors:
            self._publish_sensors(t)
        if ambient and wants("/robots/ambient"):
            self._publish("/robots/ambient", self._readings(t, self._ambient()), t)

    def _publish(self, topic: str, message: JSON, t: float) -> None:
        for sink in self.sinks:
            sink(topic, message, t)

    def _poses(self) -> list[list[float]]:
        if self._sim_poses is not None:
            return self._sim_poses().tolist()
        return [list(r.pose) for r in self.robots]

    def _proximity(self) -> list[list[int]]:
        if self._sim_prox is not None:
            return self._sim_prox().tolist()
        return [list(r.proximity()) for r in self.robots]

    def _ambient(self) -> list[list[int]]:
        if self._sim_amb is not None:
            return self._sim_amb().tolist()
        return [list(r.ambient()) for r in self.robots]

    def _pairs(self, array_method: str, robot_attr: str, kind: type) -> tuple[list, list]:
        """(left list, right list) from ``sim.<array_method>()`` or each robot's attribute."""
        method = getattr(self.sim, array_method, None)
        if method is not None:
            left, right = method().T.tolist()
            return left, right
        pairs = [getattr(r, robot_attr) for r in self.robots]
        return [kind(p[0]) for p in pairs], [kind(p[1]) for p in pairs]

    def _publish_poses(self, t: float) -> None:
        message = foxglove.frame_transforms(t, self.ids, self._poses())
        if self._sim_objects is not None:  # movable objects: their frames follow the robots'
            message["transforms"] += foxglove.object_transforms(t, self._sim_objects().tolist())
        self._publish("/tf", message, t)

    def _readings(self, t: float, values: list[list[int]]) -> JSON:
        return {"timestamp": foxglove.stamp(t), "robots": self.ids, "values": values}

    def _publish_sensors(self, t: float) -> None:
        wants = self._wants
        stamp = foxglove.stamp(t)
        rays = (
            bool(self._ray_every)
            and round(t / CONTROL_DT) % self._ray_every == 0
            and wants("/robots/ir_rays")
        )
        if wants("/robots/proximity") or rays:
            proximity = self._proximity()
            self._publish("/robots/proximity", self._readings(t, proximity), t)
            if rays:
                message = foxglove.ir_rays(t, self.ids, proximity, self._ray_segments())
                self._publish("/robots/ir_rays", message, t)
        if wants("/robots/encoders"):
            left, right = self._pairs("encoders_array", "encoders", int)
            message = {"timestamp": stamp, "robots": self.ids, "left": left, "right": right}
            self._publish("/robots/encoders", message, t)
        if wants("/robots/wheel_speeds"):
            sl, sr = self._pairs("wheel_speeds_array", "wheel_speeds", float)
            message = {"timestamp": stamp, "robots": self.ids, "left_mm_s": sl, "right_mm_s": sr}
            self._publish("/robots/wheel_speeds", message, t)


def _always(_topic: str) -> bool:
    return True
