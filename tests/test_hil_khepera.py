"""The planner's Khepera driver: every command against the emulator, and every failure mode
against scripted robots on real ptys (a wrong letter, a wrong field count, a missing CR,
silence, a dead port)."""

from __future__ import annotations

import os
import threading
import time
import tty
from collections.abc import Callable, Iterator

import pytest

from firmware_emu.server import Server
from khsim.sim.scenario import load_scenario
from khsim.sim.simulation import Simulation
from planner.hil.khepera import (
    Khepera,
    KheperaError,
    KheperaErrorReply,
    KheperaGarbled,
    KheperaTimeout,
    MotorStatus,
    parse_reply,
)


@pytest.fixture(scope="module")
def server() -> Iterator[Server]:
    spec = {"arena": {"width": 400, "height": 400}, "robot": [{"start": [200, 200, 90]}]}
    sim = Simulation(load_scenario(spec), seed=2)
    with Server(sim, own_sim=True, transport="inproc", baud=0) as srv:
        yield srv


@pytest.fixture
def robot(server: Server) -> Iterator[Khepera]:
    with Khepera(server.client(0), timeout=2.0) as k:
        yield k
        k.set_speed(0, 0)


def test_every_command_through_the_driver(robot: Khepera) -> None:
    robot.set_speed_pid(3800, 800, 100)
    robot.set_position_pid(3000, 20, 4000)
    assert robot.version() == ("5.02", "5.01")
    robot.set_position(1000, -1000)
    assert robot.read_position() == (1000, -1000)
    robot.set_profile(20, 64)
    robot.set_profile(20, 64, 10, 32)
    robot.set_position_target(1000, -1000)
    status = robot.read_status()
    assert isinstance(status, MotorStatus) and status.left_mode == 0  # position mode
    robot.set_speed(3, -3)
    assert robot.read_status().left_mode == 1  # speed mode (kMatlab's convention)
    left, right = robot.read_speed()
    assert isinstance(left, int) and isinstance(right, int)
    assert 0 <= robot.read_adc(5) <= 1023
    prox, amb = robot.read_proximity(), robot.read_ambient()
    assert len(prox) == len(amb) == 8 and all(0 <= v <= 1023 for v in prox + amb)
    robot.set_led(0, 1)
    robot.set_led(1, 2)
    robot.set_pwm(0, 0)
    robot.write_bus(200, 63)
    assert robot.read_bus(63) == 200
    assert robot.failures == 0


def test_si_conversions(robot: Khepera) -> None:
    robot.set_position_mm(8.0, -16.0)  # 0.08 mm per pulse
    assert robot.read_position() == (100, -200)
    assert robot.read_position_mm() == pytest.approx((8.0, -16.0))
    robot.set_speed_mm_s(0.0, 0.0)
    assert robot.read_speed_mm_s() == (0.0, 0.0)


def test_error_reply_is_raised_as_such(robot: Khepera) -> None:
    with pytest.raises(KheperaErrorReply) as err:
        robot.turret(1, 2)  # no turret fitted
    assert err.value.reply == b"z,Protocol error"
    with pytest.raises(KheperaErrorReply):
        robot.set_profile(20, 0)  # the robot refuses acceleration 0
    assert robot.version() == ("5.02", "5.01")  # and carries on


@pytest.mark.parametrize(
    "call",
    [
        lambda k: k.set_speed(1.5, 0),
        lambda k: k.read_adc(6),
        lambda k: k.set_led(2, 1),
        lambda k: k.set_pwm(256, 0),
        lambda k: k.write_bus(256, 0),
        lambda k: k.set_position_target(2**23, 0),
        lambda k: k.set_profile(1, 2, 3),
        lambda k: k.set_speed(True, 0),
    ],
)
def test_bad_arguments_never_reach_the_robot(robot: Khepera, call: Callable) -> None:
    before = robot.exchanges
    with pytest.raises(ValueError):
        call(robot)
    assert robot.exchanges == before


