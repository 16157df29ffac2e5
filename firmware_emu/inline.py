"""Serving in the client's thread: the server loop turns while its one client waits.

A threaded server and its client in one process take turns on Python's GIL at every
exchange. On a small host each hand-over costs about as much as the exchange itself, and
the world's ticks get slower while the other thread keeps asking for the lock (measured
on 2 cores: a world stepped next to a thread that wakes every 0.3 ms spends 30 % more CPU
per tick). A single-threaded client in the same process (the HIL executive of ``khsim run
--planner``) needs no second thread. The server is started with
:meth:`~firmware_emu.server.Server.start_inline`, and each of the client's ports is
wrapped in an :class:`InlinePort`. When the client waits for a reply, the port turns the
server loop in the client's own thread until that reply is sent, then reads it from the
real port.

The bytes still go through the real link (the pty and pyserial, or the in-process socket
pair), the server's loop and clock are the same code, and a single-threaded client has
at most one exchange pending, so the timeline is the same as with a loop thread: exact
by seed, the sum of the wire times.
"""

from __future__ import annotations

from typing import Any


class InlinePort:
    """A client's serial port (pyserial-like) whose reads first serve its reply inline.

    ``port`` is what the client would use alone (a ``serial.Serial`` on a pty, an
    ``InprocSerial``); ``server`` was started with ``start_inline()``; ``robot_id`` is
    the link ``port`` talks to. Closing this closes ``port``."""

    def __init__(self, port: Any, server: Any, robot_id: int) -> None:
        self._port = port
        self._server = server
        self._link = server.links[robot_id]
        self._replies = self._link.exchanges  # replies the link had sent at the last write
        self._written = self._link.received  # bytes the server has had, once all written are in

    def __getattr__(self, name: str) -> Any:  # baudrate, is_open, ...: the port's
        return getattr(self.__dict__["_port"], name)

    @property
    def port(self) -> str:
        return self._port.port

    @property
    def timeout(self) -> float | None:
        return self._port.timeout

    @timeout.setter
    def timeout(self, value: float | None) -> None:
        self._port.timeout = value

    def write(self, data: bytes) -> int:
        self._replies = self._link.exchanges
        self._written += len(data)
        return self._port.write(data)

    def _answered(self) -> bool:
        """The link sent a reply since the last write, and all of it is out."""
        link = self._link
        return link.exchanges != self._replies and not link.transport.write_fds()

    def _unanswerable(self) -> bool:
        """Every byte written is in and no reply is on its way (a blank line, half a line):
        waiting for one would only run out the port's timeout."""
        link = self._link
        return link.received >= self._written and not self._server.clock.pending(link.robot_id)

    def _serve(self) -> bool:
        """Turn the server loop until the reply to the last write is out; False if none
        will come (then a read returns what has arrived, without waiting)."""
        if self._answered():
            return True  # (or read again after the reply: a plain read)
        timeout = self._port.timeout
        self._server.pump_until(
            lambda: self._answered() or self._unanswerable(), 1.0 if timeout is None else timeout
        )
        return self._answered()

    def read(self, size: int = 1) -> bytes:
        if self._serve() or self._port.in_waiting:
            return self._port.read(size)
        return b""

    def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
        if self._serve() or self._port.in_waiting:
            return self._port.read_until(expected, size)
        return b""

    def readline(self, size: int | None = None) -> bytes:
        return self.read_until(b"\n", size)

    @property
    def in_waiting(self) -> int:
        """Bytes that can be read without waiting, once the reply to the last write is out
        (on a real line it would have come meanwhile)."""
        self._serve()
        return self._port.in_waiting

    def reset_input_buffer(self) -> None:
        self._port.reset_input_buffer()

    def flush(self) -> None:
        self._port.flush()

    def close(self) -> None:
        self._port.close()

    def __enter__(self) -> InlinePort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
