"""One handler per command letter, and the table of argument counts and ranges.

A handler gets the firmware and already-validated integer arguments and returns the reply
line. :func:`dispatch` validates the arguments against :data:`COMMANDS` first.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from firmware_emu import decisions, replies, turrets
from firmware_emu.protocol import is_blank, parse_line

if TYPE_CHECKING:
    from firmware_emu.firmware import Firmware

Range = tuple[int, int]
Handler = Callable[["Firmware", tuple[int, ...]], bytes]
# What a line asks for: None (blank: no reply), a fixed reply (an error), or a call.
Action = tuple[Handler, tuple[int, ...]] | bytes | None
PREPARED_LINES = 4096  # distinct lines whose parse is remembered (then forgotten at once)

_GAINS = (decisions.GAIN_RANGE,) * 3
_POSITION = (-decisions.POSITION_TARGET_LIMIT, decisions.POSITION_TARGET_LIMIT)
_BYTE = (0, 255)
_ADDRESS = (0, decisions.EXTENSION_BUS_BYTES - 1)
_PROFILE = (decisions.J_MAX_SPEED_RANGE, decisions.J_ACC_RANGE)


def _reading(value: int) -> int:
    """A 10-bit sensor value as the BIOS reports it."""
    return max(0, min(1023, int(value)))


def _readings_reply(fw: Firmware, letter: str, fmt: bytes, values: list[int]) -> bytes:
    """The reply of 8 readings, each clamped to 0..1023.

    Readings change once per 20 ms sensing tick while a client may poll far more often,
    so the last reply per letter is kept with its readings and reused while they hold.
    """
    values = tuple(values)
    last = fw.reading_replies.get(letter)
    if last is not None and last[0] == values:
        return last[1]
    if len(values) != 8:  # not a RobotIO; answer as well as possible
        answer = replies.reply(letter, [_reading(v) for v in values])
    elif min(values) < 0 or max(values) > 1023:
        answer = fmt % tuple([_reading(v) for v in values])
    else:
        answer = fmt % values  # %d truncates towards zero like int()
    fw.reading_replies[letter] = (values, answer)
    return answer


# Replies without values, and %-formats of the hot readings, built once.
_ACK = {letter: replies.reply(letter) for letter in "acdfgjlpw"}
_N_FORMAT = replies.readings_format("n", 8)
_O_FORMAT = replies.readings_format("o", 8)
_H_FORMAT = replies.readings_format("h", 2)
_VERSION = replies.version()


def _set_speed_gains(fw: Firmware, args: tuple[int, ...]) -> bytes:
    fw.motor.speed_gains = (args[0], args[1], args[2])
    return _ACK["a"]


def _version(fw: Firmware, args: tuple[int, ...]) -> bytes:
    return _VERSION


def _move_to(fw: Firmware, args: tuple[int, ...]) -> bytes:
    fw.motor.move_to(fw.robot.encoders, args[0], args[1])
    return _ACK["c"]


def _set_speed(fw: Firmware, args: tuple[int, ...]) -> bytes:
    fw.motor.set_speed(args[0], args[1])
    return _ACK["d"]


def _read_speed(fw: Firmware, args: tuple[int, ...]) -> bytes:
    return replies.reply("e", fw.motor.measured_speeds())


def _set_position_gains(fw: Firmware, args: tuple[int, ...]) -> bytes:
    fw.motor.position_gains = (args[0], args[1], args[2])
    return _ACK["f"]


def _set_counters(fw: Firmware, args: tuple[int, ...]) -> bytes:
    fw.motor.set_counters(fw.robot.encoders, (args[0], args[1]))
    return _ACK["g"]


def _read_counters(fw: Firmware, args: tuple[int, ...]) -> bytes:
    return _H_FORMAT % fw.motor.counters(fw.robot.encoders)


def _read_adc(fw: Firmware, args: tuple[int, ...]) -> bytes:
    return replies.reply("i", (_reading(fw.robot.adc(args[0])),))


def _set_profile(fw: Firmware, args: tuple[int, ...]) -> bytes:
    if len(args) == 2:
        args = args + args  # one profile for both wheels
    fw.motor.set_profile(args[0], args[1], args[2], args[3])
    return _ACK["j"]


def _status(fw: Firmware, args: tuple[int, ...]) -> bytes:
    return replies.reply("k", fw.motor.status(fw.robot.encoders))


def _led(fw: Firmware, args: tuple[int, ...]) -> bytes:
    led, action = args
    fw.set_led(led, not fw.leds[led] if action == 2 else bool(action))
    return _ACK["l"]


def _proximity(fw: Firmware, args: tuple[int, ...]) -> bytes:
    return _readings_reply(fw, "n", _N_FORMAT, fw.robot.proximity())


def _ambient(fw: Firmware, args: tuple[int, ...]) -> bytes:
    return _readings_reply(fw, "o", _O_FORMAT, fw.robot.ambient())


def _set_pwm(fw: Firmware, args: tuple[int, ...]) -> bytes:
    fw.motor.set_pwm(args[0], args[1])
    return _ACK["p"]


def _read_bus(fw: Firmware, args: tuple[int, ...]) -> bytes:
    return replies.reply("r", (fw.memory[args[0]],))


def _write_bus(fw: Firmware, args: tuple[int, ...]) -> bytes:
    data, address = args
    fw.memory[address] = data
    return _ACK["w"]


def _turret(fw: Firmware, args: tuple) -> bytes:
    if not fw.turrets or not args:
        return replies.turret_absent()
    return turrets.answer(fw.turrets, args[0])


@dataclass(frozen=True)
class CommandSpec:
    """What a command letter accepts: per allowed argument count, each argument's range."""

    handler: Handler
    arities: dict[int, tuple[Range, ...]]
    any_arguments: bool = False  # T: the text is passed on unparsed

    def accepts(self, args: tuple[int, ...] | None) -> bool:
        """True if ``args`` has an allowed count and every value is in its range."""
        if self.any_arguments:
            return True
        if args is None or len(args) not in self.arities:
            return False
        ranges = self.arities[len(args)]
        return all(low <= value <= high for value, (low, high) in zip(args, ranges, strict=True))


