"""The emulator over real pseudo-terminals, opened with pyserial like a robot's serial port.

Every command's reply format, the error paths, CR/LF variants, split and batched writes,
reopening the port, symlinks and permissions, and six robots at once.
"""

from __future__ import annotations

import os
import re
import stat
import threading
import time

import pytest
import serial

from firmware_emu.server import Server
from khsim.sim.scenario import load_scenario
from khsim.sim.simulation import Simulation

INT = r"-?\d+"


def scenario(n: int) -> dict:
    return {
        "name": f"pty-{n}",
        "arena": {"width": 200.0 * n + 200.0, "height": 400.0},
        "robot": [{"start": [150.0 + 200.0 * i, 200.0, 90.0]} for i in range(n)],
    }


@pytest.fixture
def served(request: pytest.FixtureRequest):
    """A started Server over ptys; parametrise with a dict of Server options."""
    opts = dict(getattr(request, "param", {}))
    n = opts.pop("robots", 1)
    sim = Simulation(load_scenario(scenario(n)), seed=1)
    srv = Server(sim, own_sim=True, **{"transport": "pty", "baud": 0, **opts})
    srv.start()
    yield srv
    srv.close()


def open_port(path: str, timeout: float = 2.0) -> serial.Serial:
    return serial.Serial(path, 9600, stopbits=serial.STOPBITS_TWO, timeout=timeout)


def ask(port: serial.Serial, command: bytes) -> bytes:
    port.write(command)
    return port.read_until(b"\n")


def received(served: Server, needle: bytes) -> threading.Event:
    """An event set once the server has read ``needle`` (watched by its on_exchange hook)."""
    got, seen = bytearray(), threading.Event()

    def hook(robot: int, way: str, data: bytes, *_: float) -> None:  # in the server loop
        if way == "rx":
            got.extend(data)
            if needle in got:
                seen.set()

    served.on_exchange = hook
    return seen


REPLIES = [
    (b"A,3800,800,100\r", rb"a\r\n"),
    (b"B\r", rb"b,5\.02,5\.01\r\n"),
    (b"C,100,-100\r", rb"c\r\n"),
    (b"D,5,-5\r", rb"d\r\n"),
    (b"E\r", rf"e,{INT},{INT}\r\n".encode()),
    (b"F,3000,20,4000\r", rb"f\r\n"),
    (b"G,1000,-1000\r", rb"g\r\n"),
    (b"H\r", rf"h,{INT},{INT}\r\n".encode()),
    (b"I,2\r", rf"i,{INT}\r\n".encode()),
    (b"J,20,64\r", rb"j\r\n"),
    (b"J,20,64,30,32\r", rb"j\r\n"),
    (b"K\r", rf"k,[01],{INT},{INT},[01],{INT},{INT}\r\n".encode()),
    (b"L,1,1\r", rb"l\r\n"),
    (b"N\r", (r"n" + rf",{INT}" * 8 + r"\r\n").encode()),
    (b"O\r", (r"o" + rf",{INT}" * 8 + r"\r\n").encode()),
    (b"P,100,-100\r", rb"p\r\n"),
    (b"W,171,7\r", rb"w\r\n"),
    (b"R,7\r", rb"r,171\r\n"),
    (b"D,0,0\r", rb"d\r\n"),
]


def test_every_command_answers_in_its_format(served: Server) -> None:
    with open_port(served.ports[0]) as port:
        for command, pattern in REPLIES:
            reply = ask(port, command)
            assert re.fullmatch(pattern, reply), (command, reply)


def test_counters_read_back_what_g_set(served: Server) -> None:
    with open_port(served.ports[0]) as port:
        assert ask(port, b"G,123456,-654321\r") == b"g\r\n"
        assert ask(port, b"H\r") == b"h,123456,-654321\r\n"


ERRORS = [
    (b"D,1\r", b"z,Protocol error\r\n"),  # too few arguments
    (b"D,1,2,3\r", b"z,Protocol error\r\n"),  # too many
    (b"D,x,1\r", b"z,Protocol error\r\n"),  # not an integer
    (b"I,9\r", b"z,Protocol error\r\n"),  # channel out of range
    (b"R,64\r", b"z,Protocol error\r\n"),  # address out of range
    (b"Q\r", b"Command not found\r\n"),  # unknown letter
    (b"T,1,2\r", b"z,Protocol error\r\n"),  # no turret fitted
    (b"H\xff\xfe\r", b"z,Protocol error\r\n"),  # non-ASCII
]


