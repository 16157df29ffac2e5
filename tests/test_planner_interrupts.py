"""Ctrl-C during planning lands after the planning call, as a KeyboardInterrupt."""

from __future__ import annotations

import signal

import pytest

from planner.interrupts import deferred_interrupts


def test_sigint_inside_the_block_is_raised_when_it_ends() -> None:
    before = signal.getsignal(signal.SIGINT)
    reached_end_of_block = False
    with pytest.raises(KeyboardInterrupt), deferred_interrupts():
        signal.raise_signal(signal.SIGINT)  # would raise here without the block
        reached_end_of_block = True
    assert reached_end_of_block
    assert signal.getsignal(signal.SIGINT) is before  # the handler is back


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
