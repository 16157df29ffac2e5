"""The firmware's serial protocol: line assembly, every command's reply, every error path."""

from __future__ import annotations

import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_emu import decisions
from firmware_emu.firmware import Firmware
from firmware_emu.ideal_robot import IdealRobot, run_ticks
from firmware_emu.protocol import LINE_TOO_LONG, LineAssembler, parse_line

PROTOCOL_ERROR = b"z,Protocol error\r\n"
NOT_FOUND = b"Command not found\r\n"
WELL_FORMED = re.compile(rb"[a-z](,-?\d+(\.\d+)?)*\r\n")


def make() -> tuple[Firmware, IdealRobot]:
    robot = IdealRobot()
    return Firmware(robot), robot


def ask(fw: Firmware, line: bytes) -> bytes:
    replies = fw.feed(line + b"\r")
    assert len(replies) == 1, replies
    return replies[0]


# --- line assembly --------------------------------------------------------------------------


@pytest.mark.parametrize("ending", [b"\r", b"\n", b"\r\n"])
def test_each_line_ending_gives_exactly_one_reply(ending: bytes) -> None:
    fw, _ = make()
    assert fw.feed(b"B" + ending) == [b"b,5.02,5.01\r\n"]
    assert fw.feed(b"H" + ending + b"H" + ending) == [b"h,0,0\r\n", b"h,0,0\r\n"]


def test_blank_lines_and_player_open_sequence_get_no_reply() -> None:
    fw, _ = make()
    assert fw.feed(b"\r\n") == []
    assert fw.feed(b"\r\r\n\n  \t\r") == []
    assert fw.feed(b"\r\nE\r\n") == [b"e,0,0\r\n"]


def test_command_split_over_many_writes() -> None:
    fw, _ = make()
    pieces = [b"G", b",12", b"3,-", b"45", b"\r"]
    out = [fw.feed(p) for p in pieces]
    assert out == [[], [], [], [], [b"g\r\n"]]
    assert fw.feed(b"H\r") == [b"h,123,-45\r\n"]


def test_cr_and_lf_of_one_crlf_split_across_writes() -> None:
    fw, _ = make()
    assert fw.feed(b"B\r") == [b"b,5.02,5.01\r\n"]
    assert fw.feed(b"\nB") == []
    assert fw.feed(b"\n") == [b"b,5.02,5.01\r\n"]


def test_several_commands_in_one_write_answer_in_order() -> None:
    fw, _ = make()
    out = fw.feed(b"W,9,1\rR,1\nL,0,1\r\nQ\rD,1\rB\r")
    assert out == [b"w\r\n", b"r,9\r\n", b"l\r\n", NOT_FOUND, PROTOCOL_ERROR, b"b,5.02,5.01\r\n"]


def test_over_long_line_is_answered_once_and_discarded_to_its_terminator() -> None:
    fw, _ = make()
    assert fw.feed(b"B" * (decisions.MAX_LINE_BYTES + 1)) == [PROTOCOL_ERROR]
    assert fw.pending_input == 0
    assert fw.feed(b"H" * 10_000) == []  # still the same over-long line: silently dropped
    assert fw.pending_input == 0
    assert fw.feed(b"\rB\r") == [b"b,5.02,5.01\r\n"]  # its terminator ends the discard


def test_over_long_complete_line_in_one_write() -> None:
    fw, _ = make()
    long_line = b"D," + b"1" * decisions.MAX_LINE_BYTES
    assert fw.feed(long_line + b"\rB\r") == [PROTOCOL_ERROR, b"b,5.02,5.01\r\n"]


def test_line_of_exactly_the_limit_is_accepted() -> None:
    fw, _ = make()
    line = b"D,1," + b"0" * (decisions.MAX_LINE_BYTES - 5) + b"2"
    assert len(line) == decisions.MAX_LINE_BYTES
    assert fw.feed(line + b"\n") == [b"d\r\n"]


def test_memory_stays_bounded_under_a_flood_without_terminators() -> None:
    assembler = LineAssembler(max_line=64)
    for _ in range(200):
        assembler.feed(b"X" * 997)
        assert assembler.pending <= 64
    assert assembler.feed(b"\nB\n") == [b"B"]


def test_assembler_reports_overflow_marker() -> None:
    assembler = LineAssembler(max_line=4)
    assert assembler.feed(b"ABCDE") == [LINE_TOO_LONG]
    assert assembler.feed(b"FG\nHI\n") == [b"HI"]


def test_non_ascii_bytes_get_protocol_error() -> None:
    fw, _ = make()
    assert fw.feed(b"D,1\xff,1\r") == [PROTOCOL_ERROR]
    assert fw.feed("Dé\r".encode()) == [PROTOCOL_ERROR]
    assert fw.feed(b"\x80\r") == [PROTOCOL_ERROR]
    assert fw.feed(b"B\r") == [b"b,5.02,5.01\r\n"]


