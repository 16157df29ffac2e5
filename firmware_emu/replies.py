"""Reply lines as the Khepera II BIOS writes them: lower-case letter, ``,value`` fields, CR LF.

The error texts and the banner are decisions (see :mod:`firmware_emu.decisions`); this
module only formats them.
"""

from __future__ import annotations

from collections.abc import Iterable

from firmware_emu import decisions

EOL = b"\r\n"


def reply(letter: str, values: Iterable[int | str] = ()) -> bytes:
    """``reply("h", (10, -3))`` -> ``b"h,10,-3\\r\\n"``."""
    fields = "".join([f",{value}" for value in values])
    return f"{letter.lower()}{fields}".encode("ascii") + EOL


def readings_format(letter: str, count: int) -> bytes:
    """A ``%``-format for a reply of ``count`` integers: ``b"n,%d,...,%d\\r\\n"``.

    ``readings_format("n", 8) % tuple(values)`` equals ``reply("n", values)`` for ints.
    """
    return letter.lower().encode("ascii") + b",%d" * count + EOL


def protocol_error() -> bytes:
    """Reply to bad arguments: wrong count, out of range, not an integer."""
    return decisions.ERROR_PROTOCOL + EOL


def unknown_command() -> bytes:
    """Reply to a line whose first character is no command letter."""
    return decisions.ERROR_UNKNOWN_COMMAND + EOL


def line_too_long() -> bytes:
    """Reply to a line that outgrew the input buffer."""
    return decisions.ERROR_LINE_TOO_LONG + EOL


def non_ascii() -> bytes:
    """Reply to a line holding bytes >= 0x80."""
    return decisions.ERROR_NON_ASCII + EOL


def turret_absent() -> bytes:
    """Reply to T: no turret is fitted."""
    return decisions.TURRET_ABSENT_REPLY + EOL


def version() -> bytes:
    """The B reply, exactly three fields."""
    return reply("b", (decisions.BIOS_VERSION, decisions.PROTOCOL_VERSION))


def banner() -> bytes:
    """What the robot prints on reset."""
    return decisions.BANNER