COMMANDS: dict[str, CommandSpec] = {
    "A": CommandSpec(_set_speed_gains, {3: _GAINS}),
    "B": CommandSpec(_version, {0: ()}),
    "C": CommandSpec(_move_to, {2: (_POSITION, _POSITION)}),
    "D": CommandSpec(_set_speed, {2: (decisions.SPEED_ARG_RANGE,) * 2}),
    "E": CommandSpec(_read_speed, {0: ()}),
    "F": CommandSpec(_set_position_gains, {3: _GAINS}),
    "G": CommandSpec(_set_counters, {2: (decisions.COUNTER_RANGE,) * 2}),
    "H": CommandSpec(_read_counters, {0: ()}),
    "I": CommandSpec(_read_adc, {1: ((0, decisions.ADC_CHANNELS - 1),)}),
    "J": CommandSpec(_set_profile, {2: _PROFILE, 4: _PROFILE + _PROFILE}),
    "K": CommandSpec(_status, {0: ()}),
    "L": CommandSpec(_led, {2: ((0, decisions.LED_COUNT - 1), (0, 2))}),
    "N": CommandSpec(_proximity, {0: ()}),
    "O": CommandSpec(_ambient, {0: ()}),
    "P": CommandSpec(_set_pwm, {2: (decisions.PWM_RANGE,) * 2}),
    "R": CommandSpec(_read_bus, {1: (_ADDRESS,)}),
    "T": CommandSpec(_turret, {}, any_arguments=True),
    "W": CommandSpec(_write_bus, {2: (_BYTE, _ADDRESS)}),
}


def dispatch(fw: Firmware, letter: str | None, args: tuple[int, ...] | None) -> bytes:
    """Validate and run one command; return its reply line (or the error line)."""
    action = _validate(letter, args)
    if action.__class__ is bytes:
        return action
    handler, valid_args = action
    return handler(fw, valid_args)


def _validate(letter: str | None, args: tuple[int, ...] | None) -> Action:
    """``(handler, args)`` for a valid command, else its error reply line."""
    spec = COMMANDS.get(letter) if letter is not None else None
    if spec is None:
        return replies.unknown_command()
    if not spec.accepts(args):
        return replies.protocol_error()
    return spec.handler, args if args is not None else ()


def prepare(line: bytes) -> Action:
    """Parse and validate one line (no terminator) into what answering it takes.

    Returns None for a blank line (no reply), the reply line itself for an error, or
    ``(handler, args)``: ``handler(fw, args)`` gives the reply. Parsing depends on the
    line alone, so results are remembered for the last ``PREPARED_LINES`` distinct lines
    (a client repeats a handful of commands: ``N``, ``H``, ``D,10,10``...). The
    decisions (error texts, lower-case letters) are read when a line is first seen: call
    :func:`forget_prepared` after changing them at run time.
    """
    action = _prepared.get(line, _UNKNOWN)
    if action is _UNKNOWN:
        action = _prepare(line)
        if len(_prepared) >= PREPARED_LINES:
            _prepared.clear()
        _prepared[line] = action
    return action


def forget_prepared() -> None:
    """Drop every remembered parse (after a change to :mod:`firmware_emu.decisions`)."""
    _prepared.clear()


def _prepare(line: bytes) -> Action:
    if is_blank(line):
        return None
    parsed = parse_line(line)
    if parsed.non_ascii:
        return replies.non_ascii()
    if parsed.letter == "T":  # the turret's line is passed on whole (its letters, its args)
        return _turret, (bytes(line),)
    return _validate(parsed.letter, parsed.args)


_UNKNOWN = object()
_prepared: dict[bytes, Action] = {}
