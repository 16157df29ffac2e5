"""The firmware's fast paths give exactly the slow paths' answers, and stay bounded."""

from __future__ import annotations

from firmware_emu import decisions, handlers
from firmware_emu.firmware import Firmware
from firmware_emu.ideal_robot import IdealRobot
from firmware_emu.protocol import LINE_TOO_LONG, LineAssembler

PROTOCOL_ERROR = b"z,Protocol error\r\n"


def test_reading_reply_follows_every_change_of_the_readings() -> None:
    robot = IdealRobot()
    fw = Firmware(robot)
    robot.proximity_values = [1, 2, 3, 4, 5, 6, 7, 8]
    assert fw.feed(b"N\r") == [b"n,1,2,3,4,5,6,7,8\r\n"]
    assert fw.feed(b"N\r") == [b"n,1,2,3,4,5,6,7,8\r\n"]  # same readings: same reply
    robot.proximity_values = [1, 2, 3, 4, 5, 6, 7, 9]  # one value changes
    assert fw.feed(b"N\r") == [b"n,1,2,3,4,5,6,7,9\r\n"]
    robot.proximity_values = [-4, 2000, 3.9, 4, 5, 6, 7, 9]  # clamped and truncated
    assert fw.feed(b"N\r") == [b"n,0,1023,3,4,5,6,7,9\r\n"]
    robot.ambient_values = [500] * 8  # O has its own remembered reply
    assert fw.feed(b"O\rN\r") == [b"o" + b",500" * 8 + b"\r\n", b"n,0,1023,3,4,5,6,7,9\r\n"]


def test_two_robots_with_different_readings_never_share_a_reply() -> None:
    near, far = IdealRobot(), IdealRobot()
    near.proximity_values = [900] * 8
    far.proximity_values = [10] * 8
    fw_near, fw_far = Firmware(near), Firmware(far)
    assert fw_near.feed(b"N\r") == [b"n" + b",900" * 8 + b"\r\n"]
    assert fw_far.feed(b"N\r") == [b"n" + b",10" * 8 + b"\r\n"]


def test_remembered_parses_stay_bounded_and_right() -> None:
    fw = Firmware(IdealRobot())
    for i in range(handlers.PREPARED_LINES + 50):  # more distinct lines than remembered
        assert fw.feed(b"W,%d,%d\r" % (i % 256, i % 64)) == [b"w\r\n"]
        assert len(handlers._prepared) <= handlers.PREPARED_LINES
    assert fw.feed(b"R,%d\r" % ((handlers.PREPARED_LINES + 49) % 64)) == [
        b"r,%d\r\n" % ((handlers.PREPARED_LINES + 49) % 256)
    ]
    assert fw.feed(b"W,256,0\r") == [PROTOCOL_ERROR]  # an error is remembered as an error
    assert fw.feed(b"W,256,0\r") == [PROTOCOL_ERROR]


def test_handle_line_takes_a_bytearray() -> None:
    fw = Firmware(IdealRobot())
    assert fw.handle_line(bytearray(b"H")) == b"h,0,0\r\n"
    assert fw.feed(bytearray(b"H\r")) == [b"h,0,0\r\n"]


def test_single_line_fast_path_matches_the_general_one() -> None:
    limit = decisions.MAX_LINE_BYTES
    for data in (b"B\r", b"B\n", b"\r", b"B" * limit + b"\r", b"B" * (limit + 1) + b"\n"):
        fast = LineAssembler().feed(data)  # bytes, empty buffer: the fast path
        general = LineAssembler().feed(bytearray(data))  # the general path
        assert fast == general
    assert LineAssembler().feed(b"B" * (limit + 1) + b"\r") == [LINE_TOO_LONG]
    held = LineAssembler()
    assert held.feed(b"D,1") == []
    assert held.feed(b",2\r") == [b"D,1,2"]  # a held partial line is not skipped