def test_reset_input_drops_a_partial_line() -> None:
    fw, _ = make()
    assert fw.feed(b"D,10,1") == []
    fw.reset_input()
    assert fw.pending_input == 0
    assert fw.feed(b"B\r") == [b"b,5.02,5.01\r\n"]


def test_handle_line_answers_one_line() -> None:
    fw, _ = make()
    assert fw.handle_line(b"B") == b"b,5.02,5.01\r\n"
    assert fw.handle_line(b"") is None
    assert fw.handle_line(b"   ") is None


def test_parse_line() -> None:
    parsed = parse_line(b"C,-12,0034")
    assert (parsed.letter, parsed.args) == ("C", (-12, 34))
    assert parse_line(b"H").args == ()
    assert parse_line(b"D10,10").args is None
    assert parse_line(b"D,1,,2").args is None
    assert parse_line(b"D,1, 2").args is None
    assert parse_line(b"D,1.5,2").args is None
    assert parse_line(b"D,--1,2").args is None
    assert parse_line(b"1,2").letter is None
    assert parse_line(b"\xc3\xa9").non_ascii


# --- commands and their replies -------------------------------------------------------------


def test_banner() -> None:
    fw, _ = make()
    assert fw.banner().startswith(b"ROM of minirobot KHEPERA")
    assert fw.banner().endswith(b"\r\n")


def test_b_reply_has_exactly_three_fields() -> None:
    fw, _ = make()
    reply = ask(fw, b"B")
    assert reply == b"b,5.02,5.01\r\n"
    assert len(reply.rstrip(b"\r\n").split(b",")) == 3


@pytest.mark.parametrize(
    "line, reply",
    [
        (b"A,3800,800,100", b"a\r\n"),
        (b"C,100,-100", b"c\r\n"),
        (b"D,5,-5", b"d\r\n"),
        (b"F,3000,20,4000", b"f\r\n"),
        (b"G,1,2", b"g\r\n"),
        (b"J,20,64", b"j\r\n"),
        (b"J,20,64,10,32", b"j\r\n"),
        (b"L,1,1", b"l\r\n"),
        (b"P,100,-100", b"p\r\n"),
        (b"W,255,63", b"w\r\n"),
    ],
)
def test_setting_commands_acknowledge_with_their_lowercase_letter(
    line: bytes, reply: bytes
) -> None:
    fw, _ = make()
    assert ask(fw, line) == reply


def test_reading_commands_reply_formats() -> None:
    fw, robot = make()
    robot.proximity_values = [0, 5, 1023, 2000, -3, 7, 8, 9]
    robot.ambient_values = [500, 499, 50, 51, 52, 53, 54, 55]
    robot.adc_values = [0, 1, 2, 1023, 4, 5]
    assert ask(fw, b"E") == b"e,0,0\r\n"
    assert ask(fw, b"H") == b"h,0,0\r\n"
    assert ask(fw, b"K") == b"k,1,1,0,1,1,0\r\n"
    assert ask(fw, b"N") == b"n,0,5,1023,1023,0,7,8,9\r\n"  # 10-bit, clamped
    assert ask(fw, b"O") == b"o,500,499,50,51,52,53,54,55\r\n"
    assert ask(fw, b"I,3") == b"i,1023\r\n"
    assert ask(fw, b"I,0") == b"i,0\r\n"
    assert ask(fw, b"R,0") == b"r,0\r\n"


def test_extension_bus_memory_write_then_read() -> None:
    fw, _ = make()
    assert ask(fw, b"W,171,63") == b"w\r\n"  # data first, then address
    assert ask(fw, b"W,7,0") == b"w\r\n"
    assert ask(fw, b"R,63") == b"r,171\r\n"
    assert ask(fw, b"R,0") == b"r,7\r\n"
    assert fw.memory[63] == 171 and len(fw.memory) == 64


def test_leds_on_off_toggle() -> None:
    fw, _ = make()
    assert fw.leds == (False, False)
    ask(fw, b"L,0,1")
    assert fw.leds == (True, False)
    ask(fw, b"L,1,2")
    assert fw.leds == (True, True)
    ask(fw, b"L,1,2")
    ask(fw, b"L,0,0")
    assert fw.leds == (False, False)


def test_gains_are_stored() -> None:
    fw, _ = make()
    assert fw.motor.speed_gains == decisions.DEFAULT_SPEED_GAINS == (3800, 800, 100)
    assert fw.motor.position_gains == decisions.DEFAULT_POSITION_GAINS == (3000, 20, 4000)
    ask(fw, b"A,1,2,3")
    ask(fw, b"F,4,5,6")
    assert fw.motor.speed_gains == (1, 2, 3)
    assert fw.motor.position_gains == (4, 5, 6)


