"""Serial line assembly and command parsing: pure, no I/O, no robot.

Bytes from the link go into a :class:`LineAssembler`, which cuts them into lines at CR or
LF (CR LF is a line and an empty line, and empty lines are ignored by the firmware). Its
buffer never holds more than ``MAX_LINE_BYTES``: a longer line is reported once as
:data:`LINE_TOO_LONG` and the rest of it is discarded up to the next terminator.
:func:`parse_line` turns one line into a command letter and integer arguments.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Final

from firmware_emu import decisions


class LineTooLong:
    """Marker for a line that outgrew the input buffer (its bytes were dropped)."""

    def __repr__(self) -> str:
        return "LINE_TOO_LONG"


LINE_TOO_LONG: Final = LineTooLong()

_TERMINATORS = re.compile(rb"[\r\n]")
_ONE_TERMINATOR = (b"\r", b"\n")
_SPACE = b" \t"


class LineAssembler:
    """Cuts a byte stream into lines, holding at most ``max_line`` bytes of a partial line."""

    def __init__(self, max_line: int = decisions.MAX_LINE_BYTES) -> None:
        self._max_line = max_line
        self._buffer = bytearray()
        self._discarding = False

    @property
    def pending(self) -> int:
        """Bytes of a partial line held now (never more than ``max_line``)."""
        return len(self._buffer)

    def reset(self) -> None:
        """Drop any partial line (e.g. when a client reconnects)."""
        self._buffer.clear()
        self._discarding = False

    def feed(self, data: bytes) -> list[bytes | LineTooLong]:
        """Add ``data``; return the lines it completed, without terminators, in order."""
        if (
            data.__class__ is bytes
            and not self._buffer
            and not self._discarding
            and data[-1:] in _ONE_TERMINATOR
            and data.count(b"\r") + data.count(b"\n") == 1
        ):
            # The usual write: exactly one whole line, nothing held from before.
            line = data[:-1]
            return [line if len(line) <= self._max_line else LINE_TOO_LONG]
        pieces = _TERMINATORS.split(bytes(data))
        events: list[bytes | LineTooLong] = []
        for piece in pieces[:-1]:  # each of these was ended by a terminator
            if self._discarding:
                self._discarding = False
                self._buffer.clear()
                continue
            if len(self._buffer) + len(piece) > self._max_line:
                events.append(LINE_TOO_LONG)
            else:
                events.append(bytes(self._buffer) + piece)
            self._buffer.clear()
        self._hold(pieces[-1], events)
        return events

    def _hold(self, tail: bytes, events: list[bytes | LineTooLong]) -> None:
        """Keep the unterminated tail, or report and start discarding if it is too long."""
        if self._discarding:
            return
        if len(self._buffer) + len(tail) > self._max_line:
            events.append(LINE_TOO_LONG)
            self._buffer.clear()
            self._discarding = True
        else:
            self._buffer += tail


@dataclass(frozen=True)
class ParsedLine:
    """One non-blank line: its command letter and its arguments.

    ``letter`` is the upper-case command letter, or ``None`` when the line does not start
    with an accepted letter. ``args`` is ``None`` when the text after the letter is not a
    list of ``,int`` fields. ``non_ascii`` flags bytes >= 0x80 anywhere in the line.
    """

    letter: str | None
    args: tuple[int, ...] | None
    raw: bytes
    non_ascii: bool = False


def is_blank(line: bytes) -> bool:
    """True for a line with nothing but spaces and tabs (it gets no reply)."""
    return not line.strip(_SPACE)


def parse_line(line: bytes) -> ParsedLine:
    """Split a command line (no terminator) into its letter and integer arguments."""
    if not line.isascii():
        return ParsedLine(letter=None, args=None, raw=line, non_ascii=True)
    return ParsedLine(letter=_command_letter(line[:1]), args=parse_args(line[1:]), raw=line)


def _command_letter(first: bytes) -> str | None:
    """The upper-case command letter of a line's first byte, or None."""
    if not first.isalpha():
        return None
    if first.islower() and not decisions.ACCEPT_LOWERCASE_COMMANDS:
        return None
    return first.decode("ascii").upper()


def parse_args(rest: bytes) -> tuple[int, ...] | None:
    """Parse ``,int,int...`` (possibly empty); None if anything else is there."""
    if rest == b"":
        return ()
    if not rest.startswith(b","):
        return None
    fields = rest[1:].split(b",")
    for field in fields:  # each must be -?[0-9]+ (bytes.isdigit is ASCII digits only)
        if not (field.isdigit() or (field[:1] == b"-" and field[1:].isdigit())):
            return None
    return tuple(map(int, fields))
