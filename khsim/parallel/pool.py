"""The local backend: a pool of worker processes, one run at a time each.

Unlike ``concurrent.futures.ProcessPoolExecutor`` (where one dead worker breaks the whole
pool), a worker that dies here costs only the run it had: that run is retried on another
worker (up to ``retries`` times) and the dead worker is replaced. Workers ignore Ctrl-C;
the driver decides (it stops them when the sweep is interrupted). Processes come from
the ``forkserver`` start method: no threads of the driver are inherited. The fork server
is started with single-threaded BLAS (``OMP/OPENBLAS/MKL_NUM_THREADS=1`` unless set), as
Dask starts its workers: one run per core, no BLAS threads spinning beside it.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import pickle
import signal
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

from khsim.parallel.outcome import Outcome, RetryHook

BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _start_forkserver() -> None:
    """Start the fork server (once per process) with single-threaded BLAS in its
    environment; its children, the workers, load numpy with it."""
    from multiprocessing import forkserver

    added = [k for k in BLAS_THREADS if k not in os.environ]
    for k in added:
        os.environ[k] = "1"
    try:
        forkserver.ensure_running()
    finally:
        for k in added:
            os.environ.pop(k, None)


def _worker_main(conn: Connection, initializer: Callable[[], None] | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        index, fn, payload = msg
        try:
            reply = (index, True, fn(payload))
        except Exception as err:
            reply = (index, False, _portable(err))
        conn.send(reply)


def _portable(err: Exception) -> Exception:
    try:
        pickle.loads(pickle.dumps(err))
        return err
    except Exception:
        return RuntimeError(f"{type(err).__name__}: {err}")


class _Worker:
    def __init__(self, ctx: Any, initializer: Callable[[], None] | None) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child, initializer), daemon=True)
        self.process.start()
        child.close()

    @property
    def name(self) -> str:
        return f"pid {self.process.pid}"

    def stop(self, now: bool) -> None:
        if not now:
            with contextlib.suppress(OSError):
                self.conn.send(None)
            self.process.join(2.0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(2.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


class ProcessPool:
    """``size`` worker processes; ``run`` yields each run's :class:`Outcome` as it ends."""

    def __init__(self, size: int, initializer: Callable[[], None] | None = None) -> None:
        if size < 1:
            raise ValueError("a pool needs at least one worker")
        self.size = size
        self.initializer = initializer
        self._ctx = mp.get_context("forkserver")
        self._workers: list[_Worker] = []
        self.description = f"local process pool, {size} workers"

    def __enter__(self) -> ProcessPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close(now=exc[0] is not None)

    def start(self, count: int | None = None) -> None:
        """Start workers (all ``size`` by default) before the first run needs them."""
        want = self.size if count is None else min(self.size, count)
        if len(self._workers) < want:
            _start_forkserver()
        while len(self._workers) < want:
            self._workers.append(_Worker(self._ctx, self.initializer))

    @property
    def pids(self) -> list[int]:
        """Process ids of the live workers."""
        return [w.process.pid for w in self._workers if w.process.pid is not None]

    def close(self, now: bool = False) -> None:
        """Stop every worker (``now``: without letting a running run finish)."""
        for w in self._workers:
            w.stop(now)
        self._workers = []

    def run(
        self,
        fn: Callable[[Any], Any],
        payloads: Sequence[Any],
        retries: int = 0,
        on_retry: RetryHook | None = None,
    ) -> Iterator[Outcome]:
        todo = deque(range(len(payloads)))
        failures = [0] * len(payloads)
        busy: dict[_Worker, int] = {}
        try:
            while todo or busy:
                self.start(len(todo) + len(busy))
                for w in self._workers:
                    if w not in busy and todo:
                        i = todo.popleft()
                        busy[w] = i
                        with contextlib.suppress(OSError):  # died idle: found dead below
                            w.conn.send((i, fn, payloads[i]))
                ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy])
                for w in [w for w in busy if w.conn in ready or w.process.sentinel in ready]:
                    i = busy.pop(w)
                    reply = _receive(w)
                    if reply is not None:
                        yield _outcome(i, reply, failures[i] + 1)
                        continue
                    self._drop(w)
                    failures[i] += 1
                    reason = f"worker process {w.name} died"
                    if failures[i] <= retries:
                        todo.appendleft(i)
                        if on_retry is not None:
                            on_retry(i, failures[i], reason)
                    else:
                        yield Outcome(
                            i, lost=f"{reason} ({failures[i]} attempts)", attempts=failures[i]
                        )
        except BaseException:
            for w in list(busy):
                self._drop(w)
            raise

    def _drop(self, w: _Worker) -> None:
        w.stop(now=True)
        if w in self._workers:
            self._workers.remove(w)


def _receive(w: _Worker) -> tuple | None:
    """The worker's reply, or None when it died without one."""
    try:
        if w.conn.poll():
            return w.conn.recv()
    except (EOFError, OSError, pickle.UnpicklingError):
        pass
    return None


def _outcome(i: int, reply: tuple, attempts: int) -> Outcome:
    index, ok, value = reply
    assert index == i, "a worker answered for another run"
    if ok:
        return Outcome(i, value=value, attempts=attempts)
    return Outcome(i, error=value, attempts=attempts)