def test_j_both_arities() -> None:
    fw, _ = make()
    ask(fw, b"J,30,100")
    assert [(w.profile_max, w.profile_acc) for w in fw.motor.wheels] == [(30, 100), (30, 100)]
    ask(fw, b"J,10,20,40,80")
    assert [(w.profile_max, w.profile_acc) for w in fw.motor.wheels] == [(10, 20), (40, 80)]


def test_turret_command_without_a_turret() -> None:
    fw, _ = make()
    assert ask(fw, b"T,1,B") == PROTOCOL_ERROR
    assert ask(fw, b"T") == PROTOCOL_ERROR


def test_lowercase_letters_are_unknown_like_the_real_bios() -> None:
    fw, _ = make()
    assert ask(fw, b"b") == NOT_FOUND
    assert ask(fw, b"d,1,1") == NOT_FOUND


# --- error paths ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "line",
    [
        b"A,1,2",  # count
        b"A,-1,0,0",  # range
        b"A,32768,0,0",
        b"B,1",
        b"C,1",
        b"C,8388607,0",  # beyond +-(2^23 - 2)
        b"C,0,-8388607",
        b"D,1,2,3",
        b"D,x,1",  # not an integer
        b"D,1.0,1",
        b"D,40000,0",
        b"E,1",
        b"G,2147483648,0",
        b"G,0,-2147483649",
        b"H,0",
        b"I",
        b"I,6",
        b"I,-1",
        b"J,20",
        b"J,20,64,20",
        b"J,128,64",
        b"J,20,0",
        b"K,1",
        b"L,2,1",
        b"L,0,3",
        b"N,0",
        b"O,0",
        b"P,256,0",
        b"P,0,-256",
        b"R,64",
        b"R",
        b"W,256,0",
        b"W,0,64",
        b"W,1",
        b"Hx",
        b"D,",
        b"D,1,",
    ],
)
def test_bad_arguments_get_protocol_error(line: bytes) -> None:
    fw, _ = make()
    assert ask(fw, line) == PROTOCOL_ERROR


@pytest.mark.parametrize("line", [b"Q", b"M,1", b"Z", b"S", b"U", b"1", b",", b"\x00", b"?"])
def test_unknown_letters_get_command_not_found(line: bytes) -> None:
    fw, _ = make()
    assert ask(fw, line) == NOT_FOUND


def test_error_texts_live_in_decisions() -> None:
    assert decisions.ERROR_PROTOCOL + b"\r\n" == PROTOCOL_ERROR
    assert decisions.ERROR_UNKNOWN_COMMAND + b"\r\n" == NOT_FOUND


def test_d_speeds_beyond_127_are_clamped_not_rejected() -> None:
    fw, robot = make()
    assert ask(fw, b"D,500,-500") == b"d\r\n"
    run_ticks(fw, robot, 300)
    assert ask(fw, b"E") == b"e,127,-127\r\n"


# --- property: arbitrary byte streams -------------------------------------------------------

_ALPHABET = list(b"ABCDEFGHIJKLNOPRTWZabdq0123456789,-. \t\r\n") + [0x00, 0x7F, 0x80, 0xFF]


@st.composite
def byte_streams(draw: st.DrawFn) -> list[bytes]:
    """Writes of bytes mostly from the protocol's alphabet, sometimes fully arbitrary."""
    chunk = st.one_of(
        st.lists(st.sampled_from(_ALPHABET), max_size=40).map(bytes),
        st.binary(max_size=300),
    )
    return draw(st.lists(chunk, max_size=8))


def _reply_ok(reply: bytes) -> bool:
    return WELL_FORMED.fullmatch(reply) is not None or reply in (PROTOCOL_ERROR, NOT_FOUND)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(byte_streams())
def test_arbitrary_byte_streams_never_crash_and_answer_well_formed(writes: list[bytes]) -> None:
    fw, robot = make()
    total_replies = 0
    for data in writes:
        out = fw.feed(data)
        assert all(_reply_ok(r) for r in out), out
        assert fw.pending_input <= decisions.MAX_LINE_BYTES
        total_replies += len(out)
        run_ticks(fw, robot, 1)
    # never more replies than lines (terminators) plus over-long reports
    stream = b"".join(writes)
    terminators = stream.count(b"\r") + stream.count(b"\n")
    assert total_replies <= terminators + len(stream) // (decisions.MAX_LINE_BYTES + 1) + 1


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from([b"\r", b"\n", b"\r\n", b" ", b"\t"]), max_size=30))
def test_blank_streams_get_no_reply(pieces: list[bytes]) -> None:
    fw, _ = make()
    assert fw.feed(b"".join(pieces)) == []