def test_parse_reply_is_strict() -> None:
    assert parse_reply(b"H", b"h,1,-2\r\n", 2) == [1, -2]
    assert parse_reply(b"D,1,1", b"d\r\n", 0) == []
    assert parse_reply(b"B", b"b,5.02,5.01\r\n", 2, numeric=False) == ["5.02", "5.01"]
    for raw in (
        b"h,1,2\n",
        b"h,1,2",
        b"h,1\r\n",
        b"h,1,2,3\r\n",
        b"e,1,2\r\n",
        b"h,1,x\r\n",
        b"hh,1,2\r\n",
        b"h,1\r,2\r\n",
    ):
        with pytest.raises(KheperaGarbled):
            parse_reply(b"H", raw, 2)
    for raw in (b"z,Protocol error\r\n", b"Command not found\r\n", b"z,Command not found\r\n"):
        with pytest.raises(KheperaErrorReply):
            parse_reply(b"H", raw, 2)


class ScriptedRobot:
    """A raw pty whose far end answers each line with ``answer(line)`` (None: silence)."""

    def __init__(self, answer: Callable[[bytes], bytes | None]) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.port = os.ttyname(slave)
        self._slave = slave  # kept open so the master never sees a hang-up
        self.received = bytearray()
        self._answer = answer
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        line = bytearray()
        while True:
            try:
                data = os.read(self.master, 1024)
            except OSError:
                return
            self.received += data
            for b in data:
                if b in b"\r\n":
                    reply = self._answer(bytes(line)) if line else None
                    line.clear()
                    if reply is not None:
                        os.write(self.master, reply)
                else:
                    line.append(b)

    def settled(self, quiet_s: float = 0.2, limit_s: float = 10.0) -> bytes:
        """What the robot received, once nothing new arrived for ``quiet_s``."""
        end = time.monotonic() + limit_s
        seen = -1
        while len(self.received) != seen and time.monotonic() < end:
            seen = len(self.received)
            time.sleep(quiet_s)
        return bytes(self.received)

    def close(self) -> None:
        os.close(self._slave)
        os.close(self.master)


@pytest.fixture
def scripted() -> Iterator[Callable]:
    robots: list[ScriptedRobot] = []

    def make(answer: Callable[[bytes], bytes | None]) -> ScriptedRobot:
        robots.append(ScriptedRobot(answer))
        return robots[-1]

    yield make
    for r in robots:
        r.close()


def test_silence_is_a_timeout_after_the_retries(scripted: Callable) -> None:
    robot = scripted(lambda line: None)
    with Khepera(robot.port, timeout=0.05, retries=3) as k, pytest.raises(KheperaTimeout):
        k.read_position()
    assert bytes(robot.received) == b"\rH\rH\rH\r"  # the flush, then three tries


@pytest.mark.parametrize(
    "bad", [b"x,1,2\r\n", b"h,1\r\n", b"h,1,2\n", b"h,one,two\r\n", b"h,1,2,3\r\n"]
)
def test_garbled_replies_are_retried_then_raised(scripted: Callable, bad: bytes) -> None:
    robot = scripted(lambda line: bad)
    # a garbled reply returns at once: the long timeout only keeps a starved robot thread
    # (a loaded machine) from turning the garbled reply into a timeout
    with Khepera(robot.port, timeout=5.0, retries=2) as k, pytest.raises(KheperaGarbled):
        k.read_position()
    # a starved robot thread may answer the first try late (the driver, timed out, takes
    # that late reply as the second try's): count once it has read all it was sent
    assert robot.settled().count(b"H\r") == 2


def test_one_garbled_reply_is_recovered_by_a_retry(scripted: Callable) -> None:
    answers = iter([b"h,12\r\n", b"h,1,2\r\n"])
    robot = scripted(lambda line: next(answers, None))  # then silence
    with Khepera(robot.port, timeout=0.5) as k:
        assert k.read_position() == (1, 2)
        assert k.failures == 1


def test_stale_input_is_cleared_before_each_command(scripted: Callable) -> None:
    robot = scripted(lambda line: b"h,3,4\r\n" if line == b"H" else None)
    with Khepera(robot.port, timeout=0.5) as k:
        os.write(robot.master, b"h,9,9\r\nn,1,2\r\n")  # junk from an earlier exchange
        time.sleep(0.05)
        assert k.read_position() == (3, 4)


def test_a_missing_port_is_a_clear_error() -> None:
    with pytest.raises(KheperaError, match="cannot open /dev/khepera-nowhere"):
        Khepera("/dev/khepera-nowhere")
