"""The emulated Khepera II BIOS of one robot: serial bytes in, reply lines out.

``Firmware`` composes the line assembler (:mod:`firmware_emu.protocol`), the command
handlers (:mod:`firmware_emu.handlers`) and the motor controller
(:mod:`firmware_emu.motor`). Transports call :meth:`Firmware.feed` from their threads;
the simulation calls :meth:`Firmware.tick` every 10 ms control tick
(``sim.add_tick_callback(fw.tick)``). Both take one lock, so they may run on different
threads.
"""

from __future__ import annotations

import threading

from firmware_emu import decisions, handlers, replies
from firmware_emu.motor import MotorController
from firmware_emu.protocol import LINE_TOO_LONG, LineAssembler
from firmware_emu.robot_io import RobotIO
from firmware_emu.turrets import find_turrets

_TOO_LONG = replies.line_too_long()


class Firmware:
    """One robot's BIOS: protocol, LEDs, extension-bus memory and motor controller."""

    def __init__(self, robot: RobotIO, robot_id: int = 0) -> None:
        self.robot = robot
        self.robot_id = robot_id
        self.motor = MotorController()
        self.memory = bytearray(decisions.EXTENSION_BUS_BYTES)
        self._leds = [False] * decisions.LED_COUNT
        self._lines = LineAssembler()
        self._lock = threading.RLock()
        self.last_tick_time: float | None = None
        # Per reading command (N, O): the last readings and their reply, reused while the
        # robot reports the same readings (see handlers._readings_reply).
        self.reading_replies: dict[str, tuple[tuple[int, ...], bytes]] = {}
        # Turret devices by turret id (1 gripper, 2 camera); empty for a bare robot.
        self.turrets = find_turrets(robot)
        # Counters read 0 at power-on, whatever the world's raw encoders say.
        self.motor.set_counters(robot.encoders, (0, 0))

    @property
    def leds(self) -> tuple[bool, ...]:
        """LED states (index 0 and 1), for renderers."""
        return tuple(self._leds)

    def set_led(self, index: int, on: bool) -> None:
        """Switch one LED (what the L command does)."""
        self._leds[index] = on

    def banner(self) -> bytes:
        """What the robot prints on reset; starts with ``ROM of minirobot KHEPERA``."""
        return replies.banner()

    def feed(self, data: bytes) -> list[bytes]:
        """Bytes from the link; returns the reply lines (each ending CR LF) they complete."""
        with self._lock:
            out: list[bytes] = []
            for line in self._lines.feed(data):
                answer = _TOO_LONG if line is LINE_TOO_LONG else self._answer(line)
                if answer is not None:
                    out.append(answer)
            return out

    def reset_input(self) -> None:
        """Drop a partial input line (e.g. when a client reconnects)."""
        with self._lock:
            self._lines.reset()

    @property
    def pending_input(self) -> int:
        """Bytes of a partial line held (bounded by ``decisions.MAX_LINE_BYTES``)."""
        return self._lines.pending

    def handle_line(self, line: bytes) -> bytes | None:
        """Answer one line given without its terminator; None for a blank line."""
        with self._lock:
            return self._answer(bytes(line))

    def _answer(self, line: bytes) -> bytes | None:
        """``handle_line`` with the lock held."""
        action = handlers.prepare(line)
        if action is None or action.__class__ is bytes:
            return action  # blank, or an error reply
        handler, args = action
        return handler(self, args)

    def tick(self, sim_time: float) -> None:
        """The 10 ms motor-control update: read the encoders, command the wheels."""
        with self._lock:
            self.last_tick_time = sim_time
            left, right = self.motor.tick(self.robot.encoders)
        self.robot.set_wheel_speeds(left, right)
