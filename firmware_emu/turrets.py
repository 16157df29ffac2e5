"""The ``T`` command: a line for an add-on turret, ``T,<id>,<letter>[,<int>...]``,
answered ``t,<id>,<lower-case letter>[,<values>]``.

Turret 1 is the gripper, turret 2 the K213 linear camera. The firmware finds them on its
robot (``robot.turret("gripper")``, ``robot.turret("camera")``); the devices do the
physics, this module only parses, checks and formats. A robot with no turret fitted
answers every ``T`` line as before (``decisions.TURRET_ABSENT_REPLY``); so does a fitted
robot for a turret id it does not carry, and for a bad letter or bad arguments
(``decisions.TURRET_BAD_COMMAND_REPLY``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from firmware_emu import decisions
from firmware_emu.protocol import parse_args
from firmware_emu.replies import EOL

GRIPPER_ID = 1
CAMERA_ID = 2
TURRET_NAMES = {GRIPPER_ID: "gripper", CAMERA_ID: "camera"}
_BYTE = (0, 255)


def find_turrets(robot: Any) -> dict[int, Any]:
    """The turret devices a robot carries, by turret id (empty for a bare robot)."""
    get = getattr(robot, "turret", None)
    if get is None:
        return {}
    found = {tid: get(name) for tid, name in TURRET_NAMES.items()}
    return {tid: dev for tid, dev in found.items() if dev is not None}


def _reply(tid: int, letter: str, values: tuple[int, ...] | list[int] = ()) -> bytes:
    fields = "".join([f",{int(v)}" for v in values])
    return f"t,{tid},{letter.lower()}{fields}".encode("ascii") + EOL


def _bad() -> bytes:
    return decisions.TURRET_BAD_COMMAND_REPLY + EOL


def _absent() -> bytes:
    return decisions.TURRET_ABSENT_REPLY + EOL


# Per turret: letter -> (allowed argument ranges by count, handler(device, args) -> values)
Spec = tuple[dict[int, tuple[tuple[int, int], ...]], Callable[[Any, tuple[int, ...]], list[int]]]


def _ack(
    fn: Callable[[Any, tuple[int, ...]], object],
) -> Callable[[Any, tuple[int, ...]], list[int]]:
    def run(dev: Any, args: tuple[int, ...]) -> list[int]:
        fn(dev, args)
        return []

    return run


def _h(dev: Any, args: tuple[int, ...]) -> list[int]:
    return [dev.finger_state() if args[0] == 0 else dev.arm_position()]


GRIPPER: dict[str, Spec] = {
    "B": ({0: ()}, lambda dev, a: [dev.version()]),
    "D": ({1: ((0, 1),)}, _ack(lambda dev, a: dev.set_fingers(bool(a[0])))),
    "E": ({1: (_BYTE,)}, _ack(lambda dev, a: dev.set_arm(a[0]))),
    "F": ({0: ()}, lambda dev, a: [dev.resistivity()]),
    "G": ({0: ()}, lambda dev, a: [dev.barrier()]),
    "H": ({1: ((0, 1),)}, _h),
    "J": ({0: ()}, lambda dev, a: [dev.jumpers()]),
}

_PIXELS = 64
CAMERA: dict[str, Spec] = {
    "B": ({0: ()}, lambda dev, a: [dev.version()]),
    "L": ({0: ()}, lambda dev, a: list(divmod(dev.light_intensity(), 256))),
    "M": ({0: ()}, lambda dev, a: _mean_pairs(dev.image())),
    "N": ({0: ()}, lambda dev, a: dev.image()),
    "O": ({0: ()}, lambda dev, a: [_argmax(dev.image())]),
    "P": ({0: ()}, lambda dev, a: [_argmin(dev.image())]),
    "Q": ({1: ((0, _PIXELS - 8),)}, lambda dev, a: dev.image()[a[0] : a[0] + 8]),
    "R": ({1: ((0, _PIXELS - 16),)}, lambda dev, a: dev.image()[a[0] : a[0] + 16]),
    "S": ({0: ()}, lambda dev, a: dev.image()[::2]),
    "T": ({0: ()}, lambda dev, a: dev.image()[::4]),
    "U": ({1: (decisions.CAMERA_PERIOD_RANGE,)}, _ack(lambda dev, a: dev.set_period(a[0]))),
}
TABLES = {GRIPPER_ID: GRIPPER, CAMERA_ID: CAMERA}


def _mean_pairs(image: list[int]) -> list[int]:
    """The 32-pixel image: each value the mean of two neighbours (rounded down)."""
    return [(image[i] + image[i + 1]) // 2 for i in range(0, len(image), 2)]


def _argmax(image: list[int]) -> int:
    """Index of the brightest pixel (the leftmost of equals)."""
    return max(range(len(image)), key=lambda i: (image[i], -i))


def _argmin(image: list[int]) -> int:
    """Index of the darkest pixel (the leftmost of equals)."""
    return min(range(len(image)), key=lambda i: (image[i], i))


def answer(turrets: dict[int, Any], line: bytes) -> bytes:
    """The reply to one ``T`` line (``line`` without its terminator)."""
    if not turrets:
        return _absent()
    fields = line[1:].split(b",")
    # fields[0] is what follows "T" before the first comma: it must be empty
    if len(fields) < 3 or fields[0] != b"" or not fields[1].isdigit():
        return _bad()
    tid = int(fields[1])
    device = turrets.get(tid)
    if device is None:
        return _absent()
    letter = fields[2].decode("ascii", "replace")
    if decisions.ACCEPT_LOWERCASE_COMMANDS:
        letter = letter.upper()
    spec = TABLES[tid].get(letter)
    if spec is None or len(letter) != 1:
        return _bad()
    rest = b"," + b",".join(fields[3:]) if len(fields) > 3 else b""
    args = parse_args(rest)
    ranges, handler = spec
    if args is None or len(args) not in ranges:
        return _bad()
    if not all(lo <= v <= hi for v, (lo, hi) in zip(args, ranges[len(args)], strict=True)):
        return _bad()
    return _reply(tid, letter, handler(device, args))
