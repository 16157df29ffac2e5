"""The stop-signal helper (khsim.base.signals): Ctrl-C during planning lands after the planning
call; serve's stop handler; SIGTERM as KeyboardInterrupt for the recorder."""

from __future__ import annotations

import os
import signal

import pytest

from khsim.base.signals import (
    STOP_SIGNALS,
    call_on_signals,
    deferred_interrupts,
    interrupt_on_sigterm,
)


def test_sigint_inside_the_block_is_raised_when_it_ends() -> None:
    # Python's own SIGINT handler, as in a program started from a terminal (a process
    # started in the background by a shell inherits SIGINT ignored, and so does pytest's)
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        reached_end_of_block = False
        with pytest.raises(KeyboardInterrupt), deferred_interrupts():
            signal.raise_signal(signal.SIGINT)  # would raise here without the block
            reached_end_of_block = True
        assert reached_end_of_block
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # it is back
    finally:
        signal.signal(signal.SIGINT, inherited)


def test_no_signal_no_exception_and_handlers_restored() -> None:
    seen = []

    def mine(signum, frame):
        seen.append(signum)

    old = signal.signal(signal.SIGTERM, mine)
    try:
        with deferred_interrupts():
            pass
        assert signal.getsignal(signal.SIGTERM) is mine
        with deferred_interrupts():
            signal.raise_signal(signal.SIGTERM)
            assert seen == []  # held back inside
        assert seen == [signal.SIGTERM]  # the previous handler ran once, after
    finally:
        signal.signal(signal.SIGTERM, old)


def test_call_on_signals_calls_stop_for_each_and_restores() -> None:
    stops = []
    before = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    with call_on_signals(lambda: stops.append(True)):
        for sig in STOP_SIGNALS:
            signal.raise_signal(sig)  # without the block: an exception or death
    assert stops == [True] * len(STOP_SIGNALS)
    assert {sig: signal.getsignal(sig) for sig in STOP_SIGNALS} == before


def test_interrupt_on_sigterm_turns_sigterm_into_keyboard_interrupt() -> None:
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt, match="signal 15"), interrupt_on_sigterm():
        signal.raise_signal(signal.SIGTERM)
    assert signal.getsignal(signal.SIGTERM) == before  # restored


def test_a_stop_signal_inside_the_compiled_sensing_is_a_clean_interrupt() -> None:
    """A KeyboardInterrupt raised while a numba dispatcher runs surfaced as SystemError
    (seen 3 times in 30 SIGTERMs to a wandering simulation); the gate holds it until the
    sensing tick is done. Each of the 12 tries is a fresh process wandering from the same
    start: forked from one that built the world once (so the tries cost no imports)."""
    import random
    import subprocess
    import sys
    import time

    child = (
        "import os, sys, traceback\n"
        "from khsim.sim.scenario import load_scenario\n"
        "from khsim.sim.simulation import Simulation\n"
        "from khsim.sim.wander import Wanderer\n"
        "from khsim.base.signals import interrupt_on_sigterm\n"
        "sim = Simulation(load_scenario('paper-table1'), seed=1)\n"
        "sim.add_tick_callback(Wanderer(sim))\n"
        "for _ in range(int(sys.argv[1])):\n"
        "    pid = os.fork()\n"
        "    if pid == 0:\n"
        "        print('READY', os.getpid(), flush=True)\n"
        "        try:\n"
        "            with interrupt_on_sigterm():\n"
        "                while True:\n"
        "                    sim.step(0.1)\n"
        "        except KeyboardInterrupt:\n"
        "            print('INTERRUPTED', flush=True)\n"
        "        except BaseException:\n"
        "            traceback.print_exc()\n"
        "        finally:\n"
        "            sys.stdout.flush(); sys.stderr.flush(); os._exit(0)\n"
        "    os.waitpid(pid, 0)\n"
        "    print('DONE', flush=True)\n"
    )
    tries = 12
    rng = random.Random(4)
    proc = subprocess.Popen(
        [sys.executable, "-c", child, str(tries)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        for i in range(tries):
            ready, pid = proc.stdout.readline().split()
            assert ready == "READY"
            time.sleep(rng.uniform(0.02, 0.2))
            os.kill(int(pid), signal.SIGTERM)
            said = [proc.stdout.readline().strip() for _ in range(2)]
            if said != ["INTERRUPTED", "DONE"]:
                proc.kill()
                pytest.fail(f"try {i}: {said}, stderr: {proc.communicate()[1][-400:]}")
        err = proc.communicate(timeout=60)[1]
    finally:
        proc.kill()
    assert proc.returncode == 0 and "SystemError" not in err and "Traceback" not in err, err[-400:]
