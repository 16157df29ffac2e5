"""Is a Dask scheduler at ``tcp://HOST:PORT``? Asked within a deadline, before Dask is.

Dask's ``Client`` waits without end on a peer that accepts and never speaks, and takes
the first bytes of any other server (an HTTP server's ``HTTP/1.1 ...``) as a frame
length to allocate. A Dask scheduler speaks first: on every new connection it sends
its handshake, one message framed by an 8-byte little-endian length. :func:`probe`
connects (retrying while the port refuses, as a scheduler may still be starting),
reads that frame within the deadline, and closes; every other answer, or none, is an
:class:`ProbeError` saying what was found instead.
"""

from __future__ import annotations

import socket
import struct
import time

MAX_HANDSHAKE_BYTES = 1 << 20  # a scheduler's handshake is a few hundred bytes
RETRY_S = 0.2  # between connection attempts while the port refuses


class ProbeError(OSError):
    """No Dask scheduler answered; ``str()`` says what happened instead."""


def probe(host: str, port: int, timeout: float) -> None:
    """Return when a Dask scheduler's handshake arrived within ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    sock = _connect(host, port, deadline, timeout)
    try:
        header = _read(sock, 8, deadline, timeout)
        (size,) = struct.unpack("<Q", header)
        if not 0 < size <= MAX_HANDSHAKE_BYTES:
            raise ProbeError(f"not a Dask scheduler (it answered {_shown(header)})")
        _read(sock, size, deadline, timeout)
    finally:
        sock.close()


def _connect(host: str, port: int, deadline: float, timeout: float) -> socket.socket:
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise ProbeError(f"nothing accepted a connection within {timeout:g} s")
        try:
            return socket.create_connection((host, port), timeout=left)
        except ConnectionRefusedError:
            if deadline - time.monotonic() <= RETRY_S:
                raise ProbeError(
                    f"connection refused (nothing listens there; waited {timeout:g} s)"
                ) from None
            time.sleep(RETRY_S)
        except TimeoutError:
            raise ProbeError(f"no connection within {timeout:g} s") from None
        except OSError as err:
            raise ProbeError(err.strerror or str(err)) from None


def _read(sock: socket.socket, n: int, deadline: float, timeout: float) -> bytes:
    data = b""
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        sock.settimeout(left)
        try:
            chunk = sock.recv(min(n - len(data), 65536))
        except TimeoutError:
            break
        except OSError as err:
            raise ProbeError(f"the connection failed ({err.strerror or err})") from None
        if not chunk:
            what = f"answered {_shown(data)} and" if data else "accepted the connection and"
            raise ProbeError(f"not a Dask scheduler (it {what} closed it)")
        data += chunk
    if len(data) < n:
        said = f"it sent {_shown(data)}, then nothing" if data else "it sent nothing"
        raise ProbeError(
            f"not a Dask scheduler: it accepted the connection but no handshake came within "
            f"{timeout:g} s ({said})"
        )
    return data


def _shown(data: bytes) -> str:
    """The first bytes of an answer, printable: ``b'HTTP/1.1'``."""
    return repr(data[:16])