def test_error_replies_and_the_robot_carries_on(served: Server) -> None:
    with open_port(served.ports[0]) as port:
        for command, reply in ERRORS:
            assert ask(port, command) == reply, command
            assert ask(port, b"B\r") == b"b,5.02,5.01\r\n"


def test_over_long_line_gets_an_error_and_memory_stays_bounded(served: Server) -> None:
    with open_port(served.ports[0]) as port:
        port.write(b"D" * 5000)  # no terminator at all
        first = port.read_until(b"\n")
        assert first == b"z,Protocol error\r\n"
        port.write(b"\r")
        time.sleep(0.05)
        port.reset_input_buffer()
        assert served.call(lambda sim: served.firmwares[0].pending_input) <= 128
        assert ask(port, b"B\r") == b"b,5.02,5.01\r\n"


@pytest.mark.parametrize("eol", [b"\r", b"\n", b"\r\n"])
def test_cr_lf_variants_give_exactly_one_reply(served: Server, eol: bytes) -> None:
    with open_port(served.ports[0]) as port:
        port.write(b"G,7,8" + eol + b"H" + eol + b"B" + eol)
        assert port.read_until(b"\n") == b"g\r\n"
        assert port.read_until(b"\n") == b"h,7,8\r\n"
        assert port.read_until(b"\n") == b"b,5.02,5.01\r\n"
        port.timeout = 0.2
        assert port.read(1) == b""  # nothing more: no reply to the lone LF of a CR LF


def test_blank_lines_get_no_reply(served: Server) -> None:
    with open_port(served.ports[0]) as port:
        port.write(b"\r\n\r\n\n\r")  # Player sends a lone CR LF on opening
        assert ask(port, b"B\r") == b"b,5.02,5.01\r\n"


def test_command_split_over_many_writes(served: Server) -> None:
    with open_port(served.ports[0]) as port:
        for piece in (b"G", b",1", b"23,", b"-4", b"5", b"\r"):
            port.write(piece)
            port.flush()
            time.sleep(0.005)
        assert port.read_until(b"\n") == b"g\r\n"
        assert ask(port, b"H\r") == b"h,123,-45\r\n"


def test_batched_commands_in_one_write(served: Server) -> None:
    with open_port(served.ports[0]) as port:
        port.write(b"W,9,1\rW,8,2\nR,1\r\nR,2\rB\r")
        got = [port.read_until(b"\n") for _ in range(5)]
        assert got == [b"w\r\n", b"w\r\n", b"r,9\r\n", b"r,8\r\n", b"b,5.02,5.01\r\n"]


def test_reopen_after_vanishing_mid_line(served: Server) -> None:
    path = served.ports[0]
    half_read = received(served, b"D,12")
    with open_port(path) as port:
        assert ask(port, b"W,5,3\r") == b"w\r\n"
        port.write(b"D,12")  # the client dies half way through a command
        port.flush()
        assert half_read.wait(30)  # (bytes still unread at a reopen are a documented limit)
    for _ in range(3):  # close and reopen, again and again
        with open_port(path) as port:
            assert ask(port, b"R,3\r") == b"r,5\r\n"  # not "D,12R,3": the stale half line went
            assert ask(port, b"B\r") == b"b,5.02,5.01\r\n"


@pytest.mark.parametrize("served", [{"baud": 1200}], indirect=True)
def test_reply_pending_for_a_client_that_left_is_not_given_to_the_next(served: Server) -> None:
    path = served.ports[0]
    n_read = received(served, b"N\r")
    with open_port(path) as port:
        port.write(b"N\r")  # its reply takes about 0.4 s at 1200 baud
        port.flush()
        assert n_read.wait(30)  # the server has the command: its reply is pending as we leave
    with open_port(path, timeout=30.0) as port:
        assert ask(port, b"B\r") == b"b,5.02,5.01\r\n"
        assert ask(port, b"B\r") == b"b,5.02,5.01\r\n"  # and no stale "n,..." line after it


@pytest.mark.parametrize("served", [{"baud": 1200}], indirect=True)
def test_a_new_clients_command_read_before_its_open_is_seen_is_answered(
    served: Server,
) -> None:
    """The old client's close wakes the loop, which is held before it reads the master until a
    new client has opened and written: the bytes it then reads are the new client's, so the
    client change must come before them (not after, dropping their queued reply)."""
    path = served.ports[0]
    transport = served.links[0].transport
    read_master = transport._read
    armed, new_client_wrote = threading.Event(), threading.Event()

    def held_read():  # runs in the server loop
        if armed.is_set():
            armed.clear()
            new_client_wrote.wait(30)
        return read_master()

    transport._read = held_read
    with open_port(path) as port:
        assert ask(port, b"W,5,3\r") == b"w\r\n"
        armed.set()
    with open_port(path, timeout=30.0) as port:
        port.write(b"B\r")
        port.flush()
        new_client_wrote.set()
        assert port.read_until(b"\n") == b"b,5.02,5.01\r\n"
        assert ask(port, b"R,3\r") == b"r,5\r\n"


def test_pty_is_raw_and_owner_only(served: Server) -> None:
    mode = os.stat(served.ports[0]).st_mode
    assert stat.S_ISCHR(mode)
    assert stat.S_IMODE(mode) == 0o600
    with open_port(served.ports[0]) as port:
        # raw: no echo of our bytes, no CR -> LF translation on the way in or out
        assert ask(port, b"B\r") == b"b,5.02,5.01\r\n"


def test_links_point_at_the_ptys_and_are_removed(tmp_path) -> None:
    pattern = str(tmp_path / "khepera{i}")
    sim = Simulation(load_scenario(scenario(2)), seed=1)
    srv = Server(sim, own_sim=True, transport="pty", baud=0, link=pattern).start()
    try:
        links = [str(tmp_path / "khepera0"), str(tmp_path / "khepera1")]
        assert srv.link_paths == links
        for link, port in zip(links, srv.ports, strict=True):
            assert os.readlink(link) == port
        with open_port(links[1]) as p:
            assert ask(p, b"W,1,0\rR,0\r") == b"w\r\n"
            assert p.read_until(b"\n") == b"r,1\r\n"
    finally:
        srv.close()
    assert not any(os.path.lexists(link) for link in links)


def test_link_onto_an_existing_file_is_refused(tmp_path) -> None:
    from firmware_emu.transports import TransportError

    target = tmp_path / "khepera0"
    target.write_text("not a link")
    sim = Simulation(load_scenario(scenario(1)), seed=1)
    try:
        with pytest.raises(TransportError, match="not a symlink"):
            Server(sim, transport="pty", baud=0, link=str(tmp_path / "khepera{i}"))
    finally:
        sim.close()
    assert target.read_text() == "not a link"


@pytest.mark.parametrize("served", [{"robots": 6}], indirect=True)
def test_six_robots_at_once_without_cross_talk(served: Server) -> None:
    errors: list[str] = []

    def client(i: int) -> None:
        try:
            with open_port(served.ports[i]) as port:
                for k in range(40):
                    value = (i * 40 + k) % 256
                    if ask(port, f"W,{value},{i}\r".encode()) != b"w\r\n":
                        errors.append(f"robot {i}: W")
                    if ask(port, f"R,{i}\r".encode()) != f"r,{value}\r\n".encode():
                        errors.append(f"robot {i}: R after W {value}")
                    if not re.fullmatch(rb"n(,\d+){8}\r\n", ask(port, b"N\r")):
                        errors.append(f"robot {i}: N")
        except Exception as err:  # reported below
            errors.append(f"robot {i}: {err!r}")

    threads = [threading.Thread(target=client, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert errors == []
    # the server counts an exchange once its reply is sent: a client may have read its
    # last reply (and ended) just before that count
    end = time.monotonic() + 10.0
    while sum(lk.exchanges for lk in served.links) < 720 and time.monotonic() < end:
        time.sleep(0.01)
    assert [lk.exchanges for lk in served.links] == [120] * 6
